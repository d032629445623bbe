"""GMTI sensor emulator and its JSON-lines feed.

Record format, version 1 (stable: the planner ingests exactly this).  One JSON
object per line, UTF-8, ``\\n``-terminated; a UDP datagram holds one or more
whole lines (at most about 1400 bytes).  Every scan produces its detection
records followed by one scan record.

Detection::

    {"v": 1, "kind": "detection", "t_s": 12.0, "scan": 12, "id": 17,
     "lat_deg": 55.8731234, "lon_deg": -4.2871234,
     "ve_m_s": 1.25, "vn_m_s": -0.5, "sigma_m": 5.0, "sigma_v_m_s": 0.5}

Scan (end of one scan; ``count`` detections preceded it)::

    {"v": 1, "kind": "scan", "t_s": 12.0, "scan": 12, "count": 57}

Fields: ``v`` format version (1); ``kind``; ``t_s`` simulated time of the
scan, seconds since the simulator started; ``scan`` scan number from 0;
``id`` track id (a positive integer; not the target's identity: a track may
be dropped and the target later reported under a new id, and false targets
get ids of their own); ``lat_deg``/``lon_deg`` WGS84 position (7 decimals);
``ve_m_s``/``vn_m_s`` east and north velocity; ``sigma_m`` one-sigma error of
each horizontal position coordinate; ``sigma_v_m_s`` the same for velocity.
Readers must ignore unknown keys (later minor additions) and reject records
whose ``v`` they do not know.

Radar additions (``sitl.gmti.model: radar``, still version 1: old readers
ignore the new keys)::

    {"v": 1, "kind": "detection", "t_s": 15.0, "scan": 3,
     "lat_deg": 55.8731234, "lon_deg": -4.2871234, "sigma_m": 21.6,
     "cov_m2": [466.2, -31.0, 102.4], "vr_m_s": -4.213, "sigma_vr_m_s": 0.5}
    {"v": 1, "kind": "scan", "t_s": 15.0, "scan": 3, "count": 41,
     "sensor_lat_deg": 55.768, "sensor_lon_deg": -4.044, "sensor_alt_m": 8005.3}

A radar detection has no ``id`` and no ``ve_m_s``/``vn_m_s`` (both absent);
``vr_m_s`` is the range rate (line-of-sight velocity relative to the sensor,
positive receding), ``sigma_vr_m_s`` its one-sigma error, ``cov_m2`` the
position error covariance ``[ee, en, nn]`` in m^2 (east/north at the
detection), and ``sigma_m`` the square root of its largest eigenvalue (what a
reader that knows only ``sigma_m`` may assume); the scan record names the
radar platform's WGS84 position at the dwell.  :func:`dwell_records` writes
any :class:`~gcs_planner.tracks.dwell.Dwell` this way.

Sensor model per scan: each true target is detected with probability ``pd``;
its position and velocity get independent Gaussian noise; a target missed
``drop_after_misses`` scans in a row loses its track id, and a detected one
renews it with probability ``id_renew_prob``; ``clutter_per_scan`` false
targets (Poisson mean), uniform over the area with random slow velocities,
each under a fresh id.
"""

from __future__ import annotations

__all__ = ["FORMAT_VERSION", "GmtiSensor", "TrackFeed", "dwell_records", "encode_records", "open_feed"]

import json
import logging
import socket
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gcs_planner.errors import SitlError
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.model import Area, Origin
from gcs_planner.tracks.dwell import Dwell
from sitl.settings import GmtiSettings

FORMAT_VERSION = 1
_MAX_DATAGRAM = 1400

_log = logging.getLogger(__name__)


class GmtiSensor:
    """Turns ground truth into detections (mutable: it keeps the track ids).

    Parameters
    ----------
    settings : GmtiSettings
    area : Area
        Where clutter appears.
    origin : Origin
    """

    def __init__(self, settings: GmtiSettings, area: Area, origin: Origin) -> None:
        self.settings = settings
        self.area = area
        self.origin = origin
        self._track: dict[int, int] = {}
        self._misses: dict[int, int] = {}
        self._next_id = 1
        self.scan_no = 0

    def track_of(self, target_ids: np.ndarray) -> np.ndarray:
        """Current track id of each true target (0: none), for ground truth only."""
        return np.array([self._track.get(int(i), 0) for i in target_ids], np.int64)

    def _new_id(self) -> int:
        tid = self._next_id
        self._next_id += 1
        return tid

    def scan(
        self, now_s: float, target_ids: np.ndarray, positions_m: np.ndarray, velocities_m_s: np.ndarray, rng: np.random.Generator
    ) -> list[dict[str, Any]]:
        """One scan's records (detections then the scan record).

        Parameters
        ----------
        now_s : float, s
        target_ids : (m,) int
        positions_m, velocities_m_s : (m, 2) float, ENU
        rng : numpy.random.Generator
        """
        s = self.settings
        m = len(target_ids)
        detected = rng.random(m) < s.pd
        ids = np.zeros(m, np.int64)
        renew = rng.random(m) < s.id_renew_prob
        for k in range(m):
            tid = int(target_ids[k])
            if not detected[k]:
                self._misses[tid] = self._misses.get(tid, 0) + 1
                if self._misses[tid] >= s.drop_after_misses:
                    self._track.pop(tid, None)
                continue
            self._misses[tid] = 0
            if tid not in self._track or renew[k]:
                self._track[tid] = self._new_id()
            ids[k] = self._track[tid]
        pos = positions_m[detected] + rng.normal(0.0, s.sigma_m, (int(detected.sum()), 2))
        vel = velocities_m_s[detected] + rng.normal(0.0, s.sigma_v_m_s, (int(detected.sum()), 2))
        ids = ids[detected]
        n_clutter = int(rng.poisson(s.clutter_per_scan)) if s.clutter_per_scan > 0 else 0
        if n_clutter:
            a = self.area
            cpos = rng.uniform([a.x_min_m, a.y_min_m], [a.x_max_m, a.y_max_m], (n_clutter, 2))
            cvel = rng.normal(0.0, 2.0, (n_clutter, 2))
            pos = np.vstack([pos, cpos])
            vel = np.vstack([vel, cvel])
            ids = np.concatenate([ids, [self._new_id() for _ in range(n_clutter)]])
        order = rng.permutation(len(ids))
        pos, vel, ids = pos[order], vel[order], ids[order]
        lat, lon, _ = enu_to_geodetic(
            pos[:, 0], pos[:, 1], np.zeros(len(pos)), lat0_deg=self.origin.lat_deg, lon0_deg=self.origin.lon_deg, alt0_m=self.origin.alt_m
        )
        t = round(float(now_s), 3)
        records: list[dict[str, Any]] = [
            {
                "v": FORMAT_VERSION,
                "kind": "detection",
                "t_s": t,
                "scan": self.scan_no,
                "id": int(ids[k]),
                "lat_deg": round(float(lat[k]), 7),
                "lon_deg": round(float(lon[k]), 7),
                "ve_m_s": round(float(vel[k, 0]), 3),
                "vn_m_s": round(float(vel[k, 1]), 3),
                "sigma_m": s.sigma_m,
                "sigma_v_m_s": s.sigma_v_m_s,
            }
            for k in range(len(ids))
        ]
        records.append({"v": FORMAT_VERSION, "kind": "scan", "t_s": t, "scan": self.scan_no, "count": len(ids)})
        self.scan_no += 1
        return records


def dwell_records(dwell: Dwell, scan_no: int, origin: Origin) -> list[dict[str, Any]]:
    """One dwell's records (detections then the scan record), in format version 1.

    Parameters
    ----------
    dwell : Dwell
        Ids, full velocities, range rates, covariances and the sensor's
        position are written where the dwell has them (non-zero ids, finite
        values) and left out where it does not.
    scan_no : int
    origin : Origin
        Of the dwell's ENU frame.

    Returns
    -------
    list of dict
    """
    k = len(dwell)
    o = origin
    lat, lon, _ = enu_to_geodetic(
        dwell.positions_m[:, 0], dwell.positions_m[:, 1], np.zeros(k), lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m
    )
    cov = dwell.position_cov_m2
    has_cov = np.isfinite(cov).all(axis=(1, 2))
    sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(np.where(has_cov[:, None, None], cov, 0.0))[:, -1], 0.0)) if k else np.zeros(0)
    t = round(float(dwell.t_s), 3)
    records: list[dict[str, Any]] = []
    for j in range(k):
        r: dict[str, Any] = {"v": FORMAT_VERSION, "kind": "detection", "t_s": t, "scan": scan_no}
        if dwell.track_ids[j] > 0:
            r["id"] = int(dwell.track_ids[j])
        r["lat_deg"] = round(float(lat[j]), 7)
        r["lon_deg"] = round(float(lon[j]), 7)
        if np.isfinite(dwell.velocities_m_s[j]).all():
            r["ve_m_s"] = round(float(dwell.velocities_m_s[j, 0]), 3)
            r["vn_m_s"] = round(float(dwell.velocities_m_s[j, 1]), 3)
        if has_cov[j]:
            r["sigma_m"] = round(float(sigma[j]), 3)
            r["cov_m2"] = [round(float(cov[j, 0, 0]), 3), round(float(cov[j, 0, 1]), 3), round(float(cov[j, 1, 1]), 3)]
        if np.isfinite(dwell.range_rate_m_s[j]):
            r["vr_m_s"] = round(float(dwell.range_rate_m_s[j]), 3)
            if np.isfinite(dwell.range_rate_sigma_m_s[j]):
                r["sigma_vr_m_s"] = round(float(dwell.range_rate_sigma_m_s[j]), 3)
        records.append(r)
    scan: dict[str, Any] = {"v": FORMAT_VERSION, "kind": "scan", "t_s": t, "scan": scan_no, "count": k}
    if np.isfinite(dwell.sensor_m).all():
        e, n, u = dwell.sensor_m
        slat, slon, salt = enu_to_geodetic(e, n, u, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        scan["sensor_lat_deg"] = round(float(slat), 7)
        scan["sensor_lon_deg"] = round(float(slon), 7)
        scan["sensor_alt_m"] = round(float(salt), 2)
    records.append(scan)
    return records


def encode_records(records: list[dict[str, Any]], max_bytes: int = _MAX_DATAGRAM) -> list[bytes]:
    """Pack records as JSON lines into chunks of whole lines of at most ``max_bytes``."""
    out: list[bytes] = []
    chunk = bytearray()
    for r in records:
        line = (json.dumps(r, separators=(",", ":")) + "\n").encode("utf-8")
        if chunk and len(chunk) + len(line) > max_bytes:
            out.append(bytes(chunk))
            chunk = bytearray()
        chunk += line
    if chunk:
        out.append(bytes(chunk))
    return out


class TrackFeed(Protocol):
    """Where the GMTI records go."""

    def publish(self, records: list[dict[str, Any]]) -> None: ...

    def close(self) -> None: ...


class _UdpFeed:
    def __init__(self, host: str, port: int) -> None:
        self._addr = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def publish(self, records: list[dict[str, Any]]) -> None:
        for chunk in encode_records(records):
            try:
                self._sock.sendto(chunk, self._addr)
            except ConnectionRefusedError:  # nobody listening yet: UDP semantics
                pass

    def close(self) -> None:
        self._sock.close()


class _FileFeed:
    def __init__(self, path: Path) -> None:
        self._f = path.open("w", encoding="utf-8")

    def publish(self, records: list[dict[str, Any]]) -> None:
        for chunk in encode_records(records):
            self._f.write(chunk.decode("utf-8"))
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def open_feed(spec: str) -> TrackFeed:
    """A track feed from ``udp:HOST:PORT`` or ``file:PATH``.

    Raises
    ------
    SitlError
        Malformed spec or unwritable file.
    """
    scheme, _, rest = spec.partition(":")
    if scheme == "udp":
        host, sep, port = rest.rpartition(":")
        if not sep or not port.isdigit():
            raise SitlError(f"--tracks-out {spec}: expected udp:HOST:PORT")
        return _UdpFeed(host or "127.0.0.1", int(port))
    if scheme == "file":
        try:
            return _FileFeed(Path(rest))
        except OSError as exc:
            raise SitlError(f"--tracks-out {spec}: {exc}") from exc
    raise SitlError(f"--tracks-out {spec}: expected udp:HOST:PORT or file:PATH")
