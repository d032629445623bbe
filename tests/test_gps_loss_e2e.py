"""A GPS switched off mid-flight, end to end: the built-in SITL, the daemon, real UDP sockets.

Three aircraft, one UDP link each, the SITL paced at 20x real time in a thread and the
daemon on the simulation's clock (as tests/test_daemon_e2e.py). A second ground station
on its own link sets ``SIM_GPS_DISABLE`` on aircraft 2 by PARAM_SET: its GPS_RAW_INT
keeps the last fix for 4 s, then reports NO_GPS, while GLOBAL_POSITION_INT goes on (as
ArduPilot's SITL does). The aircraft drops out of the plan with one warning, and comes
back, in a re-plan that includes it, once the GPS is switched on again.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import replace

import pytest

from gcs_planner.app.runtime import build_daemon
from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.settings import LinkSettings

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 20.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_aircraft_without_gps_drops_out_of_the_plan_once_and_comes_back(caplog: pytest.LogCaptureFixture) -> None:
    from sitl.gmti import open_feed
    from sitl.sim import Simulation, run

    caplog.set_level(logging.INFO, logger="gcs_planner")
    config = load_config("configs/paper.yaml")
    base = config.scenario
    scenario = replace(base, planner=replace(base.planner, regroup_period_s=1000.0))  # plans on events only
    runtime = replace(config.runtime, link=LinkSettings(sysid=255, heartbeat_timeout_s=5.0, position_timeout_s=3.0))
    sim = Simulation(scenario, runtime.sitl, world=True, speedup=SPEEDUP)
    ports = [_free_port() for _ in range(3)]
    for i, port in enumerate(ports):
        sim.attach(PymavlinkLink(f"udpin:127.0.0.1:{port}", source_system=sim.sysids()[i], source_component=1), [i])
    ctl_port = _free_port()
    sim.attach(PymavlinkLink(f"udpin:127.0.0.1:{ctl_port}", source_system=sim.sysids()[1], source_component=1), [1])
    operator = PymavlinkLink(f"udpout:127.0.0.1:{ctl_port}", source_system=250, source_component=190)
    feed_port = _free_port()
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    daemon = build_daemon(scenario, runtime, connect=[f"udpout:127.0.0.1:{p}" for p in ports],
                          tracks=f"udpin:127.0.0.1:{feed_port}", clock=lambda: sim.now_s)
    stop = threading.Event()
    thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": SPEEDUP, "stop": stop}, daemon=True)
    thread.start()
    plans: list[tuple[float, str, tuple[int, ...]]] = []  # (sim time, reason, the aircraft planned for)
    began: dict[int, float] = {}  # plan index -> about when in sim time it began (at most this late)
    notes: list[tuple[float, str]] = []  # aircraft 2's status note while the GPS is off

    def until(t_s: float, wall_limit_s: float) -> None:
        end = time.monotonic() + wall_limit_s
        seen = daemon.plans
        while sim.now_s < t_s and time.monotonic() < end:
            daemon.step()
            if daemon.plans != seen and daemon.plan is not None and daemon.plan.assignment is not None:
                seen = daemon.plans
                reason = next(r.fields["reason"] for r in reversed(caplog.records)
                              if getattr(r, "fields", {}).get("event") == "plan")
                # when the plan began, in simulated time: planning takes wall time, which the SITL runs at 20x
                # (a 1.5 s plan on a loaded machine is 30 simulated seconds)
                began[len(plans)] = sim.now_s - SPEEDUP * daemon.plan.timing_ms.get("total", 0.0) / 1e3
                plans.append((sim.now_s, reason, tuple(sorted(a.vehicle_id for a in daemon.plan.assignment.assignments))))
            row = next((r for r in daemon.status() if r.sysid == 2), None)
            if row is not None and row.position_note:
                notes.append((sim.now_s, row.position_note))
            time.sleep(0.002)

    def gps(off: bool) -> float:
        operator.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE, 3))
        operator.send(m.MAVLink_param_set_message(2, 1, b"SIM_GPS_DISABLE", 1.0 if off else 0.0, m.MAV_PARAM_TYPE_INT8))
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and sim.params[1]["SIM_GPS_DISABLE"] != (1.0 if off else 0.0):
            daemon.step()
            time.sleep(0.002)
        assert sim.params[1]["SIM_GPS_DISABLE"] == (1.0 if off else 0.0), "the PARAM_SET arrived"
        return sim.now_s

    try:
        until(80.0, 60.0)
        assert plans and plans[-1][2] == (1, 2, 3), plans
        t_off = gps(True)
        until(t_off + 60.0, 60.0)
        t_on = gps(False)
        until(t_on + 60.0, 60.0)
    finally:
        stop.set()
        thread.join(10)
        daemon.close(grace_s=1.0)
        operator.close()
        sim.close()

    messages = [(r.levelname, r.getMessage()) for r in caplog.records]
    lost = [msg for level, msg in messages if level == "WARNING" and msg.startswith("sys 2:") and "not planned for" in msg]
    assert lost == ["sys 2: GPS fix lost (no GPS): not planned for"], lost  # once, though GPS_RAW_INT said so every second
    assert not [msg for _, msg in messages if msg.startswith("sys 2 lost")], "the link stayed up: never 'lost'"
    during = [(t, reason, v) for t, reason, v in plans if t_off < t < t_on]
    # the plan the loss triggers leaves sys 2 out, and so does every plan after it while the GPS is off (other
    # plans may come first: ArduPilot holds the last fix 4 s, and the live separation watch may ask for one)
    k = next((i for i, (_, reason, _) in enumerate(during) if reason == "sys 2 position lost"), None)
    assert k is not None and all(2 not in v for _, _, v in during[k:]), during
    assert all(reason != "sys 2 position lost" for _, reason, _ in during[:k]), during
    began_s = began[plans.index(during[k])]
    during = during[k:]
    # ArduPilot's GPS driver holds its last fix for 4 s before NO_GPS; then the daemon begins the plan within its
    # plan interval, or two when a plan for another reason (the live separation watch, a track change) was just made
    assert began_s - t_off <= 4.0 + 1.0 + 2 * daemon.options.min_replan_interval_s + 4.0, (during, began_s, t_off)
    assert notes and all(n == "GPS fix lost (no GPS)" for t, n in notes if t_off + 6.0 < t < t_on), set(notes)
    back = [msg for level, msg in messages if level == "INFO" and msg.startswith("sys 2: fresh positions")]
    assert back == ["sys 2: fresh positions with a 3-D fix again: planned for again"], back
    # the fix coming back triggers one plan that includes sys 2, and every plan after it does; plans for other
    # reasons, begun before the daemon saw the fix again, may finish first (as on a machine loaded by four workers)
    after = [(t, reason, v) for t, reason, v in plans if t > t_on]
    k = next((i for i, (_, reason, _) in enumerate(after) if reason == "sys 2 position back"), None)
    assert k is not None and all(v == (1, 2, 3) for _, _, v in after[k:]), after
    assert [reason for _, reason, _ in after].count("sys 2 position back") == 1, after
    assert not daemon.fleet.vehicles[2].lost and daemon.fleet.vehicles[2].position.usable
