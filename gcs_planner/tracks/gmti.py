"""The GMTI feed's record format (version 1) and its validating parser.

The format is the one ``gcs-sitl --tracks-out`` publishes (README, "GMTI track
feed"): JSON lines, one record per line, each with ``"v": 1`` and a ``kind``:

* ``detection``: ``t_s``, ``scan``, ``id`` (positive integer, or null/absent
  for a report without a stable id), ``lat_deg``, ``lon_deg``, ``ve_m_s``,
  ``vn_m_s``, ``sigma_m``, ``sigma_v_m_s``;
* ``scan``: ``t_s``, ``scan``, ``count`` (closes one scan).

Radar additions (optional, same version): a detection may have no
``ve_m_s``/``vn_m_s`` (both absent or null: a radar measures only the range
rate) and may carry ``vr_m_s`` (range rate, positive receding),
``sigma_vr_m_s`` and ``cov_m2`` (``[ee, en, nn]``, m^2, a positive
semi-definite covariance); a scan record may carry ``sensor_lat_deg``,
``sensor_lon_deg`` and ``sensor_alt_m`` (all three or none).
:func:`dwell_from_records` turns one scan's records into a
:class:`~gcs_planner.tracks.dwell.Dwell`.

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
    "dwell_from_records",
    "parse_line",
    "split_lines",
]

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geo import geodetic_to_enu
from ..model import Origin
from .dwell import Dwell

FORMAT_VERSION = 1
MAX_LINE_BYTES = 4096


class TrackFormatError(InputError):
    """A feed line that is not a valid record (the message says which field and why)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Detection:
    """One target report, geodetic as on the wire.

    ``ve_m_s``/``vn_m_s`` are 0 when the record has none (``velocity_reported``
    False: a radar's report); ``vr_m_s``, ``sigma_vr_m_s`` and ``cov_m2``
    (``(ee, en, nn)``, m^2) are None when absent.
    """

    t_s: float
    scan: int
    track_id: int | None
    lat_deg: float
    lon_deg: float
    ve_m_s: float
    vn_m_s: float
    sigma_m: float
    sigma_v_m_s: float
    velocity_reported: bool = True
    vr_m_s: float | None = None
    sigma_vr_m_s: float | None = None
    cov_m2: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class ScanEnd:
    """The end of one sensor scan; the sensor's WGS84 position when the record gives it, else None."""

    t_s: float
    scan: int
    count: int
    sensor_lat_deg: float | None = None
    sensor_lon_deg: float | None = None
    sensor_alt_m: float | None = None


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


def _optional(rec: dict[str, Any], key: str, *, lo: float = -math.inf, hi: float = math.inf) -> float | None:
    if rec.get(key) is None:
        return None
    return _number(rec, key, lo=lo, hi=hi)


def _velocity(rec: dict[str, Any]) -> tuple[float, float, bool]:
    ve = _optional(rec, "ve_m_s", lo=-500.0, hi=500.0)
    vn = _optional(rec, "vn_m_s", lo=-500.0, hi=500.0)
    if (ve is None) != (vn is None):
        raise TrackFormatError("ve_m_s, vn_m_s: give both or neither")
    if ve is None or vn is None:
        return 0.0, 0.0, False
    return ve, vn, True


def _covariance(rec: dict[str, Any]) -> tuple[float, float, float] | None:
    v = rec.get("cov_m2")
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 3:
        raise TrackFormatError(f"cov_m2: must be a list [ee, en, nn] of 3 numbers, got {json.dumps(v)[:40]}")
    ee, en, nn = (_number({"cov_m2": x}, "cov_m2", lo=-1e12, hi=1e12) for x in v)
    if ee < 0 or nn < 0 or en * en > ee * nn * (1.0 + 1e-6) + 1e-9:
        raise TrackFormatError(f"cov_m2: {json.dumps(v)[:60]} is not a covariance (needs ee >= 0, nn >= 0, en^2 <= ee nn)")
    return ee, en, nn


def _sensor(rec: dict[str, Any]) -> tuple[float | None, float | None, float | None]:
    lat = _optional(rec, "sensor_lat_deg", lo=-90.0, hi=90.0)
    lon = _optional(rec, "sensor_lon_deg", lo=-180.0, hi=180.0)
    alt = _optional(rec, "sensor_alt_m", lo=-1000.0, hi=1e6)
    if len({x is None for x in (lat, lon, alt)}) > 1:
        raise TrackFormatError("sensor_lat_deg, sensor_lon_deg, sensor_alt_m: give all three or none")
    return lat, lon, alt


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
        track_id = _integer(rec, "id", lo=1, optional=True)
        lat = _number(rec, "lat_deg", lo=-90.0, hi=90.0)
        lon = _number(rec, "lon_deg", lo=-180.0, hi=180.0)
        ve, vn, reported = _velocity(rec)
        return Detection(
            t_s=t_s,
            scan=scan,
            track_id=track_id,
            lat_deg=lat,
            lon_deg=lon,
            ve_m_s=ve,
            vn_m_s=vn,
            sigma_m=_number(rec, "sigma_m", lo=0.0, default=0.0),
            sigma_v_m_s=_number(rec, "sigma_v_m_s", lo=0.0, default=0.0),
            velocity_reported=reported,
            vr_m_s=_optional(rec, "vr_m_s", lo=-500.0, hi=500.0),
            sigma_vr_m_s=_optional(rec, "sigma_vr_m_s", lo=0.0),
            cov_m2=_covariance(rec),
        )
    if kind == "scan":
        count = _integer(rec, "count")
        assert count is not None
        slat, slon, salt = _sensor(rec)
        return ScanEnd(t_s=t_s, scan=scan, count=count, sensor_lat_deg=slat, sensor_lon_deg=slon, sensor_alt_m=salt)
    raise TrackFormatError(f"kind: unknown record kind {json.dumps(kind)[:30]} (detection or scan)")


def split_lines(data: bytes) -> list[bytes]:
    """The non-empty lines of a datagram or a chunk read from a stream."""
    return [ln for ln in data.split(b"\n") if ln.strip()]


def dwell_from_records(detections: Sequence[Detection], scan_end: ScanEnd, origin: Origin) -> Dwell:
    """One scan's parsed records as a :class:`Dwell` (local ENU metres about ``origin``).

    Parameters
    ----------
    detections : sequence of Detection
        The scan's detection records (radar or legacy).
    scan_end : ScanEnd
        Its scan record: the dwell's time and, where given, the sensor's position.
    origin : Origin

    Returns
    -------
    Dwell
        Positions on the ground (the origin's altitude); covariance ``cov_m2``
        where given, else ``sigma_m`` squared on both axes; range rates and
        their sigmas where given (else NaN); full velocities where the record
        reports them (the legacy feed; else NaN); track ids where given (else 0);
        ``sensor_m`` from the scan record (else NaN).
    """
    k = len(detections)
    o = origin
    lat = np.array([d.lat_deg for d in detections], dtype=float)
    lon = np.array([d.lon_deg for d in detections], dtype=float)
    e, n, _ = geodetic_to_enu(lat, lon, np.full(k, o.alt_m), lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
    cov = np.zeros((k, 2, 2))
    for j, d in enumerate(detections):
        if d.cov_m2 is not None:
            ee, en, nn = d.cov_m2
            cov[j] = ((ee, en), (en, nn))
        else:
            cov[j, 0, 0] = cov[j, 1, 1] = d.sigma_m**2
    nan = math.nan
    sensor = np.full(3, nan)
    if scan_end.sensor_lat_deg is not None and scan_end.sensor_lon_deg is not None and scan_end.sensor_alt_m is not None:
        sensor = np.array(geodetic_to_enu(scan_end.sensor_lat_deg, scan_end.sensor_lon_deg, scan_end.sensor_alt_m,
                                          lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m), dtype=float)
    return Dwell(
        t_s=scan_end.t_s,
        positions_m=np.column_stack([e, n]).reshape(k, 2),
        position_cov_m2=cov,
        sensor_m=sensor,
        range_rate_m_s=np.array([nan if d.vr_m_s is None else d.vr_m_s for d in detections], dtype=float),
        range_rate_sigma_m_s=np.array([nan if d.sigma_vr_m_s is None else d.sigma_vr_m_s for d in detections], dtype=float),
        velocities_m_s=np.array([(d.ve_m_s, d.vn_m_s) if d.velocity_reported else (nan, nan) for d in detections],
                                dtype=float).reshape(k, 2),
        track_ids=np.array([d.track_id or 0 for d in detections], dtype=np.int64),
    )
