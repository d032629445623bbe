"""GOSPA (gcs_planner.tracks.gospa): cases worked by hand, properties, and Stone Soup's GOSPAMetric on random sets."""

from __future__ import annotations

import datetime
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gcs_planner.tracks.gospa import gospa


def test_identical_sets_are_zero():
    p = np.array([[0.0, 0.0], [10.0, 5.0], [-3.0, 7.0]])
    g = gospa(p[::-1], p, c=10.0)
    assert g.distance == 0.0 and g.missed == 0 and g.false == 0
    assert sorted(g.truth_to_estimate.tolist()) == [0, 1, 2]


def test_hand_computed_case():
    # truths (0,0), (100,0); estimates (3,4) [5 m from the first], (500,500) [beyond c of both]
    # c = 10, p = 2, alpha = 2: 5^2 + one missed (100/2) + one false (100/2) = 125
    g = gospa(np.array([[3.0, 4.0], [500.0, 500.0]]), np.array([[0.0, 0.0], [100.0, 0.0]]), c=10.0, p=2.0)
    assert g.distance == pytest.approx(math.sqrt(125.0))
    assert g.localisation == pytest.approx(25.0)
    assert (g.missed, g.false) == (1, 1)
    assert g.truth_to_estimate.tolist() == [0, -1]


def test_cardinality_only():
    # no estimates: every truth missed, c^p / alpha each; p = 1, alpha = 1: 3 x 20
    g = gospa(np.zeros((0, 2)), np.zeros((3, 2)), c=20.0, p=1.0, alpha=1.0)
    assert g.distance == pytest.approx(60.0) and g.missed == 3 and g.false == 0
    g = gospa(np.zeros((2, 2)), np.zeros((0, 2)), c=20.0, p=2.0)
    assert g.distance == pytest.approx(math.sqrt(2 * 400 / 2)) and g.false == 2


def test_assignment_is_optimal_not_greedy():
    # greedy would pair the middle estimate (1,0) with the truth at (0,0) and leave the truth at (2,0)
    # to the estimate at (-1,0) (3 m): optimal is 1 + 1 = 2 (p = 1) rather than 1 + 3 = 4
    g = gospa(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]]), c=10.0, p=1.0)
    assert g.distance == pytest.approx(2.0)


def test_bad_parameters_refused():
    with pytest.raises(ValueError, match="cut-off"):
        gospa(np.zeros((1, 2)), np.zeros((1, 2)), c=0.0)
    with pytest.raises(ValueError, match="alpha"):
        gospa(np.zeros((1, 2)), np.zeros((1, 2)), c=1.0, alpha=3.0)


_points = arrays(np.float64, st.tuples(st.integers(0, 6), st.just(2)), elements=st.floats(-50, 50))


@settings(max_examples=60, deadline=None)
@given(_points, _points, st.floats(1.0, 40.0))
def test_metric_properties(x, y, c):
    g = gospa(x, y, c=c)
    assert g.distance == pytest.approx(gospa(y, x, c=c).distance)  # symmetric
    assert 0.0 <= g.distance <= c * math.sqrt(max(len(x), len(y)) + 1e-12) + 1e-9  # bounded by c * max(|X|, |Y|)^(1/p)
    assert g.missed - g.false == len(y) - len(x)
    total = g.localisation + c**2 / 2 * (g.missed + g.false)
    assert g.distance**2 == pytest.approx(total, rel=1e-9, abs=1e-9)


def test_matches_stone_soup_on_random_sets():
    # stonesoup is a test dependency (pyproject's test extra): without it this fails, it does not skip
    from stonesoup.measures import Euclidean
    from stonesoup.metricgenerator.ospametric import GOSPAMetric
    from stonesoup.types.state import State

    rng = np.random.default_rng(7)
    now = datetime.datetime(2026, 1, 1)
    for _ in range(40):
        x = rng.uniform(0, 100, (rng.integers(0, 12), 2))
        y = rng.uniform(0, 100, (rng.integers(0, 12), 2))
        c, p = float(rng.uniform(5, 40)), float(rng.choice([1.0, 2.0, 3.0]))
        metric = GOSPAMetric(c=c, p=p, measure=Euclidean())
        ref, _ = metric.compute_gospa_metric(
            [State(v.reshape(2, 1), timestamp=now) for v in x], [State(v.reshape(2, 1), timestamp=now) for v in y]
        )
        ours = gospa(x, y, c=c, p=p)
        assert ours.distance == pytest.approx(ref.value["distance"], rel=1e-9, abs=1e-9)
        assert ours.localisation == pytest.approx(ref.value["localisation"], rel=1e-9, abs=1e-9)
        assert ours.missed * c**p / 2 == pytest.approx(ref.value["missed"], rel=1e-9, abs=1e-9)
        assert ours.false * c**p / 2 == pytest.approx(ref.value["false"], rel=1e-9, abs=1e-9)
