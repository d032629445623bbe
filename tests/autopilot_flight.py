"""The shared flight harness: one real autopilot flown by ``gcs-planner --connect --takeoff``.

:func:`flying` (the module-scoped ``flight`` fixture of ``tests/test_autopilot_flight.py``)
sets up, for one autopilot (``arduplane`` or ``px4``), what a user would run:

- the SITL (tests/autopilots.py) with its HOME ``HOME_ABOVE_ORIGIN_M`` (40 m) above the
  config's origin: the config's ``origin.alt_m`` is the home's altitude minus 40, so an
  aircraft told ``airframe.altitude_m`` flies at ``origin.alt_m + altitude_m`` above mean
  sea level, 40 m less above its home;
- a :class:`~gcs_planner.tools.faultproxy.FaultProxy` between the autopilot's GCS link and
  the ground station (``flight.proxy``; loss 1.0 both ways silences the link);
- ``gcs-planner --connect udpin:127.0.0.1:P --config C --takeoff --json-log --tracks
  udpin:127.0.0.1:T --clock feed --plan-out D --tlog F`` as a subprocess, its stderr (the
  JSON log) in a file that :meth:`Flight.records` reads;
- an observer on a second MAVLink link of the autopilot, independent of the ground station
  and of the proxy (ArduPlane SERIAL1 sent over UDP, PX4's onboard link, UDP 14540 + N),
  recording every GLOBAL_POSITION_INT (:meth:`Flight.positions`) and HEARTBEAT
  (:meth:`Flight.heartbeats`) stamped with the autopilot's own boot time;
- a GMTI track feed (README "GMTI track feed") sending a scan every 0.2 s wall with the
  autopilot's boot time as ``t_s``: the daemon's clock (``--clock feed``) follows the
  autopilot's, so plan periods and track ages are in simulated seconds at any speed-up.
  :meth:`Flight.set_targets` moves the targets (the daemon re-plans on its period).

Tests judge in the autopilot's time (:meth:`Flight.now_s`, ``Position.t_s``) and wait with
:meth:`Flight.wait_for`, whose wall timeouts are generous (a loaded machine runs the SITL
slower, never the test's logic faster).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from autopilots import ARDUPLANE_HOME, PX4_HOME, RunningAutopilot, free_udp_port, start_arduplane, start_px4
from gcs_planner.geo import enu_to_geodetic, geodetic_to_enu
from gcs_planner.tools.faultproxy import FaultProxy, Faults

__all__ = [
    "AUTOPILOTS",
    "AUTO_MODE",
    "HOME_ABOVE_ORIGIN_M",
    "Flight",
    "Heartbeat",
    "Position",
    "flown_radius_m",
    "flying",
]

AUTOPILOTS = ("arduplane", "px4")
HOME_ABOVE_ORIGIN_M = 40.0
AUTO_MODE = {"arduplane": 10, "px4": (4 << 16) | (4 << 24)}  # HEARTBEAT custom_mode: AUTO / AUTO.MISSION
ALTITUDE_M = 80.0  # airframe.altitude_m of the flight config: metres above the origin
TURN_RADIUS_MIN_M = 150.0
FIRST_TARGETS_M = ((350.0, 300.0), (380.0, 330.0))  # the circle is planned over these at first
_FEED_PERIOD_S = 0.2
_STOP_WAIT_S = 15.0

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Position:
    """One GLOBAL_POSITION_INT as the observer received it.

    ``t_s``: its ``time_boot_ms`` (autopilot time); ``e_m``/``n_m``: ENU about the config's
    origin; ``alt_amsl_m``: its ``alt``; ``rel_alt_m``: its ``relative_alt`` (above home);
    ``ve_m_s``/``vn_m_s``: east/north ground velocity; ``wall_s``: ``time.time()`` when it came
    (to line it up with the JSON log's ``t``).
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    e_m: float
    n_m: float
    ve_m_s: float
    vn_m_s: float
    wall_s: float


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """One HEARTBEAT of the autopilot; ``t_s`` is the autopilot time of the last position before it."""

    t_s: float
    custom_mode: int
    base_mode: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def flown_radius_m(positions: Sequence[Position], center_m: tuple[float, float]) -> tuple[float, float] | None:
    """The radius flown over the last full lap about ``center_m``: (mean distance, lap duration s).

    Walks back from the newest sample accumulating the angle swept about the centre until it
    reaches 2 pi; None when the samples do not cover a lap. The test's own measurement,
    independent of the daemon's.
    """
    if len(positions) < 3:
        return None
    swept = 0.0
    dist: list[float] = []
    prev = None
    for p in reversed(positions):
        a = math.atan2(p.n_m - center_m[1], p.e_m - center_m[0])
        dist.append(math.hypot(p.e_m - center_m[0], p.n_m - center_m[1]))
        if prev is not None:
            swept += abs(math.remainder(a - prev[0], 2.0 * math.pi))
            if swept >= 2.0 * math.pi:
                return float(np.mean(dist)), positions[-1].t_s - p.t_s
        prev = (a, p)
    return None


# --------------------------------------------------------------------- observer


class _Observer:
    """A second MAVLink link to the autopilot: GLOBAL_POSITION_INT and HEARTBEAT, never paused."""

    def __init__(self, port: int, sysid: int, origin: tuple[float, float, float], quiet_ids: Sequence[int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.sysid = sysid
        self.origin = origin
        self.quiet_ids = tuple(quiet_ids)
        self.positions: list[Position] = []
        self.heartbeats: list[Heartbeat] = []
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)
        self._link = mav.MAVLink(None, srcSystem=254, srcComponent=mav.MAV_COMP_ID_USER1)
        self._link.robust_parsing = True
        self._thread.start()

    def _ask(self, peer: tuple[str, int]) -> None:
        """GLOBAL_POSITION_INT at 10 Hz autopilot time; the heavy streams of PX4's onboard link off."""
        asks = [(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)] + [(i, -1) for i in self.quiet_ids]
        for msg_id, interval_us in asks:
            cmd = mav.MAVLink_command_long_message(self.sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                   float(msg_id), float(interval_us), 0, 0, 0, 0, 0)
            self.sock.sendto(cmd.pack(self._link), peer)

    def _run(self) -> None:
        o = self.origin
        peer = None
        next_ask = 0.0
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            peer = addr
            now = time.monotonic()
            if now >= next_ask and (not self.positions or len(self.positions) < 5):
                next_ask = now + 1.0
                self._ask(peer)
            for msg in self._link.parse_buffer(data) or []:
                if msg.get_srcSystem() != self.sysid:
                    continue
                kind = msg.get_type()
                if kind == "GLOBAL_POSITION_INT":
                    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
                    e, n, _ = geodetic_to_enu(lat, lon, 0.0, lat0_deg=o[0], lon0_deg=o[1], alt0_m=o[2])
                    p = Position(t_s=msg.time_boot_ms * 1e-3, lat_deg=lat, lon_deg=lon, alt_amsl_m=msg.alt * 1e-3,
                                 rel_alt_m=msg.relative_alt * 1e-3, e_m=float(e), n_m=float(n),
                                 ve_m_s=msg.vy * 1e-2, vn_m_s=msg.vx * 1e-2, wall_s=time.time())
                    with self.lock:
                        if not self.positions or p.t_s > self.positions[-1].t_s:
                            self.positions.append(p)
                elif kind == "HEARTBEAT" and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                    with self.lock:
                        t = self.positions[-1].t_s if self.positions else 0.0
                        self.heartbeats.append(Heartbeat(t_s=t, custom_mode=int(msg.custom_mode),
                                                         base_mode=int(msg.base_mode)))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


# PX4's onboard link streams about 2000 messages/s at speed factor 5; these are switched off
_PX4_QUIET = (
    mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_ALTITUDE,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_TIMESYNC, mav.MAVLINK_MSG_ID_VFR_HUD,
)


# --------------------------------------------------------------------- track feed


class _Feed:
    """The GMTI feed: a scan every 0.2 s wall, stamped with the autopilot's time, to the daemon's --tracks port."""

    def __init__(self, port: int, origin: tuple[float, float, float], now_s: Callable[[], float]) -> None:
        self.port = port
        self.origin = origin
        self.now_s = now_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.targets: list[tuple[float, float]] = []
        self.scan = 0
        self.last_t_s = 0.0
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="feed", daemon=True)
        self._thread.start()

    def set_targets(self, targets_m: Sequence[tuple[float, float]]) -> None:
        with self.lock:
            self.targets = [(float(e), float(n)) for e, n in targets_m]

    def _lines(self) -> list[str]:
        with self.lock:
            targets = list(self.targets)
        t = max(self.now_s(), self.last_t_s)  # the clock never goes back
        self.last_t_s = t
        o = self.origin
        lines = []
        if targets:
            e = np.array([p[0] for p in targets])
            n = np.array([p[1] for p in targets])
            lat, lon, _ = enu_to_geodetic(e, n, np.zeros(len(e)), lat0_deg=o[0], lon0_deg=o[1], alt0_m=o[2])
            for k, (la, lo) in enumerate(zip(np.atleast_1d(lat), np.atleast_1d(lon), strict=True)):
                lines.append(json.dumps({"v": 1, "kind": "detection", "t_s": round(t, 3), "scan": self.scan, "id": k + 1,
                                         "lat_deg": round(float(la), 7), "lon_deg": round(float(lo), 7),
                                         "ve_m_s": 0.0, "vn_m_s": 0.0, "sigma_m": 2.0, "sigma_v_m_s": 0.2}))
        lines.append(json.dumps({"v": 1, "kind": "scan", "t_s": round(t, 3), "scan": self.scan, "count": len(targets)}))
        self.scan += 1
        return lines

    def _run(self) -> None:
        while not self._stop.wait(_FEED_PERIOD_S):
            try:
                self.sock.sendto(("\n".join(self._lines()) + "\n").encode(), ("127.0.0.1", self.port))
            except OSError:
                pass  # the daemon not listening yet (ICMP port unreachable): the next scan goes again

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


# --------------------------------------------------------------------- the flight


def _config_text(flavour: str, sysid: int, origin: tuple[float, float, float]) -> str:
    """A small config: no buildings, the circle at the airframe's minimum radius, a 30 s regroup period."""
    lat, lon, alt = origin
    return f"""\
name: flight-{flavour}
origin: {{lat_deg: {lat}, lon_deg: {lon}, alt_m: {alt:g}}}
area: {{x_m: [-800, 800], y_m: [-800, 800]}}
city: {{buildings: []}}
airframe: {{speed_min_m_s: 15, speed_max_m_s: 28, turn_radius_min_m: {TURN_RADIUS_MIN_M:g}, altitude_m: {ALTITUDE_M:g}}}
camera: {{fov_deg: 120, range_max_m: 800}}
vehicles:
  - {{id: 1, sysid: {sysid}, autopilot: {'px4' if flavour == 'px4' else 'ardupilot'}, position_m: [0, 0], heading_deg: 0, speed_m_s: 22}}
targets: []
planner: {{groups: 1, regroup_period_s: 30}}
tracks: {{timeout_s: 10}}
daemon: {{mission_record: missions.json}}
"""


@dataclass(slots=True, kw_only=True)
class Flight:
    """One autopilot flown by the ground station (module docstring). Built by :func:`flying`."""

    flavour: str  # "arduplane" or "px4"
    ap: RunningAutopilot
    origin: tuple[float, float, float]  # the config's origin (lat_deg, lon_deg, alt_m AMSL)
    config: Path
    workdir: Path
    proxy: FaultProxy
    gcs_port: int  # where the ground station listens (the proxy sends there)
    tracks_port: int
    observer: _Observer
    feed: _Feed
    runs: list[tuple[subprocess.Popen[bytes], Path, Path]] = field(default_factory=list)  # (process, stderr, plan dir)
    connect_wall_s: float = 0.0  # time.monotonic() when the first ground station was started
    operator_items: int = 0  # items of the operator's mission on board before the first ground station (on the wire)

    # -------------------------------------------------------------- what tests read

    @property
    def auto_mode(self) -> int:
        """HEARTBEAT custom_mode of AUTO (ArduPlane) / AUTO.MISSION (PX4)."""
        return AUTO_MODE[self.flavour]

    @property
    def daemon(self) -> subprocess.Popen[bytes]:
        """The ground station running now."""
        return self.runs[-1][0]

    def now_s(self) -> float:
        """The autopilot's time: the newest GLOBAL_POSITION_INT's time_boot_ms, s (0 before any)."""
        with self.observer.lock:
            return self.observer.positions[-1].t_s if self.observer.positions else 0.0

    def positions(self, since_s: float = -math.inf) -> list[Position]:
        """Every GLOBAL_POSITION_INT the observer received, autopilot time >= ``since_s``, oldest first."""
        with self.observer.lock:
            return [p for p in self.observer.positions if p.t_s >= since_s]

    def heartbeats(self, since_s: float = -math.inf) -> list[Heartbeat]:
        """Every HEARTBEAT the observer received, autopilot time >= ``since_s``, oldest first."""
        with self.observer.lock:
            return [h for h in self.observer.heartbeats if h.t_s >= since_s]

    def records(self, run: int | None = None) -> list[dict[str, Any]]:
        """The JSON log records of every ground-station run so far (or of run ``run``), each with ``_run``."""
        out: list[dict[str, Any]] = []
        for i, (_, err, _) in enumerate(self.runs):
            if run is not None and i != run % len(self.runs):
                continue
            try:
                text = err.read_text(errors="replace")
            except OSError:
                continue
            for line in text.splitlines():
                if line.startswith("{"):
                    try:
                        rec = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # the line being written
                    rec["_run"] = i
                    out.append(rec)
        return out

    def events(self, event: str, run: int | None = None) -> list[dict[str, Any]]:
        """The records with ``"event": event`` (``upload``, ``plan``, ``discovered``, ...)."""
        return [r for r in self.records(run) if r.get("event") == event]

    def plans(self, run: int | None = None) -> list[dict[str, Any]]:
        """Every plan JSON the ground station wrote (``--plan-out``), oldest first."""
        out = []
        for i, (_, _, plan_dir) in enumerate(self.runs):
            if run is not None and i != run % len(self.runs):
                continue
            for path in sorted(plan_dir.glob("plan-*.json")):
                try:
                    out.append(json.loads(path.read_text()))
                except (OSError, json.JSONDecodeError):
                    continue  # being written
        return out

    def circle(self, plan: dict[str, Any]) -> dict[str, Any]:
        """This aircraft's circle in a plan document (``center_m``, ``radius_m``, ``altitude_m``, ...)."""
        group = next(a["group"] for a in plan["assignments"] if a["vehicle"] == self.ap.sysid)
        return next(c for c in plan["circles"] if c["group"] == group)

    def context(self) -> str:
        """The ends of the ground station's stderr and the autopilot's output, for assertion messages."""
        err = self.runs[-1][1].read_text(errors="replace") if self.runs else ""
        tail = "\n".join(line[:400] for line in err.splitlines()[-25:])
        return (f"\n--- gcs-planner stderr (run {len(self.runs) - 1}) ends:\n{tail}\n"
                f"--- {self.flavour} SITL output ends:\n{self.ap.tail(15)}")

    def wait_for(self, predicate: Callable[[], T], timeout_s: float, what: str) -> T:
        """Poll ``predicate`` until it returns something truthy (returned); fail after ``timeout_s`` wall seconds.

        Fails at once when the ground station or the autopilot exits.
        """
        end = time.monotonic() + timeout_s
        while True:
            value = predicate()
            if value:
                return value
            if self.daemon.poll() is not None:
                pytest.fail(f"waiting for {what}: gcs-planner exited with {self.daemon.returncode}{self.context()}")
            if self.ap.proc.poll() is not None:
                pytest.fail(f"waiting for {what}: the {self.flavour} SITL exited{self.context()}")
            if time.monotonic() > end:
                pytest.fail(f"waiting for {what}: not within {timeout_s:.0f} s (autopilot time {self.now_s():.1f} s)"
                            f"{self.context()}")
            time.sleep(0.1)

    # -------------------------------------------------------------- what tests do

    def set_targets(self, targets_m: Sequence[tuple[float, float]]) -> None:
        """Move the targets the feed reports (ENU m about the origin); the daemon re-plans on its period."""
        self.feed.set_targets(targets_m)

    def start_daemon(self) -> subprocess.Popen[bytes]:
        """Start a ground station (the first, or another after :meth:`stop_daemon`) with the same arguments."""
        i = len(self.runs)
        err = self.workdir / f"gcs-{i}.stderr"
        plan_dir = self.workdir / f"plans-{i}"
        plan_dir.mkdir()
        argv = [str(Path(sys.executable).with_name("gcs-planner")), "--connect", f"udpin:127.0.0.1:{self.gcs_port}",
                "--config", str(self.config), "--takeoff", "--json-log", "--tracks", f"udpin:127.0.0.1:{self.tracks_port}",
                "--clock", "feed", "--plan-out", str(plan_dir), "--tlog", str(self.workdir / f"gcs-{i}.tlog")]
        with err.open("wb") as f:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=f,
                                    cwd=self.workdir, start_new_session=True)
        if i == 0:
            self.connect_wall_s = time.monotonic()
        self.runs.append((proc, err, plan_dir))
        return proc

    def stop_daemon(self) -> int:
        """SIGTERM the ground station (it finishes an upload in progress and exits 0); its exit code."""
        proc = self.daemon
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(_STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5.0)
        return int(proc.returncode)

    def restart_daemon(self) -> subprocess.Popen[bytes]:
        """Stop the ground station and start a new one with the same arguments (helper "linkloss")."""
        rc = self.stop_daemon()
        assert rc == 0, f"gcs-planner exited {rc} on SIGTERM{self.context()}"
        return self.start_daemon()

    def in_auto(self, hb: Heartbeat) -> bool:
        return hb.custom_mode == self.auto_mode

    def settled_on_circle(self, center_m: tuple[float, float], radius_m: float, tolerance: float, seconds: float) -> bool:
        """Whether every position of the last ``seconds`` of autopilot time is within ``tolerance`` of the circle.

        An aircraft still converging on a radius just corrected (the radius loop) passes through the band
        on its way; settled, it stays in it."""
        pos = self.positions()
        if not pos or pos[-1].t_s - pos[0].t_s < seconds:
            return False
        recent = [p for p in pos if p.t_s >= pos[-1].t_s - seconds]
        return all(abs(math.hypot(p.e_m - center_m[0], p.n_m - center_m[1]) - radius_m) <= tolerance * radius_m for p in recent)

    def on_circle(self, center_m: tuple[float, float], radius_m: float, tolerance: float = 0.15) -> bool:
        """Whether the newest position is within ``tolerance`` (fraction) of the circle's radius."""
        pos = self.positions()
        if not pos:
            return False
        d = math.hypot(pos[-1].e_m - center_m[0], pos[-1].n_m - center_m[1])
        return abs(d - radius_m) <= tolerance * radius_m


def flying(flavour: str, workdir: Path) -> Iterator[Flight]:
    """Fixture body: the SITL, proxy, observer, feed and ground station of one :class:`Flight`; all stopped after.

    The SITL starts on the ground; the ground station (``--takeoff``) flies it. Nothing is
    waited for here beyond the autopilot's own readiness: tests wait for what they assert.
    """
    if flavour not in AUTOPILOTS:
        raise ValueError(f"unknown autopilot {flavour!r}")
    base = ARDUPLANE_HOME if flavour == "arduplane" else PX4_HOME
    home = (base[0], base[1], base[2])
    origin = (home[0], home[1], home[2] - HOME_ABOVE_ORIGIN_M)
    workdir.mkdir(parents=True, exist_ok=True)
    observer_port = free_udp_port()
    try:
        if flavour == "arduplane":
            ap = start_arduplane(workdir / "sitl", home=home, serials=[f"udpclient:127.0.0.1:{observer_port}"])
        else:
            ap = start_px4(workdir / "sitl", home=home)
    except RuntimeError as exc:
        pytest.fail(str(exc), pytrace=False)
    stack: list[Callable[[], None]] = [ap.stop]
    flight: Flight | None = None
    try:
        if flavour == "px4":
            observer_port = 14540 + ap.instance  # PX4's onboard link sends there (px4-rc.mavlink)
        observer = _Observer(observer_port, ap.sysid, origin, _PX4_QUIET if flavour == "px4" else ())
        stack.append(observer.stop)
        gcs_port, tracks_port = free_udp_port(), free_udp_port()
        # the autopilot sends to ap.port: the proxy listens there and relays to the ground station
        proxy = FaultProxy(listen=("127.0.0.1", ap.port), target=("127.0.0.1", gcs_port), to_target=Faults(),
                           to_client=Faults(), rng=np.random.default_rng(14)).start()
        stack.append(proxy.stop)
        feed = _Feed(tracks_port, origin, lambda: observer.positions[-1].t_s if observer.positions else 0.0)
        stack.append(feed.stop)
        feed.set_targets(FIRST_TARGETS_M)
        config = workdir / "flight.yaml"
        config.write_text(_config_text(flavour, ap.sysid, origin))
        flight = Flight(flavour=flavour, ap=ap, origin=origin, config=config, workdir=workdir, proxy=proxy,
                        gcs_port=gcs_port, tracks_port=tracks_port, observer=observer, feed=feed)
        _wait_observer(observer, ap, 30.0)
        flight.operator_items = _operator_mission(flavour, ap.sysid, gcs_port, origin)
        # the link stays cut until the ground station is up and has the feed's tracks, so that its
        # first plan (on discovery) is over the targets, not the idle circle of an empty track table
        proxy.set_faults(to_target=Faults(loss=1.0), to_client=Faults(loss=1.0))
        flight.start_daemon()
        stack.append(flight.stop_daemon)
        flight.wait_for(lambda: any("ground station up" in r.get("message", "") for r in flight.records()), 30.0,
                        "the ground station up")
        time.sleep(1.0)  # five scans of the feed
        proxy.set_faults(to_target=Faults(), to_client=Faults())
        yield flight
    finally:
        failures = []
        for stop in reversed(stack):
            try:
                stop()
            except Exception as exc:  # noqa: BLE001 - stop everything, then report
                failures.append(f"{stop}: {exc}")
        if flight is not None:
            for i, (proc, err, _) in enumerate(flight.runs):
                text = err.read_text(errors="replace")
                if "Traceback" in text:
                    failures.append(f"gcs-planner run {i} printed a traceback:\n{text[-3000:]}")
        assert not failures, "\n".join(failures)


OPERATOR_LOITER = ((0.0, 600.0), 120.0)  # another ground station's circle: centre (ENU m), radius m (helper "linkloss")


def _operator_mission(flavour: str, sysid: int, port: int, origin: tuple[float, float, float], timeout_s: float = 30.0) -> int:
    """Another ground station's mission on board before ours starts: a takeoff, then a 120 m NAV_LOITER_UNLIM.

    Uploaded with pymavlink's message classes through the proxy, on the port the ground station
    will listen on (ArduPlane: after its home item 0); ArduPlane's early MAV_MISSION_NO_SPACE is
    answered by trying again. Returns the number of items on the wire.
    """
    def degE7(e_m: float, n_m: float) -> tuple[int, int]:
        lat, lon, _ = enu_to_geodetic(e_m, n_m, 0.0, lat0_deg=origin[0], lon0_deg=origin[1], alt0_m=origin[2])
        return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))

    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    (ce, cn), r = OPERATOR_LOITER
    items = [(rel, mav.MAV_CMD_NAV_TAKEOFF, 15.0 if flavour == "arduplane" else 0.0, 0.0, degE7(0.0, 0.0), 60.0),
             (rel, mav.MAV_CMD_NAV_LOITER_UNLIM, 0.0, -r, degE7(ce, cn), 60.0)]
    if flavour == "arduplane":
        items.insert(0, (mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, degE7(0.0, 0.0), origin[2]))
    link = mav.MAVLink(None, srcSystem=250, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)
    link.robust_parsing = True
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.2)
    end = time.monotonic() + timeout_s
    peer, next_count, last = None, 0.0, "no answer"
    try:
        while time.monotonic() < end:
            if peer is not None and time.monotonic() >= next_count:
                next_count = time.monotonic() + 1.0
                sock.sendto(mav.MAVLink_mission_count_message(sysid, 1, len(items), 0).pack(link), peer)
            try:
                data, peer = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in link.parse_buffer(data) or []:
                kind = msg.get_type()
                if msg.get_srcSystem() != sysid or getattr(msg, "target_system", 250) != 250:
                    continue
                if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT") and msg.seq < len(items):
                    frame, cmd, p1, p3, (x, y), z = items[msg.seq]
                    item = mav.MAVLink_mission_item_int_message(sysid, 1, msg.seq, frame, cmd, 0, 1, p1, 0, p3, 0, x, y, z, 0)
                    sock.sendto(item.pack(link), peer)
                    next_count = time.monotonic() + 1.0
                elif kind == "MISSION_ACK" and msg.type == mav.MAV_MISSION_ACCEPTED:
                    return len(items)
                elif kind == "MISSION_ACK":
                    last = f"MISSION_ACK {msg.type}"  # NO_SPACE before the fix: the next MISSION_COUNT tries again
    finally:
        sock.close()
    pytest.fail(f"{flavour}: the operator's mission was not accepted within {timeout_s:.0f} s ({last})", pytrace=False)


def _wait_observer(observer: _Observer, ap: RunningAutopilot, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not observer.positions:
        if time.monotonic() > end:
            pytest.fail(f"{ap.flavour}: the observer link heard no GLOBAL_POSITION_INT within {timeout_s:.0f} s; "
                        f"SITL output ends:\n{ap.tail(15)}", pytrace=False)
        time.sleep(0.1)
