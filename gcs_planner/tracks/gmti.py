"""The GMTI feed's record format (version 1) and its validating parser.

The format is the one ``gcs-sitl --tracks-out`` publishes (README, "GMTI track
feed"): JSON lines, one record per line, each with ``"v": 1`` and a ``kind``:

* ``detection``: ``t_s``, ``scan``, ``id`` (positive integer, or null/absent
  for a report without a stable id), ``lat_deg``, ``lon_deg``, ``ve_m_s``,
  ``vn_m_s``, ``sigma_m``, ``sigma_v_m_s``;
* ``scan``: ``t_s``, ``scan``, ``count`` (closes one scan).

Unknown keys are ignored (later minor additions); an unknown ``v`` is
rejected.  Every rejection raises :class:`TrackFormatError` naming the field
and the problem; the caller counts it and goes on with the next line.
"""

from __future__ import annotations

__all__ = [
    "FORMAT_VERSION",
    "MAX_LINE_BYTES",
    "Detection",
    "ScanEnd",
    "TrackFormatError",
    "parse_line",
    "split_lines",
]

import json
import math
from dataclasses import dataclass
from typing import Any

from ..errors import InputError

FORMAT_VERSION = 1
MAX_LINE_BYTES = 4096


class TrackFormatError(InputError):
    """A feed line that is not a valid record (the message says which field and why)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Detection:
    """One target report, geodetic as on the wire."""

    t_s: float
    scan: int
    track_id: int | None
    lat_deg: float
    lon_deg: float
    ve_m_s: float
    vn_m_s: float
    sigma_m: float
    sigma_v_m_s: float


@dataclass(frozen=True, slots=True, kw_only=True)
class ScanEnd:
    """The end of one sensor scan."""

    t_s: float
    scan: int
    count: int


def _number(rec: dict[str, Any], key: str, *, lo: float = -math.inf, hi: float = math.inf, default: float | None = None) -> float:
    if key not in rec:
        if default is not None:
            return default
        raise TrackFormatError(f"{key}: missing")
    v = rec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TrackFormatError(f"{key}: must be a number, got {json.dumps(v)[:40]}")
    if not math.isfinite(v):
        raise TrackFormatError(f"{key}: must be finite, got {v}")
    if not lo <= v <= hi:
        raise TrackFormatError(f"{key}: {v} is outside [{lo:g}, {hi:g}]")
    return float(v)


def _integer(rec: dict[str, Any], key: str, *, lo: int = 0, optional: bool = False) -> int | None:
    v = rec.get(key)
    if v is None:
        if optional:
            return None
        raise TrackFormatError(f"{key}: missing")
    if isinstance(v, bool) or not isinstance(v, int):
        raise TrackFormatError(f"{key}: must be a whole number, got {json.dumps(v)[:40]}")
    if v < lo or v > 2**63 - 1:
        raise TrackFormatError(f"{key}: {v} is out of range")
    return v


def parse_line(line: str | bytes) -> Detection | ScanEnd:
    """Parse and validate one feed line.

    Raises
    ------
    TrackFormatError
        Not JSON, not an object, unknown version or kind, a missing or bad field.
    """
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise TrackFormatError(f"line of {len(line)} bytes is longer than {MAX_LINE_BYTES}")
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError:
            raise TrackFormatError("not UTF-8") from None
    elif len(line) > MAX_LINE_BYTES:
        raise TrackFormatError(f"line of {len(line)} characters is longer than {MAX_LINE_BYTES}")
    try:
        rec = json.loads(line)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise TrackFormatError(f"not JSON: {getattr(exc, 'msg', exc)}") from None
    if not isinstance(rec, dict):
        raise TrackFormatError("not a JSON object")
    version = rec.get("v")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise TrackFormatError(f"v: unsupported format version {json.dumps(version)[:20]} (this reader knows {FORMAT_VERSION})")
    kind = rec.get("kind")
    t_s = _number(rec, "t_s", lo=0.0)
    scan = _integer(rec, "scan")
    assert scan is not None
    if kind == "detection":
        return Detection(
            t_s=t_s,
            scan=scan,
            track_id=_integer(rec, "id", lo=1, optional=True),
            lat_deg=_number(rec, "lat_deg", lo=-90.0, hi=90.0),
            lon_deg=_number(rec, "lon_deg", lo=-180.0, hi=180.0),
            ve_m_s=_number(rec, "ve_m_s", lo=-500.0, hi=500.0, default=0.0),
            vn_m_s=_number(rec, "vn_m_s", lo=-500.0, hi=500.0, default=0.0),
            sigma_m=_number(rec, "sigma_m", lo=0.0, default=0.0),
            sigma_v_m_s=_number(rec, "sigma_v_m_s", lo=0.0, default=0.0),
        )
    if kind == "scan":
        count = _integer(rec, "count")
        assert count is not None
        return ScanEnd(t_s=t_s, scan=scan, count=count)
    raise TrackFormatError(f"kind: unknown record kind {json.dumps(kind)[:30]} (detection or scan)")


def split_lines(data: bytes) -> list[bytes]:
    """The non-empty lines of a datagram or a chunk read from a stream."""
    return [ln for ln in data.split(b"\n") if ln.strip()]
