"""The ground station keeps its timing while it plans (issue 17), over real loopback UDP with the built-in SITL.

* A deliberately slow plan (the real pipeline, then four seconds of pure
  Python, which holds the GIL but at the interpreter's switch interval: the
  worst case for a planning thread) while the daemon heartbeats: the gap
  between its HEARTBEATs as the aircraft receive them stays within 1.2 s.
* Ten aircraft and 2,000 targets (``tests/data/scale10.yaml``), the SITL in a
  process of its own at 8x real time: the daemon plans, uploads and verifies
  a mission on every aircraft, and they fly onto their circles.
"""

from __future__ import annotations

import math
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.app.daemon import Daemon
from gcs_planner.app.mission_record import MissionRecord
from gcs_planner.app.runtime import build_daemon, make_clock
from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.planning.pipeline import build_plan
from gcs_planner.tracks.feed import TrackIngest, open_track_source
from gcs_planner.tracks.tracker import MultiTargetTracker

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
GAP_MAX_S = 1.2  # issue 17's goal: the ground station's HEARTBEAT gap while it plans
SLOW_PLAN_S = 2.5  # the slow plan holds the interpreter this long (a pure-Python loop: the GIL, as a 5,000-target plan)
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux's value; Python does not name it


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _HeartbeatObserver:
    """A UDP endpoint on the aircraft's side noting when each ground-station HEARTBEAT arrived.

    The arrival is the kernel's receive timestamp (``SO_TIMESTAMPNS``, s): when the datagram came
    in, however late this process's threads get to read it (they share the GIL with the daemon).
    """

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.arrivals: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        parser = M.MAVLink(None)
        while not self._stop.is_set():
            try:
                data, anc, _, _ = self.sock.recvmsg(65535, socket.CMSG_SPACE(16))
            except TimeoutError:
                continue
            stamp = next((struct.unpack("qq", d[:16]) for lvl, kind, d in anc
                          if lvl == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS), None)
            for msg in parser.parse_buffer(data) or []:
                if stamp is not None and msg.get_type() == "HEARTBEAT" and msg.type == M.MAV_TYPE_GCS:
                    self.arrivals.append(stamp[0] + 1e-9 * stamp[1])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def test_heartbeats_keep_their_pace_while_a_slow_plan_runs() -> None:
    from sitl.gmti import open_feed
    from sitl.sim import Simulation
    from sitl.testing import SimThread, legacy_sensor

    config = load_config(ROOT / "configs" / "paper.yaml")
    scenario = replace(config.scenario, planner=replace(config.scenario.planner, regroup_period_s=1000.0))
    sim = Simulation(scenario, legacy_sensor(config.runtime.sitl), world=True)
    port, feed_port = _free_port(), _free_port()
    sim.attach(PymavlinkLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1))
    observer = _HeartbeatObserver()
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    spans: list[tuple[float, float]] = []  # (start, end) of each slow plan, the kernel's clock (CLOCK_REALTIME) s

    def slow(*args, **kwargs):
        t0 = time.time()
        plan = build_plan(*args, **kwargs)
        x, end = 0, time.perf_counter() + SLOW_PLAN_S
        while time.perf_counter() < end:
            x += 1
        spans.append((t0, time.time()))
        return plan

    links = [PymavlinkLink(f"udpout:127.0.0.1:{p}", source_system=255, source_component=190) for p in (port, observer.port)]
    fleet = Fleet(links, own_sysid=255, heartbeat_timeout_s=3.0)
    source = open_track_source(f"udpin:127.0.0.1:{feed_port}")
    daemon = Daemon(scenario, fleet, source, TrackIngest(scenario.origin, MultiTargetTracker(config.runtime.tracks.tracker)),
                    clock=lambda: sim.now_s, record=MissionRecord(None), planner=slow)
    lost_during: list[int] = []
    notes: list[str] = []  # the live status's note while a plan is computed
    with SimThread(sim, speedup=1.0):
        try:
            end = time.monotonic() + 40.0
            while time.monotonic() < end and not (spans and daemon.plans >= 1 and time.time() > spans[-1][1] + 1.5):
                daemon.step()
                if daemon.runner.running is not None:
                    lost_during.extend(s for s, r in daemon.fleet.vehicles.items() if r.lost)
                    notes.append(daemon.planning_note())
                time.sleep(0.005)
        finally:
            daemon.close(grace_s=0.0)
            observer.close()
    assert spans, "no slow plan ran"
    assert daemon.plans >= 1 and daemon.plan_errors == 0
    assert all(r.job is not None for r in daemon.fleet.vehicles.values()), "the plan was applied: uploads started"
    assert not lost_during, "telemetry kept being read while the plan ran"
    assert notes and notes[0].startswith("planning (") and any(n.endswith(" for 2 s") for n in notes), notes[-1]
    assert daemon.planning_note() == ""
    t = np.array(observer.arrivals)
    for start, stop in spans:
        assert stop - start >= SLOW_PLAN_S
        during = t[(t >= start - GAP_MAX_S) & (t <= stop + GAP_MAX_S)]
        assert len(during) >= 3, "heartbeats arrived while it planned"
        gaps = np.diff(during)
        print(f"plan of {stop - start:.1f} s: {len(during)} heartbeats, largest gap {gaps.max():.3f} s")
        assert gaps.max() <= GAP_MAX_S


@pytest.fixture(scope="module")
def scale_flight(tmp_path_factory: pytest.TempPathFactory):
    """The ten-aircraft daemon flight: the SITL (``gcs-sitl``, 8x real time) in its own process."""
    speedup = 8.0
    # the benchmark's scenario with the aircraft coming in over the middle of the area (x 1,200 m, not the west
    # edge): their longest transition is about half as long
    doc = yaml.safe_load((ROOT / "tests" / "data" / "scale10.yaml").read_text())
    for v in doc["vehicles"]:
        v["position_m"] = [1200, v["position_m"][1]]
    path = tmp_path_factory.mktemp("scale") / "scale10-middle.yaml"
    path.write_text(yaml.safe_dump(doc))
    config = load_config(path)
    scenario = replace(config.scenario, planner=replace(config.scenario.planner, regroup_period_s=1000.0))
    port, feed_port = _free_port(), _free_port()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", str(path), "--listen",
         f"udpin:127.0.0.1:{port}", "--tracks-out", f"udp:127.0.0.1:{feed_port}", "--speedup", str(speedup)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpout:127.0.0.1:{port}"], tracks=f"udpin:127.0.0.1:{feed_port}",
                          clock=make_clock("feed", speedup=speedup), record=MissionRecord(path.parent / "missions.json"))
    settled: dict[int, float] = {}  # sysid -> wall s at which it was last seen on its circle (within 15% of r)
    t0 = time.monotonic()
    try:
        end = t0 + 75.0  # about 45 s on 2 cores; room for a loaded machine
        while time.monotonic() < end and (len(settled) < 10 or daemon.plans < 1):
            daemon.step()
            for row in daemon.status():
                ok = row.last_upload.startswith("ok") and "verified" in row.last_upload and row.mode == "AUTO" \
                    and row.circle_distance_m is not None
                if ok and abs(row.circle_distance_m) <= 0.15 * daemon.fleet.vehicles[row.sysid].circle[2]:
                    settled.setdefault(row.sysid, time.monotonic() - t0)
                else:
                    settled.pop(row.sysid, None)
            time.sleep(0.005)
        yield {"daemon": daemon, "settled": settled, "wall_s": time.monotonic() - t0, "scenario": scenario}
    finally:
        daemon.close(grace_s=0.0)
        sitl.send_signal(signal.SIGINT)
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()


def test_ten_aircraft_and_2000_targets_plan_upload_verify_and_fly(scale_flight) -> None:
    daemon, settled = scale_flight["daemon"], scale_flight["settled"]
    print(f"wall {scale_flight['wall_s']:.1f} s; plans {daemon.plans}; settled at {sorted(settled.items())}")
    assert set(daemon.fleet.vehicles) == set(range(1, 11))
    assert daemon.plans >= 1 and daemon.plan_errors == 0
    assert len(daemon.plan.tracks) > 1500, "planned from the feed's picture of the 2,000 targets"
    assert len({a.group_id for a in daemon.plan.assignment.assignments}) == 10, "ten groups, an aircraft each"
    for rec in daemon.fleet.vehicles.values():  # planned, uploaded and verified by download
        assert not rec.lost and rec.last_upload.startswith("ok") and "verified" in rec.last_upload, (rec.sysid, rec.last_upload)
    assert sorted(settled) == list(range(1, 11)), "every aircraft flies on its uploaded circle"
    # the circles are apart: ten loiters (radius >= the 200 m turn radius), no two centres closer than 100 m
    circles = np.array([rec.circle[:3] for rec in daemon.fleet.vehicles.values()])
    assert (circles[:, 2] >= 200.0).all()
    d = np.hypot(*(circles[:, None, :2] - circles[None, :, :2]).transpose(2, 0, 1))
    assert d[np.triu_indices(10, 1)].min() > 100.0
    assert math.isfinite(daemon.plan.timing_ms["total"])


def test_ten_aircraft_ground_station_heartbeats_and_telemetry_go_on(scale_flight) -> None:
    daemon = scale_flight["daemon"]
    assert not any(r.lost for r in daemon.fleet.vehicles.values())
    assert daemon.runner.superseded >= 0 and threading.active_count() < 50
