"""The ground station against the built-in SITL over real UDP sockets, end to end.

Three aircraft, one UDP link each (as ArduPilot SITL instances), the GMTI
feed over UDP, the SITL paced at 20x real time in a thread and the daemon on
the simulation's clock.  A fourth endpoint serves MAVSDK, which downloads the
missions the daemon uploaded.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.link import MavMessage, PymavlinkLink
from gcs_planner.planning.visibility import boresight_towards, camera_visible
from gcs_planner.app.runtime import build_daemon
from gcs_planner.settings import LinkSettings

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 20.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Cuttable:
    """A real link that can be cut and restored: the aircraft 'stops' and 'restarts'."""

    def __init__(self, link: PymavlinkLink) -> None:
        self.link = link
        self.cut = False

    def send(self, msg: MavMessage) -> None:
        if not self.cut:
            self.link.send(msg)

    def write(self, data: bytes) -> None:
        if not self.cut:
            self.link.write(data)

    def recv(self, timeout_s: float = 0.0) -> MavMessage | None:
        msg = self.link.recv(timeout_s)
        return None if self.cut else msg

    def close(self) -> None:
        self.link.close()


@pytest.fixture(scope="module")
def flight():
    from sitl.gmti import open_feed
    from sitl.sim import Simulation, run
    from sitl.testing import legacy_sensor

    config = load_config("configs/paper.yaml")
    base = config.scenario
    # plans on events only (start, loss, recovery, track-count jumps), so that the
    # last stretch shows the aircraft settled on their circles
    scenario = replace(base, planner=replace(base.planner, regroup_period_s=1000.0))
    runtime = replace(config.runtime, link=LinkSettings(sysid=255, heartbeat_timeout_s=1.0))
    # the legacy sensor: track-count jumps (events) come in the first seconds, then the picture holds still, so
    # the aircraft settle; with the radar's smaller, shifting picture every jump moves the circle
    sim = Simulation(scenario, legacy_sensor(runtime.sitl), world=True, speedup=SPEEDUP)
    ports = [_free_port() for _ in range(3)]
    vehicle_links = []
    for i, port in enumerate(ports):
        link = _Cuttable(PymavlinkLink(f"udpin:127.0.0.1:{port}", source_system=sim.sysids()[i], source_component=1))
        sim.attach(link, [i])
        vehicle_links.append(link)
    mavsdk_port = _free_port()
    sim.attach(PymavlinkLink(f"udpout:127.0.0.1:{mavsdk_port}", source_system=sim.sysids()[0], source_component=1), [0])
    feed_port = _free_port()
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    daemon = build_daemon(
        scenario,
        runtime,
        connect=[f"udpout:127.0.0.1:{p}" for p in ports],
        tracks=f"udpin:127.0.0.1:{feed_port}",
        clock=lambda: sim.now_s,
    )
    truth: list = []
    stop = threading.Event()
    thread = threading.Thread(
        target=run, args=(sim,), kwargs={"speedup": SPEEDUP, "stop": stop, "on_second": lambda s: truth.append(sim.truth())}, daemon=True
    )
    thread.start()
    events: list[tuple[float, str]] = []
    log_plans: list[tuple[float, tuple[int, ...]]] = []

    def until(t_s: float, wall_limit_s: float) -> None:
        end = time.monotonic() + wall_limit_s
        seen_plans = daemon.plans
        while sim.now_s < t_s and time.monotonic() < end:
            daemon.step()
            rec = daemon.fleet.vehicles.get(2)
            if rec is not None and rec.lost and not any(what == "lost" for _, what in events):
                events.append((sim.now_s, "lost"))  # when the ground station knew (1 s of wall time: 20 s simulated)
            if daemon.plans != seen_plans and daemon.plan is not None and daemon.plan.assignment is not None:
                seen_plans = daemon.plans
                log_plans.append((sim.now_s, tuple(sorted(a.vehicle_id for a in daemon.plan.assignment.assignments))))
            time.sleep(0.002)

    try:
        until(100.0, 60.0)
        vehicle_links[1].cut = True  # aircraft 2 falls silent
        events.append((sim.now_s, "cut"))
        until(160.0, 60.0)
        lost_seen = daemon.fleet.vehicles[2].lost
        vehicle_links[1].cut = False  # and comes back
        events.append((sim.now_s, "restored"))
        until(300.0, 90.0)
        yield {"sim": sim, "daemon": daemon, "truth": truth, "events": events, "plans": log_plans, "lost_seen": lost_seen,
               "scenario": scenario, "mavsdk_port": mavsdk_port}
    finally:
        stop.set()
        thread.join(10)
        daemon.close(grace_s=1.0)
        sim.close()


def test_every_aircraft_flies_its_uploaded_circle(flight) -> None:
    sim, daemon, truth = flight["sim"], flight["daemon"], flight["truth"]
    assert sim.now_s >= 299.0, "the simulation kept up"
    assert daemon.plans >= 3
    last = truth[-20:]
    for i, sysid in enumerate(sim.sysids()):
        rec = daemon.fleet.vehicles[sysid]
        assert rec.circle is not None and rec.last_upload.startswith("ok"), rec.last_upload
        assert last[-1].modes[i] == "AUTO"
        cx, cy, r, *_ = rec.circle
        # the circle is where the last uploaded mission loiters; give the aircraft time to capture it
        d = np.array([math.hypot(t.aircraft_xyz_m[i, 0] - cx, t.aircraft_xyz_m[i, 1] - cy) for t in last[-5:]])
        assert np.all(np.abs(d - r) <= 0.15 * r), (sysid, d, r)


def test_visible_fraction_is_reported(flight) -> None:
    scenario, daemon, truth = flight["scenario"], flight["daemon"], flight["truth"]
    fractions = []
    for t in truth[-60:]:
        inside = scenario.area.contains(t.target_xy_m)
        tgt = np.column_stack([t.target_xy_m[inside], np.zeros(int(inside.sum()))])
        centroid = {g.id: g.centroid_m for g in daemon.plan.grouping.groups}
        aims = np.array([centroid.get(daemon.fleet.vehicles[s].assigned_group, (0.0, 0.0)) for s in t.sysids])
        bore = boresight_towards(t.aircraft_xyz_m, np.column_stack([aims, np.zeros(len(aims))]))
        fractions.append(camera_visible(daemon.context.los, t.aircraft_xyz_m, bore, tgt, scenario.camera).any(axis=0).mean())
    assert 0.3 < float(np.mean(fractions)) <= 1.0


def test_stopped_aircraft_is_rediscovered_and_planned_again(flight) -> None:
    events, plans = flight["events"], flight["plans"]
    assert flight["lost_seen"], "the silent aircraft was marked lost"
    at = {what: t for t, what in events}
    t_back = at["restored"]
    # every plan made while the ground station knew aircraft 2 lost leaves it out (before it knew, it may not)
    during = [v for t, v in plans if at["lost"] <= t < t_back]
    after = [v for t, v in plans if t > t_back]
    assert during and all(2 not in v for v in during), "re-planned for the two remaining aircraft"
    assert after and (1, 2, 3) in after, "planned for again once it came back"
    assert not flight["daemon"].fleet.vehicles[2].lost


def test_mavsdk_downloads_the_uploaded_mission(flight) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw

    daemon, sim = flight["daemon"], flight["sim"]
    from sitl.sim import run

    stop = threading.Event()
    thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": SPEEDUP / 4, "stop": stop}, daemon=True)
    thread.start()
    md = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(md.add_any_connection(f"udpin://127.0.0.1:{flight['mavsdk_port']}")) == 0
        system = md.first_autopilot(15.0)
        assert system is not None and system.get_system_id() == 1
        back = MissionRaw(system).download_mission()
    finally:
        stop.set()
        thread.join(10)
        md.destroy()
    job = daemon.fleet.vehicles[1].job
    planned = job.items
    assert len(back) == len(planned)
    for got, want in zip(back[1:], planned[1:], strict=True):  # item 0 is ArduPilot's home
        assert got.command == want.command
        assert (got.x, got.y) == (want.x, want.y)
        assert want.frame == 5 and got.frame == 0  # absolute (AMSL), downloaded as ArduPlane does: 0 for 5
        assert got.param3 == pytest.approx(math.trunc(want.param3))
        assert got.z == pytest.approx(want.z, abs=0.01)
