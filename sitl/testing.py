"""Test helpers for the SITL: a lock-step ground station, a paced simulation
thread, and a verified upload.

:class:`LockstepGcs` drives a :class:`~sitl.sim.Simulation` and a link to it in
one thread: every wait steps the simulation, so tests are deterministic and
fast.  :class:`SimThread` runs a simulation paced against the wall clock in a
background thread, for clients on wall time (the fault proxy, pymavlink).
:func:`upload_verified` uploads with ``gcs_planner.mavlink.mission_protocol``
and verifies by download, uploading again after a failed or partial write.
These are test and benchmark helpers, not the daemon's mission client.
"""

from __future__ import annotations

__all__ = ["LockstepGcs", "MemoryFeed", "SimThread", "VerifiedUpload", "legacy_sensor", "loiter_mission", "upload_verified"]

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mavlink.link import Link, MavMessage
from gcs_planner.mavlink.link import mavlink2 as _m
from gcs_planner.mavlink.mission_protocol import (
    DownloadMachine,
    MissionItemLike,
    MissionResult,
    RetryPolicy,
    RttEstimator,
    UploadMachine,
    run,
    same_mission,
)
from gcs_planner.model import Origin
from gcs_planner.tracks.feed import TrackSource

from . import sim as _sim
from .settings import SitlSettings
from .gmti import encode_records
from .sim import Simulation


class SimThread:
    """A simulation paced at ``speedup`` times real time in a daemon thread.

    Use as a context manager; :meth:`stop` ends it within a step and closes
    the simulation's links.
    """

    def __init__(self, sim: Simulation, *, speedup: float = 1.0) -> None:
        self.sim = sim
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=_sim.run, kwargs={"sim": sim, "speedup": speedup, "stop": self._stop}, name="sitl", daemon=True
        )

    def start(self) -> SimThread:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        self.sim.close()

    def __enter__(self) -> SimThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass(frozen=True, slots=True, kw_only=True)
class VerifiedUpload:
    """How an upload verified by download ended.

    Attributes
    ----------
    ok : bool
        The downloaded mission equals the uploaded one.
    attempts : int
        Upload-and-download rounds used.
    duration_s : float
        Wall (clock) time of all rounds.
    reason : str
        ``verified``, or why the last round failed.
    uploads, downloads : tuple of MissionResult
        Every round's transfer results.
    """

    ok: bool
    attempts: int
    duration_s: float
    reason: str
    uploads: tuple[MissionResult, ...]
    downloads: tuple[MissionResult, ...]


def upload_verified(
    link: Link,
    items: Sequence[MissionItemLike],
    *,
    target_system: int,
    clock: Callable[[], float] = time.monotonic,
    policy: RetryPolicy = RetryPolicy(),
    attempts: int = 3,
    skip_home: bool = True,
    own_system: int = 255,
    rtt: RttEstimator | None = None,
    poll_s: float = 0.05,
) -> VerifiedUpload:
    """Upload ``items``, download, compare; repeat up to ``attempts`` rounds.

    A round counts as verified when the download equals the plan, even if the
    upload itself reported a failure (a lost final MISSION_ACK); a round whose
    upload succeeded but whose download differs (a partial write, as on
    ArduPilot) uploads again.  ``rtt``: the link's round-trip estimate
    (adaptive policies), kept across calls when the caller passes one.
    ``poll_s``: the longest wait on the link, wall seconds (keep it well
    below the timeouts in wall time when ``clock`` runs faster than it).
    """
    rtt = rtt if rtt is not None else RttEstimator()  # one round-trip estimate for every transfer, as the fleet keeps per vehicle
    t0 = clock()
    ups: list[MissionResult] = []
    downs: list[MissionResult] = []
    reason = "no attempt"
    for n in range(1, max(1, attempts) + 1):
        up = run(UploadMachine(items, target_system=target_system, own_system=own_system, policy=policy, rtt=rtt), link, clock, poll_s=poll_s)
        down = run(DownloadMachine(target_system=target_system, own_system=own_system, policy=policy, rtt=rtt), link, clock, poll_s=poll_s)
        ups.append(up)
        downs.append(down)
        if down.ok and same_mission(items, down.items, skip_home=skip_home):
            return VerifiedUpload(ok=True, attempts=n, duration_s=clock() - t0, reason="verified", uploads=tuple(ups), downloads=tuple(downs))
        check = f"download {down.reason}" if not down.ok else "downloaded mission differs"
        reason = f"upload {up.reason}, {check}"
    return VerifiedUpload(
        ok=False,
        attempts=len(ups),
        duration_s=clock() - t0,
        reason=f"mission upload to sysid {target_system} failed after {len(ups)} attempt(s): {reason}",
        uploads=tuple(ups),
        downloads=tuple(downs),
    )


class LockstepGcs:
    """Send, and wait for replies while stepping the simulation.

    Parameters
    ----------
    sim : Simulation
    link : Link
        The ground-station end.
    target_system : int
    """

    def __init__(self, sim: Simulation, link: Link, target_system: int = 1) -> None:
        self.sim = sim
        self.link = link
        self.target = target_system
        self.received: list[MavMessage] = []
        self._booted = False

    def send(self, msg: MavMessage) -> None:
        self.link.send(msg)

    def wait(self, predicate: Callable[[MavMessage], bool], timeout_s: float = 5.0) -> MavMessage | None:
        """Step until a message from the target matches (None after ``timeout_s`` simulated)."""
        end = self.sim.now_s + timeout_s
        while True:
            while (msg := self.link.recv(0.0)) is not None:
                self.received.append(msg)
                if msg.get_srcSystem() == self.target and predicate(msg):
                    return msg
            if self.sim.now_s >= end:
                return None
            self.sim.step()

    def wait_type(self, name: str, timeout_s: float = 5.0) -> MavMessage | None:
        return self.wait(lambda m: m.get_type() == name, timeout_s)

    def command_long(self, command: int, *params: float) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(_m.MAVLink_command_long_message(self.target, 1, command, 0, *p))
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        return None if ack is None else ack.result

    def set_mode(self, custom_mode: int) -> int | None:
        return self.command_long(_m.MAV_CMD_DO_SET_MODE, _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)

    def wait_booted(self, timeout_s: float = 10.0) -> bool:
        """Step until a HEARTBEAT past MAV_STATE_BOOT (as ArduPlane, the SITL refuses uploads until then)."""
        if not self._booted:
            hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.system_status != _m.MAV_STATE_BOOT, timeout_s)
            self._booted = hb is not None
        return self._booted

    def upload(self, items: Sequence[MavMessage], timeout_s: float = 10.0) -> int | None:
        """Upload items (answering MISSION_REQUEST and _INT); the final MISSION_ACK type.

        Waits first for the vehicle to have booted (:meth:`wait_booted`).
        """
        self.wait_booted()
        self.send(_m.MAVLink_mission_count_message(self.target, 1, len(items), 0))
        end = self.sim.now_s + timeout_s
        while self.sim.now_s < end:
            msg = self.wait(lambda m: m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"), end - self.sim.now_s)
            if msg is None:
                return None
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            self.send(items[msg.seq])
        return None

    def download(self, *, use_int: bool = True, timeout_s: float = 10.0) -> list[MavMessage] | None:
        """Download the mission (home included)."""
        self.send(_m.MAVLink_mission_request_list_message(self.target, 1, 0))
        count = self.wait_type("MISSION_COUNT", timeout_s)
        if count is None:
            return None
        out = []
        req = _m.MAVLink_mission_request_int_message if use_int else _m.MAVLink_mission_request_message
        want = "MISSION_ITEM_INT" if use_int else "MISSION_ITEM"
        for seq in range(count.count):
            self.send(req(self.target, 1, seq, 0))
            item = self.wait(lambda m, seq=seq: m.get_type() == want and m.seq == seq, timeout_s)
            if item is None:
                return None
            out.append(item)
        self.send(_m.MAVLink_mission_ack_message(self.target, 1, 0, 0))
        return out


def loiter_mission(
    origin: Origin, target_system: int, centre_m: tuple[float, float], radius_m: float, alt_m: float, *, waypoint_m: tuple[float, float] | None = None
) -> list[MavMessage]:
    """Home placeholder, an optional waypoint, then NAV_LOITER_UNLIM (frame 6, negative radius = CCW)."""

    def ll(p: tuple[float, float]) -> tuple[int, int]:
        lat, lon, _ = enu_to_geodetic(p[0], p[1], 0.0, lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m)
        return round(float(lat) * 1e7), round(float(lon) * 1e7)

    frame = _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [_m.MAVLink_mission_item_int_message(target_system, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)]
    if waypoint_m is not None:
        x, y = ll(waypoint_m)
        items.append(_m.MAVLink_mission_item_int_message(target_system, 1, len(items), frame, 16, 0, 1, 0, 0, 0, 0, x, y, alt_m, 0))
    x, y = ll(centre_m)
    items.append(_m.MAVLink_mission_item_int_message(target_system, 1, len(items), frame, 17, 0, 1, 0, 0, radius_m, 0, x, y, alt_m, 0))
    return items


class MemoryFeed(TrackSource):
    """The SITL's GMTI feed in memory, for lock-step tests: :meth:`publish` is the SITL's side, :meth:`poll` the daemon's.

    Pass it to :meth:`Simulation.add_feed` and to the daemon as its track source;
    the lines arrive as they would over UDP, one record per line, from a fixed sender.
    """

    spec = "memory"

    def __init__(self) -> None:
        self.lines: list[tuple[bytes, str]] = []

    def publish(self, records: list[dict]) -> None:
        for chunk in encode_records(records):
            self.lines.extend((ln, "127.0.0.1:9") for ln in chunk.split(b"\n") if ln.strip())

    def poll(self, now_s: float) -> list[tuple[bytes, str]]:
        out, self.lines = self.lines, []
        return out


def legacy_sensor(settings: SitlSettings) -> SitlSettings:
    """``settings`` with the legacy GMTI sensor (a scan a second with ids, stopped targets seen): for tests of
    planning and flight that want the whole picture from the first seconds, not the radar's (the default)."""
    return replace(settings, gmti=replace(settings.gmti, model="legacy"))
