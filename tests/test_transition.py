"""Transition paths: the paper's tree search and the Dubins default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.errors import InputError
from gcs_planner.model import Airframe, VehicleState
from gcs_planner.planning.transition import (
    CircleSpec,
    TransitionSettings,
    build_tree,
    circle_violation,
    plan_transition,
    tree_decision,
)

AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)
TREE = TransitionSettings(method="tree")


def _vehicle(x: float, y: float, course: float, speed: float = 25.0) -> VehicleState:
    return VehicleState(id=7, sysid=7, position_m=(x, y), course_rad=course, speed_m_s=speed, alt_m=100.0)


def _check_states(states: np.ndarray) -> None:
    assert states.shape[1] == 5
    t = states[:, 0]
    assert t[0] == 0.0
    assert np.all(np.diff(t)[:-1] == pytest.approx(1.0))
    assert 0 < (np.diff(t)[-1] if len(t) > 1 else 1.0) <= 1.0 + 1e-9
    v = states[:, 4]
    assert np.all((v >= AIRFRAME.speed_min_m_s) & (v <= AIRFRAME.speed_max_m_s))
    # Heading change per metre flown never exceeds 1 / r_min.
    step = np.hypot(np.diff(states[:, 1]), np.diff(states[:, 2]))
    turn = np.abs(np.diff(states[:, 3]))
    arc = v[0] * np.diff(t)
    assert np.all(turn <= arc / AIRFRAME.turn_radius_min_m + 1e-9)
    assert np.all(step <= arc + 1e-9)


def _on_circle_right_way(state: np.ndarray, circle: CircleSpec, tol_m: float, tol_rad: float) -> bool:
    dx, dy = state[1] - circle.center_m[0], state[2] - circle.center_m[1]
    phi = math.atan2(dy, dx)
    tangent = phi + (math.pi / 2 if circle.direction == "ccw" else -math.pi / 2)
    return (
        abs(math.hypot(dx, dy) - circle.radius_m) <= tol_m
        and abs(math.remainder(state[3] - tangent, 2 * math.pi)) <= tol_rad
    )


def test_tree_has_the_papers_node_count() -> None:
    tree = build_tree(3, 1.0, 10, 25.0, 200.0)
    assert tree.n_nodes == 88_572
    # Every node is within the distance flown.
    depth = np.repeat(np.arange(1, 11), 3 ** np.arange(1, 11))
    assert np.all(np.hypot(tree.x_m, tree.y_m) <= depth * 25.0 + 1e-9)


def test_tree_turns_onto_a_circle_it_is_tangent_to() -> None:
    # On a ccw circle of radius r_min, flying along it: keep turning left.
    tree = build_tree(3, 1.0, 10, 25.0, 200.0)
    b = tree_decision(tree, np.array([200.0, 0.0, math.pi / 2]), np.zeros(2), 200.0, True, 10.0)
    assert tree.curvatures_1_m[b] == pytest.approx(1 / 200.0)
    # Clockwise circle: turn right.
    b = tree_decision(tree, np.array([200.0, 0.0, -math.pi / 2]), np.zeros(2), 200.0, False, 10.0)
    assert tree.curvatures_1_m[b] == pytest.approx(-1 / 200.0)


def test_more_branches_add_intermediate_bank_angles() -> None:
    tree = build_tree(5, 1.0, 3, 25.0, 200.0)
    k = tree.curvatures_1_m
    assert len(k) == 5 and k[2] == 0.0 and k[0] == pytest.approx(1 / 200) and k[-1] == pytest.approx(-1 / 200)
    assert 0 < k[1] < k[0]
    with pytest.raises(InputError):
        build_tree(4, 1.0, 3, 25.0, 200.0)


def test_violation_is_zero_on_the_circle_and_penalises_the_wrong_way() -> None:
    c = np.zeros(2)
    assert circle_violation(300.0, 0.0, math.pi / 2, c, 300.0, True, 10.0) == pytest.approx(0.0, abs=1e-12)
    assert circle_violation(300.0, 0.0, -math.pi / 2, c, 300.0, True, 10.0) == pytest.approx(10.0)
    assert circle_violation(300.0, 0.0, -math.pi / 2, c, 300.0, False, 10.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("cost", ["min_node", "path_sum"])
def test_tree_reaches_the_circle_in_the_right_direction(cost: str) -> None:
    rng = np.random.default_rng(21)
    settings = TransitionSettings(method="tree", tree_cost=cost)
    reached = 0
    n = 12
    for i in range(n):
        circle = CircleSpec(center_m=(100.0, -50.0), radius_m=float(rng.uniform(200, 350)), altitude_m=100.0,
                            direction="ccw" if i % 2 else "cw")
        v = _vehicle(*rng.uniform(-1200, 1200, 2), rng.uniform(-math.pi, math.pi), rng.uniform(18, 32))
        tr = plan_transition(v, circle, AIRFRAME, settings)
        _check_states(tr.states)
        assert tr.method == "tree"
        if tr.converged:
            reached += 1
            assert circle_violation(*tr.states[-1, 1:4], np.array(circle.center_m), circle.radius_m,
                                    circle.direction == "ccw", 10.0) <= settings.tree_tolerance + 1e-12
            assert _on_circle_right_way(tr.states[-1], circle, 0.05 * circle.radius_m, 0.06)
            assert tr.join_time_s == pytest.approx(tr.states[-1, 0])
    assert reached == n


@pytest.mark.slow
def test_dubins_joins_exactly_and_beats_the_tree() -> None:
    rng = np.random.default_rng(22)
    for i in range(15):
        circle = CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=100.0, direction="ccw" if i % 2 else "cw")
        v = _vehicle(*rng.uniform(-1500, 1500, 2), rng.uniform(-math.pi, math.pi))
        d = plan_transition(v, circle, AIRFRAME)
        _check_states(d.states)
        assert d.converged and d.method == "dubins" and d.word
        assert _on_circle_right_way(d.states[-1], circle, 1e-6, 1e-9)
        assert d.join_time_s == pytest.approx(d.pieces[:, 0].sum() / 25.0)
        t = plan_transition(v, circle, AIRFRAME, TREE)
        # The tree stops within its tolerance of the circle, at most a few steps early.
        assert d.join_time_s <= t.join_time_s + 5.0


def test_speed_is_clipped_into_the_envelope() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=100.0)
    fast = plan_transition(_vehicle(1000.0, 0.0, 0.0, speed=45.0), circle, AIRFRAME)
    assert np.all(fast.states[:, 4] == 30.0)
    slow = plan_transition(_vehicle(1000.0, 0.0, 0.0, speed=25.0), circle, AIRFRAME, TransitionSettings(speed_m_s=5.0))
    assert np.all(slow.states[:, 4] == 20.0)


def test_already_on_circle() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=100.0, direction="ccw")
    for settings in (TransitionSettings(), TREE):
        tr = plan_transition(_vehicle(250.5, 0.0, math.pi / 2 + 0.01), circle, AIRFRAME, settings)
        assert tr.start == "on_circle" and tr.join_time_s == 0.0 and tr.states.shape == (1, 5)
        assert tr.converged and tr.pieces.shape == (0, 2)


def test_wrong_way_round_gets_turned_round() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=100.0, direction="ccw")
    v = _vehicle(250.0, 0.0, -math.pi / 2)  # clockwise on a ccw circle
    d = plan_transition(v, circle, AIRFRAME)
    assert d.start == "wrong_way" and d.converged
    assert _on_circle_right_way(d.states[-1], circle, 1e-6, 1e-9)
    assert 10.0 < d.join_time_s < 2 * math.pi * 250 / 25.0 + 60.0
    t = plan_transition(v, circle, AIRFRAME, TREE)
    assert t.start == "wrong_way"
    if t.converged:
        assert _on_circle_right_way(t.states[-1], circle, 0.05 * 250, 0.06)


def test_inside_the_circle_flies_out_onto_it() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=400.0, altitude_m=100.0, direction="cw")
    v = _vehicle(30.0, -20.0, 1.0)
    d = plan_transition(v, circle, AIRFRAME)
    assert d.start == "inside" and d.converged
    assert _on_circle_right_way(d.states[-1], circle, 1e-6, 1e-9)
    t = plan_transition(v, circle, AIRFRAME, TREE)
    assert t.converged and _on_circle_right_way(t.states[-1], circle, 0.05 * 400, 0.06)


def test_fixed_join_angle() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=300.0, altitude_m=100.0, direction="cw")
    tr = plan_transition(_vehicle(-900.0, 200.0, 0.3), circle, AIRFRAME, join_angle_rad=2.0)
    assert tr.join_angle_rad == pytest.approx(2.0, abs=1e-9)
    assert _on_circle_right_way(tr.states[-1], circle, 1e-6, 1e-9)


def test_bad_inputs_raise() -> None:
    ok = CircleSpec(center_m=(0.0, 0.0), radius_m=300.0, altitude_m=100.0)
    with pytest.raises(InputError):
        plan_transition(_vehicle(0.0, 0.0, 0.0), CircleSpec(center_m=(0.0, 0.0), radius_m=150.0, altitude_m=100.0), AIRFRAME)
    with pytest.raises(InputError):
        plan_transition(_vehicle(0.0, 0.0, 0.0), CircleSpec(center_m=(0.0, 0.0), radius_m=300.0, altitude_m=100.0,
                                                            direction="up"), AIRFRAME)  # type: ignore[arg-type]
    with pytest.raises(InputError):
        plan_transition(_vehicle(math.nan, 0.0, 0.0), ok, AIRFRAME)
    with pytest.raises(InputError):
        plan_transition(_vehicle(0.0, 0.0, 0.0), ok, AIRFRAME, TransitionSettings(method="rrt"))  # type: ignore[arg-type]
