"""The closed loop on the loiter radius: the lap measurement (pure) and the daemon against the built-in SITL."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.planning.radius import RadiusLoop, commanded_radius_m, lap_radius, next_gain, swept_rad


def _circle(center: tuple[float, float], r: float, turns: float, n: int, phase: float = 0.3, ccw: bool = True) -> np.ndarray:
    a = phase + (1 if ccw else -1) * np.linspace(0.0, 2 * math.pi * turns, n)
    return np.column_stack([center[0] + r * np.cos(a), center[1] + r * np.sin(a)])


def test_a_full_lap_gives_its_radius_and_fitted_centre() -> None:
    pts = _circle((100.0, -50.0), 219.0, 1.3, 300)
    lap = lap_radius(pts, (100.0, -50.0))
    assert lap is not None and lap.radius_m == pytest.approx(219.0, abs=1e-6)
    assert lap.fit_radius_m == pytest.approx(219.0, abs=1e-6)
    assert lap.fit_center_m == pytest.approx((100.0, -50.0), abs=1e-6)
    assert 200 < lap.samples < 300 and lap.start > 0  # the newest lap only


def test_less_than_a_lap_is_no_measurement() -> None:
    assert lap_radius(_circle((0.0, 0.0), 150.0, 0.95, 200), (0.0, 0.0)) is None
    assert lap_radius(np.zeros((5, 2)), (0.0, 0.0)) is None


def test_an_off_centre_lap_shows_in_the_fit_not_only_the_mean() -> None:
    pts = _circle((30.0, 0.0), 150.0, 1.0 + 1e-3, 400)  # flown 30 m east of the planned centre (wind)
    lap = lap_radius(pts, (0.0, 0.0))
    assert lap is not None
    assert lap.fit_center_m == pytest.approx((30.0, 0.0), abs=1e-6) and lap.fit_radius_m == pytest.approx(150.0, abs=1e-6)
    assert lap.radius_m > 150.0  # the mean distance from the planned centre is larger


def test_the_gain_lands_in_one_step_for_a_proportional_bias_and_keeps_inside_the_deadband() -> None:
    g = next_gain(1.0, 150.0, 166.2)  # ArduPlane SITL: 150 m flown at 166 m
    assert commanded_radius_m(150.0, g) == 136.0
    assert next_gain(g, 150.0, 150.9) == g  # within 1%: kept
    assert next_gain(1.0, 150.0, 300.0) == RadiusLoop().gain_min  # bounded
    assert next_gain(1.0, 150.0, 100.0) == RadiusLoop().gain_max


@settings(max_examples=200, deadline=None)
@given(bias=st.floats(0.85, 1.18), planned=st.floats(60.0, 800.0), laps=st.integers(1, 4))
def test_the_loop_converges_to_the_planned_radius_and_stays_bounded(bias: float, planned: float, laps: int) -> None:
    """An autopilot that flies ``bias x commanded``: within a few laps the flown radius is within 1% of the plan (+ rounding)."""
    loop = RadiusLoop()
    gain = 1.0
    for _ in range(laps + 2):
        cmd = commanded_radius_m(planned, gain)
        gain = next_gain(cmd / planned, planned, bias * cmd, loop)
        assert loop.gain_min <= gain <= loop.gain_max
    flown = bias * commanded_radius_m(planned, gain)
    assert abs(flown - planned) <= loop.deadband * planned + bias * 1.0  # + one metre of rounding up
    assert commanded_radius_m(planned, gain) >= planned * gain - 1e-6  # never tighter than asked


@settings(max_examples=100, deadline=None)
@given(r=st.floats(20.0, 2000.0), cx=st.floats(-1e4, 1e4), cy=st.floats(-1e4, 1e4), turns=st.floats(1.02, 3.0),
       n=st.integers(40, 400), ccw=st.booleans())
def test_any_lap_measures_its_radius(r: float, cx: float, cy: float, turns: float, n: int, ccw: bool) -> None:
    pts = _circle((cx, cy), r, turns, n, ccw=ccw)
    lap = lap_radius(pts, (cx, cy))
    if 2 * math.pi * turns * (1 - 1.0 / n) < 2 * math.pi + 2 * math.pi * turns / n:
        return  # fewer than a lap between samples
    assert lap is not None and lap.radius_m == pytest.approx(r, rel=1e-6)
    assert swept_rad(pts[lap.start:], (cx, cy)) >= 2 * math.pi - 1e-9


# ----------------------------------------------------------------------------- the daemon, built-in SITL in lock-step


@pytest.mark.slow
@pytest.mark.integration
def test_daemon_corrects_the_radius_the_sitl_flies_wide_and_keeps_it_across_plans() -> None:
    from test_daemon_lockstep import _run  # the lock-step rig of the daemon tests
    from sitl.testing import MemoryFeed

    from gcs_planner.app.daemon import Daemon, DaemonOptions
    from gcs_planner.config.loader import load_config
    from gcs_planner.mav_enums import MAV_CMD_NAV_LOITER_UNLIM
    from gcs_planner.mavlink.fleet import Fleet
    from gcs_planner.mavlink.link import MemoryLink
    from gcs_planner.tracks.feed import TrackIngest
    from gcs_planner.tracks.tracker import MultiTargetTracker
    from sitl.sim import Simulation
    from test_daemon_lockstep import ROOT

    config = load_config(ROOT / "configs" / "paper.yaml")
    base = config.scenario
    # 1000 m above sea level the SITL flies a loiter ~10% wide (ArduPlane's EAS2TAS^2 scaling), as ArduPlane SITL does
    one = replace(base, origin=replace(base.origin, alt_m=1000.0), vehicles=base.vehicles[:1],
                  planner=replace(base.planner, regroup_period_s=1000.0))
    sim = Simulation(one, replace(config.runtime.sitl, start="airborne", rate_hz=50), world=False)
    feed = MemoryFeed()
    sim.add_feed(feed)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    daemon = Daemon(one, Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0), feed, TrackIngest(one.origin, MultiTargetTracker()),
                    options=DaemonOptions(), clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s,
                    runner=InlinePlanRunner())
    _run(sim, daemon, 240.0)
    sysid = one.vehicles[0].sysid
    rec = daemon.fleet.vehicles[sysid]
    planned = rec.circle[2]
    gain = daemon.radius_gain.get(sysid)
    assert gain is not None and 0.85 < gain < 0.97, gain  # corrected inwards
    loiter = next(it for it in rec.job.items if it.command == MAV_CMD_NAV_LOITER_UNLIM)
    assert abs(loiter.param3) == commanded_radius_m(planned, gain)
    # what the SITL flies now: the planned radius within 3%
    xy = sim.truth().aircraft_xyz_m[0, :2]
    assert abs(math.hypot(xy[0] - rec.circle[0], xy[1] - rec.circle[1]) - planned) < 0.03 * planned
    # a new plan for the same aircraft carries the correction (kept across plans)
    items = daemon._prepare(rec, daemon.plan.missions[sysid], daemon.vehicle_states()[0][1])
    lo = next(it for it in items if it.command == MAV_CMD_NAV_LOITER_UNLIM)
    assert abs(lo.param3) == commanded_radius_m(math.ceil(planned - 1e-9), gain)
