"""The daemon's live separation watch against the built-in SITL, in lock-step over in-memory MAVLink links.

Two aircraft fly an operator's missions head-on at the same altitude, north of the area (the daemon,
``take_over`` off, leaves them alone); the third is planned for.  The daemon must predict the loss from
their reported positions: one WARNING per onset, the pair in the live status, a re-plan with the pair as
its reason, and an INFO line once they are apart.  And the paper's start (three aircraft 20 m apart at
100 m) must not be warned about while they climb or descend to their layers.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path

import pytest
from rich.console import Console

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.app.daemon import Daemon, DaemonOptions
from gcs_planner.app.terminal import status_table
from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.tracks.feed import TrackIngest
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, MemoryFeed, legacy_sensor, loiter_mission

ROOT = Path(__file__).resolve().parents[1]
_LOG = "gcs_planner.app.daemon"


def _rig(*, options: DaemonOptions = DaemonOptions()):
    config = load_config(ROOT / "configs" / "paper.yaml")
    scenario = replace(config.scenario, planner=replace(config.scenario.planner, regroup_period_s=60.0))
    sim = Simulation(scenario, legacy_sensor(replace(config.runtime.sitl, start="airborne")), world=True)
    feed = MemoryFeed()
    sim.add_feed(feed)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    fleet = Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0)
    daemon = Daemon(scenario, fleet, feed, TrackIngest(scenario.origin, MultiTargetTracker()), options=options,
                    clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s, runner=InlinePlanRunner())
    return scenario, sim, daemon


def _run(sim: Simulation, daemon: Daemon, seconds: float, each_second=None) -> None:
    per_s = int(round(sim.settings.rate_hz))
    for _ in range(int(round(seconds))):
        for _ in range(per_s):
            sim.step()
            daemon.step()
        if each_second is not None:
            each_second()


def _separation_records(caplog: pytest.LogCaptureFixture) -> list[logging.LogRecord]:
    return [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "separation"]


def _head_on(scenario, sim: Simulation) -> None:
    """sys 1 and sys 2, 3 km apart 2.5 km north of the area at 100 m, on reciprocal courses 40 m apart: an
    operator's missions (a waypoint beyond the other aircraft, then a loiter there), in AUTO."""
    h = sim.settings.home_above_origin_m
    for sysid, (x0, y0, psi, wp) in {1: (-1500.0, 2500.0, 0.0, (3500.0, 2500.0)),
                                     2: (1500.0, 2540.0, math.pi, (-3500.0, 2540.0))}.items():
        i = sim.sysids().index(sysid)
        sim.state.x_m[i], sim.state.y_m[i], sim.state.psi_rad[i] = x0, y0, psi
        op, op_vehicle = MemoryLink.pair(a_system=250, b_system=sysid)
        sim.attach(op_vehicle)
        gcs = LockstepGcs(sim, op, target_system=sysid)
        assert gcs.upload(loiter_mission(scenario.origin, sysid, wp, 150.0, 100.0 - h, waypoint_m=wp)) == M.MAV_MISSION_ACCEPTED
        assert gcs.set_mode(10) == M.MAV_RESULT_ACCEPTED  # ArduPlane AUTO


@pytest.mark.slow
def test_head_on_pair_is_warned_once_shown_replanned_for_and_cleared(caplog: pytest.LogCaptureFixture) -> None:
    scenario, sim, daemon = _rig(options=DaemonOptions(take_over=False))
    _head_on(scenario, sim)
    caplog.set_level(logging.INFO, logger=_LOG)
    shown: list[tuple[float, list[str], str]] = []  # (time, the daemon's separation warnings, the live status as text)
    distance: list[tuple[float, float]] = []

    def watch() -> None:
        t = sim.truth()
        i, j = (t.sysids.tolist().index(s) for s in (1, 2))
        distance.append((sim.now_s, math.hypot(*(t.aircraft_xyz_m[i, :2] - t.aircraft_xyz_m[j, :2]))))
        console = Console(record=True, width=200)
        console.print(status_table(daemon.status(), tracks=daemon.track_count(), plans=daemon.plans,
                                   warnings=daemon.current_warnings(), separation=daemon.separation_warnings()))
        shown.append((sim.now_s, daemon.separation_warnings(), console.export_text()))

    _run(sim, daemon, 90.0, watch)
    assert daemon.left_alone == {1, 2} and daemon.plans >= 1  # sys 3 is planned for

    records = _separation_records(caplog)
    warned = [r for r in records if r.fields["state"] == "warning"]
    [w] = warned  # one warning for the one onset, none for sys 3
    assert w.levelno == logging.WARNING and w.fields["sysids"] == [1, 2]
    msg = w.getMessage()
    assert msg.startswith("sys 1 and sys 2: predicted loss of separation in ") and msg.endswith(": re-planning")
    assert 20.0 <= w.fields["in_s"] <= 30.0, "predicted from the reported positions, about 30 s ahead"
    warned_at = w.created
    # predicted well before they met: when warned, they were more than 150 m + 20 s of closing apart
    t_warn = next(t for t, s, _ in shown if s)
    assert dict(distance)[t_warn] > 1000.0

    # the live status shows the pair while the prediction lasts, and not after
    on = [t for t, s, _ in shown if s]
    assert on == [t for t, *_ in shown if t_warn <= t <= on[-1]], "shown without a gap, from the onset to the clear"
    for t, s, text in shown:
        if s:
            assert s[0].startswith("sys 1 and sys 2: predicted loss of separation")
            assert "1 separation warning(s):" in text and "sys 1 and sys 2: predicted loss of separation" in text
        else:
            assert "separation warning" not in text

    # a re-plan with the pair as its reason followed, at most one per 10 s
    replans = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan"
               and r.fields["reason"] == "sys 1/sys 2 separation"]
    assert replans and replans[0].created >= warned_at
    times = [r.fields["plan"] for r in replans]
    assert len(times) == len(set(times))
    rounds = [t for t, s, _ in shown if s]
    assert len(replans) <= math.ceil((rounds[-1] - rounds[0] + 1.0) / 10.0)

    # cleared once apart, at INFO, after they passed each other
    [c] = [r for r in records if r.fields["state"] == "cleared"]
    assert c.levelno == logging.INFO and c.getMessage() == "sys 1 and sys 2: separation clear again (no loss predicted within 30 s)"
    t_min = min(distance, key=lambda x: x[1])[0]
    assert min(d for _, d in distance) < 150.0  # they did lose separation (left alone, nobody moved them)
    k = [t for t, _ in distance].index(on[-1])
    assert on[-1] > t_min and distance[k + 1][1] > 140.0, "cleared once they had passed and were apart"
    assert not daemon.separation_warnings()


@pytest.mark.slow
def test_the_paper_start_is_not_warned_about_while_the_aircraft_take_their_layers(caplog: pytest.LogCaptureFixture) -> None:
    scenario, sim, daemon = _rig()
    caplog.set_level(logging.INFO, logger=_LOG)
    shown: list[list[str]] = []
    _run(sim, daemon, 90.0, lambda: shown.append(daemon.separation_warnings()))
    assert daemon.plans >= 1 and all(r.last_upload.startswith("ok") for r in daemon.fleet.vehicles.values())
    records = _separation_records(caplog)
    assert not [r for r in records if r.levelno >= logging.WARNING], [r.getMessage() for r in records]
    assert not any(shown), "nothing shown in the live status"
    # at most one INFO line, naming the pairs the plan expects to start inside the minima
    expected = [r for r in records if r.fields["state"] == "expected"]
    assert len(expected) <= 1 and len(records) == len(expected)
    if expected:
        assert "as plan 1 expects" in expected[0].getMessage()
    assert not any(getattr(r, "fields", {}).get("reason", "").endswith("separation") for r in caplog.records)
