"""Group-to-vehicle assignment."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gcs_planner.errors import InputError
from gcs_planner.model import Airframe, VehicleState
from gcs_planner.planning.assign import AssignmentSettings, assign_groups, jaccard_matrix, transition_times
from gcs_planner.planning.transition import CircleSpec, plan_transition

AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)


def _v(i: int, x: float, y: float, course: float = 0.0) -> VehicleState:
    return VehicleState(id=i, sysid=i, position_m=(x, y), course_rad=course, speed_m_s=25.0, alt_m=100.0)


def _c(x: float, y: float, r: float = 250.0, d: str = "ccw") -> CircleSpec:
    return CircleSpec(center_m=(x, y), radius_m=r, altitude_m=100.0, direction=d)  # type: ignore[arg-type]


def test_times_match_single_transitions() -> None:
    vs = [_v(1, 0, 0), _v(2, 2000, 500, 2.0)]
    cs = [_c(800, 0), _c(-500, 900, 300, "cw"), _c(2500, 2500)]
    t = transition_times(vs, cs, AIRFRAME)
    assert t.shape == (2, 3)
    for i, v in enumerate(vs):
        for j, c in enumerate(cs):
            assert t[i, j] == pytest.approx(plan_transition(v, c, AIRFRAME).join_time_s, rel=1e-9)


def test_total_time_is_minimal_over_permutations() -> None:
    rng = np.random.default_rng(8)
    for _ in range(5):
        vs = [_v(i, *rng.uniform(-2000, 2000, 2), rng.uniform(-math.pi, math.pi)) for i in range(4)]
        cs = [_c(*rng.uniform(-1500, 1500, 2), rng.uniform(200, 350)) for _ in range(4)]
        res = assign_groups(vs, [10, 11, 12, 13], cs, [{1}, {2}, {3}, {4}], AIRFRAME)
        t = res.times_s
        best = min(sum(t[i, p[i]] for i in range(4)) for p in itertools.permutations(range(4)))
        assert res.total_time_s == pytest.approx(best, rel=1e-9)
        assert sorted(a.group_id for a in res.assignments) == [10, 11, 12, 13]
        assert [a.vehicle_id for a in res.assignments] == [0, 1, 2, 3]
        assert all(a.n_sharing == 1 and a.slot == 0 and a.join_angle_rad is None for a in res.assignments)


def test_more_groups_than_vehicles_plans_the_largest() -> None:
    vs = [_v(1, 0, 0), _v(2, 100, 100)]
    cs = [_c(0, 3000), _c(500, 0), _c(-3000, 0)]
    res = assign_groups(vs, [0, 1, 2], cs, [set(range(10)), {50}, set(range(20, 40))], AIRFRAME)
    assert {a.group_id for a in res.assignments} == {0, 2}
    assert res.unplanned_groups == (1,)
    assert any("3 groups for 2 vehicle(s)" in w for w in res.warnings)


def test_more_vehicles_than_groups_share_circles_evenly() -> None:
    vs = [_v(i, -1500.0 + 300 * i, -1200.0 + 100 * i, 0.3 * i) for i in range(1, 6)]
    cs = [_c(0, 0, 250), _c(1500, 200, 300, "cw")]
    res = assign_groups(vs, [0, 1], cs, [set(range(30)), set(range(30, 40))], AIRFRAME)
    counts = {g: sum(a.group_id == g for a in res.assignments) for g in (0, 1)}
    assert counts == {0: 3, 1: 2}  # extras go to the larger group first
    for g, c in enumerate(cs):
        members = sorted((a for a in res.assignments if a.group_id == g), key=lambda a: a.slot)
        assert [a.slot for a in members] == list(range(len(members)))
        assert all(a.n_sharing == len(members) for a in members)
        s = 1.0 if c.direction == "ccw" else -1.0
        lead = members[0].phase_rad
        for a in members:
            tr = plan_transition(vs[a.vehicle_id - 1], c, AIRFRAME, join_angle_rad=a.join_angle_rad)
            achieved = tr.join_angle_rad - s * (25.0 / c.radius_m) * tr.join_time_s
            assert abs(math.remainder(achieved - a.phase_rad, 2 * math.pi)) <= a.phase_error_rad + 1e-3
            assert tr.join_time_s == pytest.approx(a.transition_time_s, abs=1e-6)
            wanted = lead - s * 2 * math.pi * a.slot / len(members)
            assert abs(math.remainder(a.phase_rad - wanted, 2 * math.pi)) < 1e-9
        assert all(a.phase_error_rad < math.radians(5) for a in members)


def test_hysteresis_keeps_a_vehicle_on_its_continuing_group() -> None:
    # Two vehicles, two circles; swapping saves a little time.
    vs = [_v(1, -100, 0), _v(2, 1100, 0)]
    cs = [_c(0, 900), _c(1000, 900)]
    targets = [set(range(0, 10)), set(range(10, 20))]
    free = assign_groups(vs, [0, 1], cs, targets, AIRFRAME)
    free_groups = {a.vehicle_id: a.group_id for a in free.assignments}
    # Previous plan had them the other way round.
    swapped = {vid: targets[1 - g] for vid, g in free_groups.items()}
    t = free.times_s
    gain = (t[0, 1 - free_groups[1]] + t[1, 1 - free_groups[2]]) - (t[0, free_groups[1]] + t[1, free_groups[2]])
    assert gain > 0
    keep = assign_groups(vs, [0, 1], cs, targets, AIRFRAME, previous=swapped,
                         settings=AssignmentSettings(hysteresis_s=gain / 2 + 1.0))
    assert {a.vehicle_id: a.group_id for a in keep.assignments} == {v: 1 - g for v, g in free_groups.items()}
    assert all(a.continued for a in keep.assignments)
    move = assign_groups(vs, [0, 1], cs, targets, AIRFRAME, previous=swapped,
                         settings=AssignmentSettings(hysteresis_s=gain / 2 - 1.0))
    assert {a.vehicle_id: a.group_id for a in move.assignments} == free_groups
    assert not any(a.continued for a in move.assignments)


def test_continuation_needs_enough_overlap() -> None:
    vs = [_v(1, 0, 0), _v(2, 2700, -600)]
    cs = [_c(3000, 0), _c(0, 800)]
    targets = [set(range(10)), set(range(100, 110))]
    big = AssignmentSettings(hysteresis_s=1e6)
    prev = {1: set(range(8, 30))}  # Jaccard 2/30 with group 0: not a continuation
    res = assign_groups(vs, [0, 1], cs, targets, AIRFRAME, previous=prev, settings=big)
    assert res.assignments[0].group_id == 1 and not res.assignments[0].continued
    prev = {1: set(range(0, 12))}  # Jaccard 10/12: continues group 0, kept there by the hysteresis
    res = assign_groups(vs, [0, 1], cs, targets, AIRFRAME, previous=prev, settings=big)
    assert res.assignments[0].group_id == 0 and res.assignments[0].continued


def test_jaccard_matrix() -> None:
    j = jaccard_matrix([{1, 2, 3}, set()], [{2, 3, 4}, set(), {9}])
    assert j == pytest.approx(np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]))


def test_empty_and_bad_inputs() -> None:
    res = assign_groups([_v(1, 0, 0)], [], [], [], AIRFRAME)
    assert res.assignments == () and res.warnings
    assert assign_groups([], [0], [_c(0, 0)], [{1}], AIRFRAME).assignments == ()
    with pytest.raises(InputError):
        assign_groups([_v(1, 0, 0)], [0, 1], [_c(0, 0)], [{1}, {2}], AIRFRAME)
    with pytest.raises(InputError):
        assign_groups([_v(1, 0, 0), _v(1, 5, 5)], [0], [_c(0, 0)], [{1}], AIRFRAME)
