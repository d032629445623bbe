"""Dubins words and the shortest path onto a circle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gcs_planner.errors import InputError
from gcs_planner.planning.dubins import (
    WORDS,
    dubins_words,
    join_lengths,
    path_poses,
    segment_curvatures,
    shortest_to_circle,
)

RHO = 200.0


def _angle_err(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def _csc_reference(start: np.ndarray, goal: np.ndarray, word: str, rho: float) -> float:
    """CSC length by plain circle-tangent geometry (independent of the closed forms)."""
    def centre(pose: np.ndarray, turn: str) -> np.ndarray:
        side = 1.0 if turn == "L" else -1.0
        return pose[:2] + side * rho * np.array([-math.sin(pose[2]), math.cos(pose[2])])

    c1, c2 = centre(start, word[0]), centre(goal, word[2])
    d = c2 - c1
    dist = float(np.hypot(*d))
    base = math.atan2(d[1], d[0])
    if word[0] == word[2]:
        straight, heading = dist, base
    else:
        if dist < 2 * rho:
            return math.inf
        straight = math.sqrt(dist * dist - 4 * rho * rho)
        off = math.atan2(2 * rho, straight)
        heading = base + off if word[0] == "L" else base - off
    def arc(th0: float, th1: float, turn: str) -> float:
        delta = (th1 - th0) % (2 * math.pi) if turn == "L" else (th0 - th1) % (2 * math.pi)
        return rho * delta
    return arc(start[2], heading, word[0]) + straight + arc(heading, goal[2], word[2])


def test_every_word_reaches_its_goal() -> None:
    rng = np.random.default_rng(3)
    n = 300
    start = np.column_stack([rng.uniform(-800, 800, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    goal = np.column_stack([rng.uniform(-800, 800, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    lengths, segs = dubins_words(start, goal, RHO)
    assert lengths.shape == (n, 6) and segs.shape == (n, 6, 3)
    checked = 0
    for i in range(n):
        for w in range(6):
            if not np.isfinite(lengths[i, w]):
                continue
            end = path_poses(start[i], segs[i, w], segment_curvatures(w, RHO), [lengths[i, w]])[0]
            assert np.hypot(*(end[:2] - goal[i, :2])) < 1e-6
            assert _angle_err(end[2], goal[i, 2]) < 1e-9
            assert np.all(segs[i, w] >= 0)
            checked += 1
    assert checked > 4 * n  # CSC words nearly always exist, CCC sometimes


def test_csc_lengths_match_tangent_geometry() -> None:
    rng = np.random.default_rng(4)
    for _ in range(100):
        start = np.array([*rng.uniform(-900, 900, 2), rng.uniform(-np.pi, np.pi)])
        goal = np.array([*rng.uniform(-900, 900, 2), rng.uniform(-np.pi, np.pi)])
        lengths, _ = dubins_words(start, goal, RHO)
        for w, word in enumerate(WORDS[:4]):
            ref = _csc_reference(start, goal, word, RHO)
            if math.isinf(ref):
                assert math.isinf(lengths[w])
            else:
                assert lengths[w] == pytest.approx(ref, rel=1e-9, abs=1e-6)


def test_straight_ahead_goal_is_a_line() -> None:
    lengths, _ = dubins_words(np.array([0.0, 0.0, 0.0]), np.array([500.0, 0.0, 0.0]), RHO)
    assert lengths.min() == pytest.approx(500.0)


def _brute_force(start: np.ndarray, center: np.ndarray, radius: float, ccw: bool, n: int = 20000) -> float:
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)[None, :]
    length, _, _ = join_lengths(start[None, :], center[None, :], np.array([radius]), np.array([ccw]), phi, RHO)
    return float(length.min())


def test_shortest_to_circle_matches_dense_sweep() -> None:
    rng = np.random.default_rng(5)
    n = 60
    start = np.column_stack([rng.uniform(-1500, 1500, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    radius = rng.uniform(200, 400, n)
    ccw = rng.random(n) < 0.5
    center = np.zeros((n, 2))
    res = shortest_to_circle(start, center, radius, ccw, RHO)
    for i in range(n):
        ref = _brute_force(start[i], center[i], radius[i], bool(ccw[i]))
        assert res.length_m[i] <= ref * 1.001 + 1e-6
        assert res.length_m[i] >= ref * 0.999 - 0.5  # the sweep is a fine sample of the same function


def test_best_join_can_end_against_the_loiter_direction() -> None:
    # Heading east just south of a ccw circle: the optimum ends with a right
    # (clockwise) arc onto the circle somewhere on the sampled poses.
    rng = np.random.default_rng(6)
    n = 200
    start = np.column_stack([rng.uniform(-1500, 1500, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    res = shortest_to_circle(start, np.zeros(2), 300.0, True, RHO)
    last_turn_right = [w[2] == "R" and s[2] > 1.0 for w, s in zip(res.words(), res.segments_m, strict=True)]
    assert any(last_turn_right)


def test_on_circle_start_has_zero_length() -> None:
    # On a ccw circle of radius 300 at angle 0, flying north (tangent, ccw).
    res = shortest_to_circle(np.array([300.0, 0.0, np.pi / 2]), np.zeros(2), 300.0, True, RHO)
    assert res.length_m[0] == pytest.approx(0.0, abs=1e-6)


def test_fixed_join_angle_is_respected() -> None:
    res = shortest_to_circle(np.array([900.0, 0.0, 0.0]), np.zeros(2), 250.0, False, RHO, join_angle_rad=np.array([1.0]))
    assert res.join_angle_rad[0] == pytest.approx(1.0)
    end = path_poses(
        np.array([900.0, 0.0, 0.0]), res.segments_m[0], segment_curvatures(res.word[0], RHO), [res.length_m[0]]
    )[0]
    assert end[:2] == pytest.approx([250 * math.cos(1.0), 250 * math.sin(1.0)], abs=1e-6)
    assert _angle_err(end[2], 1.0 - math.pi / 2) < 1e-9  # clockwise tangent


def test_bad_inputs_raise() -> None:
    with pytest.raises(InputError):
        shortest_to_circle(np.array([np.nan, 0.0, 0.0]), np.zeros(2), 250.0, True, RHO)
    with pytest.raises(InputError):
        shortest_to_circle(np.array([0.0, 0.0, 0.0]), np.zeros(2), -1.0, True, RHO)
    with pytest.raises(InputError):
        shortest_to_circle(np.array([0.0, 0.0, 0.0]), np.zeros(2), 250.0, True, 0.0)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-2000, 2000),
    y=st.floats(-2000, 2000),
    course=st.floats(-math.pi, math.pi),
    radius=st.floats(200, 600),
    ccw=st.booleans(),
)
@example(x=0.0, y=471.0, course=0.0, radius=471.0, ccw=False)  # a narrow basin the 96-angle sweep missed (0.06% long)
def test_path_ends_tangent_in_loiter_direction(x: float, y: float, course: float, radius: float, ccw: bool) -> None:
    start = np.array([x, y, course])
    res = shortest_to_circle(start, np.array([50.0, -30.0]), radius, ccw, RHO)
    w = int(res.word[0])
    end = path_poses(start, res.segments_m[0], segment_curvatures(w, RHO), [res.length_m[0]])[0]
    rel = end[:2] - np.array([50.0, -30.0])
    assert np.hypot(*rel) == pytest.approx(radius, abs=1e-6)
    phi = math.atan2(rel[1], rel[0])
    assert _angle_err(phi, res.join_angle_rad[0]) < 1e-6
    assert _angle_err(end[2], phi + (math.pi / 2 if ccw else -math.pi / 2)) < 1e-6
    # Never worse than a 2,000-angle sweep (beyond 1e-4 relative; the target is 1%).
    assert res.length_m[0] <= _brute_force(start, np.array([50.0, -30.0]), radius, ccw, 2000) * (1 + 1e-4) + 1e-3
