"""Phase keeping on shared circles: the spacing law, and in the closed loop."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_scenario
from gcs_planner.errors import InputError
from gcs_planner.planning.phasing import phase_errors, spacing_speeds
from gcs_planner.sim.montecarlo import run_map
from gcs_planner.sim.settings import MonteCarloSettings

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"
LAW = dict(radius_m=400.0, cruise_m_s=25.0, speed_min_m_s=20.0, speed_max_m_s=30.0, gain_1_s=0.03,
           deadband_rad=math.radians(5))

angles = st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=6)


def test_even_spacing_flies_cruise_and_bunching_is_opened() -> None:
    even = np.radians([10.0, 130.0, 250.0])
    np.testing.assert_allclose(phase_errors(even, ccw=True), 0.0, atol=1e-12)
    np.testing.assert_allclose(spacing_speeds(even, ccw=True, **LAW), 25.0)
    bunched = np.radians([0.0, 10.0, 240.0])
    v = spacing_speeds(bunched, ccw=True, **LAW)
    assert v[1] == 30.0  # ahead of the 0 deg one but far behind its slot: speeds up into the gap
    assert v[0] < 25.0 and v[2] < 25.0
    # clockwise flight reverses who is ahead
    np.testing.assert_allclose(spacing_speeds(-bunched, ccw=False, **LAW), v)


@settings(max_examples=60, deadline=None)
@given(th=angles, ccw=st.booleans(), shift=st.floats(-7.0, 7.0), seed=st.integers(0, 1000))
def test_errors_are_balanced_and_invariant(th: list[float], ccw: bool, shift: float, seed: int) -> None:
    th_a = np.array(th)
    e = phase_errors(th_a, ccw=ccw)
    assert np.all(np.abs(e) <= math.pi + 1e-12)
    u = np.sort(np.remainder((1 if ccw else -1) * th_a, 2 * math.pi)) - 2 * math.pi * np.arange(len(th_a)) / len(th_a)
    if abs(np.exp(1j * u).sum()) > 1e-6:  # a mean direction exists
        assert abs(np.sin(e).sum()) < 1e-9  # the reference is the circular mean of the slot offsets
    perm = np.random.default_rng(seed).permutation(len(th_a))
    a = np.sort(np.remainder(th_a, 2 * math.pi))
    distinct = np.min(np.diff(np.r_[a, a[0] + 2 * math.pi])) > 1e-6
    if distinct:  # ties (or near ties) may be ordered either way
        np.testing.assert_allclose(np.sin(phase_errors(th_a + shift, ccw=ccw)), np.sin(e), atol=1e-9)  # rotation
        np.testing.assert_allclose(phase_errors(th_a[perm], ccw=ccw), e[perm], atol=1e-9)
    v = spacing_speeds(th_a, ccw=ccw, **LAW)
    assert np.all((v >= 20.0) & (v <= 30.0))


def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="finite"):
        phase_errors(np.array([0.0, np.nan]), ccw=True)
    with pytest.raises(InputError, match="envelope"):
        spacing_speeds(np.zeros(2), ccw=True, **(LAW | {"cruise_m_s": 35.0}))
    assert phase_errors(np.array([1.0]), ccw=True).tolist() == [0.0]


def _final_errors_deg(keep: bool, index: int) -> np.ndarray:
    base = load_scenario(PAPER)
    base = replace(base, planner=replace(base.planner, loiter=replace(base.planner.loiter, phase_keeping=keep)))
    r = run_map(base, MonteCarloSettings(maps=index + 1, minutes=5.0, seed=1, snapshots=index + 1, evasion_trigger="nadir"), index,
                clock=lambda: 0.0)
    [(center, radius, group)] = r.snapshot["circles"]
    assert group == -2
    with np.load(__import__("io").BytesIO(r.npz)) as z:
        xy = z["uav_xyz_m"][-1, :, :2].astype(float)
    rel = xy - np.asarray(center)
    np.testing.assert_allclose(np.hypot(*rel.T), radius, atol=30.0)  # all on the shared circle
    return np.degrees(np.abs(phase_errors(np.arctan2(rel[:, 1], rel[:, 0]), ccw=True)))


@pytest.mark.slow
@pytest.mark.integration
def test_a_bunched_fleet_ends_evenly_spaced_in_the_closed_loop() -> None:
    # map 3 of seed 1, targets fleeing the nadir camera (as when this map was picked): the aircraft start together,
    # far off even spacing; the joins and phase keeping space them
    assert _final_errors_deg(True, 3).max() < 10.0


def test_aircraft_near_their_slots_fly_on_and_phase_keeping_takes_up_the_rest() -> None:
    from gcs_planner.planning.pipeline import build_plan

    s = load_scenario(PAPER)
    first = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [c] = first.circles
    sign = 1.0 if c.direction == "ccw" else -1.0

    def placed(phases_deg: list[float]) -> tuple:
        return tuple(
            replace(v, position_m=(c.center_m[0] + c.radius_m * math.cos(math.radians(p)),
                                   c.center_m[1] + c.radius_m * math.sin(math.radians(p))),
                    course_rad=math.radians(p) + sign * math.pi / 2)
            for v, p in zip(s.vehicles, phases_deg, strict=True)
        )

    # 10 degrees off even spacing: every aircraft flies on round the circle (phase keeping gains 10 degrees of a
    # 480 m circle in about 17 s at 5 m/s, sooner than any loop that meets the phase)
    near = build_plan(s.targets, placed([0.0, 130.0, 240.0]), s, rng=np.random.default_rng(1), clock=lambda: 0.0,
                      previous=first)
    assert all(tr.join_time_s <= 1.0 for tr in near.transitions), [tr.join_time_s for tr in near.transitions]
    assert not any("off the even spacing" in w for w in near.warnings), near.warnings
    assert sorted(a.slot for a in near.assignment.assignments) == [0, 1, 2]
    # without phase keeping nothing takes the 10 degrees up (no shortest path from on the circle meets it): a warning
    off = replace(s, planner=replace(s.planner, loiter=replace(s.planner.loiter, phase_keeping=False)))
    plan = build_plan(off.targets, placed([0.0, 130.0, 240.0]), off, rng=np.random.default_rng(1), clock=lambda: 0.0,
                      previous=first)
    [w] = [w for w in plan.warnings if "off the even spacing" in w]
    assert "10.0 deg" in w and "phase keeping" not in w, w


def test_plan_speeds_only_once_every_vehicle_flies_the_shared_circle() -> None:
    from gcs_planner.planning.phasing import plan_speeds
    from gcs_planner.planning.pipeline import build_plan

    s = load_scenario(PAPER)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [c] = plan.circles
    ang = np.radians([0.0, 10.0, 240.0])
    pos = {v: (c.center_m[0] + c.radius_m * math.cos(a), c.center_m[1] + c.radius_m * math.sin(a))
           for v, a in zip((1, 2, 3), ang, strict=True)}
    along = {v: float(a + math.pi / 2) for v, a in zip((1, 2, 3), ang, strict=True)}  # ccw tangent
    kw = dict(airframe=s.airframe, settings=s.planner.loiter)
    v = plan_speeds(plan, pos, along, **kw)
    assert set(v) == {1, 2, 3} and v[2] == 30.0 and v[1] < 25.0 and v[3] < 25.0
    crossing = along | {3: along[3] + math.pi / 2}  # vehicle 3 crosses the ring on its transition
    assert plan_speeds(plan, pos, crossing, **kw) == {1: 25.0, 2: 25.0}
    off = replace(s.planner.loiter, phase_keeping=False)
    assert plan_speeds(plan, pos, along, airframe=s.airframe, settings=off) == {}
