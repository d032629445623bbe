"""Modularity grouping: invariants, agreement with networkx, degenerate inputs."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gcs_planner.errors import InputError
from gcs_planner.settings import GroupingSettings
from gcs_planner.planning.grouping import build_target_graph, group_targets, modularity, partition_graph

PAPER = GroupingSettings(refine=False)
REFINED = GroupingSettings(refine=True)


def _uniform(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform([0, 0], [500, 700], size=(n, 2))


def _nx_modularity(edges: np.ndarray, labels: np.ndarray) -> float:
    g = nx.Graph()
    g.add_nodes_from(range(len(labels)))
    g.add_edges_from(edges.tolist())
    comms = [set(np.flatnonzero(labels == c).tolist()) for c in np.unique(labels)]
    return nx.algorithms.community.modularity(g, comms)


def _check_partition(result, n: int) -> np.ndarray:
    labels = result.labels(n)
    assert (labels >= 0).all(), "every target is in a group"
    members = sorted(i for g in result.groups for i in g.members)
    assert members == list(range(n)), "every target in exactly one group"
    for g in result.groups:
        assert len(g.members) > 0
    return labels


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("mode", [PAPER, REFINED], ids=["paper", "refined"])
def test_invariants_on_uniform_maps(seed: int, mode: GroupingSettings) -> None:
    p = _uniform(seed, 200)
    ids = np.arange(1000, 1200)
    res = group_targets(p, 3, rng=np.random.default_rng(seed), ids=ids, settings=mode)
    labels = _check_partition(res, 200)
    assert len(res.groups) == 3
    assert res.modularity == pytest.approx(_nx_modularity(res.edges, labels), abs=1e-12)
    for g in res.groups:
        assert set(g.target_ids) == set(ids[list(g.members)].tolist())
        assert np.allclose(g.centroid_m, p[list(g.members)].mean(axis=0))
    assert res.graph == "delaunay"


@pytest.mark.parametrize("seed", range(8))
def test_refined_never_worse_than_paper(seed: int) -> None:
    p = _uniform(100 + seed, 150)
    plain = group_targets(p, 3, rng=np.random.default_rng(seed), settings=PAPER)
    refined = group_targets(p, 3, rng=np.random.default_rng(seed), settings=REFINED)
    # refined starts from a different power-iteration start; it must still win on Q
    assert refined.modularity >= plain.modularity - 1e-12


def test_refinement_of_the_paper_partition_only_raises_q() -> None:
    """Fine-tuning the very partition the paper's method found never lowers Q."""
    from gcs_planner.planning import grouping as gmod

    p = _uniform(3, 200)
    edges, _ = build_target_graph(p)
    labels, _ = partition_graph(edges, 200, 3, rng=np.random.default_rng(0), settings=PAPER)
    q0 = modularity(edges, labels)
    adj = gmod._adjacency(edges, 200)
    deg = np.asarray(adj.sum(axis=1)).ravel()
    state = gmod._MoveState(adj, deg, float(deg.sum()), labels, 3)
    gmod._greedy_moves(state)
    gmod._kernighan_lin(state)
    q1 = modularity(edges, state.labels)
    assert q1 >= q0
    assert len(np.unique(state.labels)) == 3
    assert state.q_times_m() / len(edges) == pytest.approx(q1, abs=1e-12)


def test_beats_igraph_leading_eigenvector_on_seeded_maps() -> None:
    import igraph as ig

    diffs = []
    for seed in range(10):
        p = _uniform(seed, 200)
        res = group_targets(p, 3, rng=np.random.default_rng(seed))
        g = ig.Graph(n=200, edges=res.edges.tolist())
        q_ig = g.community_leading_eigenvector(clusters=3).modularity
        diffs.append(res.modularity - q_ig)
    assert min(diffs) >= 0.0
    assert np.mean(diffs) >= 0.03


def test_seeded_regression() -> None:
    """Same seed, same answer; the figures pin the algorithm's current behaviour."""
    p = _uniform(42, 200)
    a = group_targets(p, 3, rng=np.random.default_rng(7))
    b = group_targets(p, 3, rng=np.random.default_rng(7))
    assert [g.target_ids for g in a.groups] == [g.target_ids for g in b.groups]
    assert a.modularity == b.modularity
    assert a.modularity == pytest.approx(0.5812, abs=5e-3)
    plain = group_targets(p, 3, rng=np.random.default_rng(7), settings=PAPER)
    assert plain.modularity == pytest.approx(_nx_modularity(plain.edges, plain.labels(200)), abs=1e-12)
    assert 0.45 <= plain.modularity <= a.modularity


def test_two_clusters_are_found() -> None:
    rng = np.random.default_rng(0)
    left = rng.normal([100, 300], 20, size=(60, 2))
    right = rng.normal([400, 300], 20, size=(60, 2))
    p = np.vstack([left, right])
    for mode in (PAPER, REFINED):
        res = group_targets(p, 2, rng=np.random.default_rng(1), settings=mode)
        sets = sorted((set(g.members) for g in res.groups), key=min)
        assert sets == [set(range(60)), set(range(60, 120))]


def test_sparse_operator_matches_dense() -> None:
    p = _uniform(5, 300)
    dense = group_targets(p, 3, rng=np.random.default_rng(2), settings=GroupingSettings(refine=False, dense_max=10_000))
    sparse = group_targets(p, 3, rng=np.random.default_rng(2), settings=GroupingSettings(refine=False, dense_max=0))
    assert [g.target_ids for g in dense.groups] == [g.target_ids for g in sparse.groups]


def test_ten_thousand_targets() -> None:
    p = _uniform(9, 10_000)
    res = group_targets(p, 3, rng=np.random.default_rng(0))
    labels = _check_partition(res, 10_000)
    assert len(res.groups) == 3
    assert res.modularity == pytest.approx(modularity(res.edges, labels))
    assert res.modularity > 0.6


# ----------------------------------------------------------------------------- degenerate


def test_no_targets() -> None:
    res = group_targets(np.zeros((0, 2)), 3, rng=np.random.default_rng(0))
    assert res.groups == ()
    assert res.modularity == 0.0
    assert res.stop_reason == "no_targets"
    assert res.edges.shape == (0, 2)


@pytest.mark.parametrize("n", [1, 2])
def test_fewer_targets_than_groups(n: int) -> None:
    res = group_targets(_uniform(0, n), 3, rng=np.random.default_rng(0))
    assert len(res.groups) == n
    assert res.stop_reason == "fewer_targets_than_groups"
    _check_partition(res, n)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_one_to_three_targets_one_group(n: int) -> None:
    res = group_targets(_uniform(1, n), 1, rng=np.random.default_rng(0))
    assert len(res.groups) == 1
    assert res.modularity == pytest.approx(0.0, abs=1e-12)


def test_three_targets_three_groups() -> None:
    res = group_targets(_uniform(1, 3), 3, rng=np.random.default_rng(0))
    assert len(res.groups) == 3
    assert res.stop_reason == "reached_groups"


def test_collinear_targets_use_a_path_graph() -> None:
    x = np.linspace(0, 500, 30)
    p = np.stack([x, 2 * x + 10], axis=1)[np.random.default_rng(0).permutation(30)]
    res = group_targets(p, 3, rng=np.random.default_rng(0))
    assert res.graph == "path"
    assert len(res.edges) == 29
    assert len(res.groups) == 3
    # on a path every group is a contiguous run along the line
    for g in res.groups:
        xs = np.sort(p[list(g.members), 0])
        inside = (x >= xs[0]) & (x <= xs[-1])
        assert inside.sum() == len(xs)


def test_all_duplicated_positions() -> None:
    p = np.tile([[250.0, 350.0]], (12, 1))
    res = group_targets(p, 3, rng=np.random.default_rng(0))
    assert res.graph == "path"
    assert len(res.groups) == 3
    _check_partition(res, 12)


def test_some_duplicated_positions_stay_connected() -> None:
    p = _uniform(4, 50)
    p = np.vstack([p, p[:5]])  # five exact duplicates
    edges, kind = build_target_graph(p)
    assert kind == "delaunay+duplicates"
    g = nx.Graph(edges.tolist())
    g.add_nodes_from(range(len(p)))
    assert nx.is_connected(g)


def test_disconnected_graph_partition() -> None:
    # two triangles and an isolated vertex
    edges = np.array([[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [3, 5]])
    labels, _ = partition_graph(edges, 7, 2, rng=np.random.default_rng(0))
    assert len(np.unique(labels)) == 2
    assert labels[0] == labels[1] == labels[2]
    assert labels[3] == labels[4] == labels[5]
    assert modularity(edges, labels) == pytest.approx(0.5)


def test_graph_without_edges() -> None:
    labels, reason = partition_graph(np.zeros((0, 2), dtype=int), 6, 3, rng=np.random.default_rng(0))
    assert sorted(np.bincount(labels).tolist()) == [2, 2, 2]
    assert reason == "reached_groups"


def test_paper_mode_reports_when_no_split_raises_q() -> None:
    # A complete graph (K5) cannot be split with a rise in modularity.
    edges = np.array([[i, j] for i in range(5) for j in range(i + 1, 5)])
    labels, reason = partition_graph(edges, 5, 3, rng=np.random.default_rng(0), settings=PAPER)
    assert reason == "no_positive_split"
    assert len(np.unique(labels)) == 1
    refined, _ = partition_graph(edges, 5, 3, rng=np.random.default_rng(0), settings=REFINED)
    assert len(np.unique(refined)) == 3


@pytest.mark.parametrize("bad", [np.array([[0.0, np.nan]]), np.array([[np.inf, 1.0], [0, 0]]), np.zeros((4, 3))])
def test_bad_positions_raise_input_error(bad: np.ndarray) -> None:
    with pytest.raises(InputError):
        group_targets(bad, 2, rng=np.random.default_rng(0))


def test_bad_group_count_raises() -> None:
    with pytest.raises(InputError, match="n_groups"):
        group_targets(_uniform(0, 10), 0, rng=np.random.default_rng(0))


# ----------------------------------------------------------------------------- properties


points = arrays(
    np.float64,
    st.tuples(st.integers(0, 60), st.just(2)),
    elements=st.floats(-1000, 1000, allow_nan=False, allow_infinity=False, width=32),
)


@settings(max_examples=60, deadline=None)
@given(p=points, n_groups=st.integers(1, 5), seed=st.integers(0, 2**16), refine=st.booleans())
def test_property_partition(p: np.ndarray, n_groups: int, seed: int, refine: bool) -> None:
    res = group_targets(p, n_groups, rng=np.random.default_rng(seed), settings=GroupingSettings(refine=refine))
    n = len(p)
    if n == 0:
        assert res.groups == ()
        return
    labels = _check_partition(res, n)
    if refine:
        assert len(res.groups) == min(n_groups, n)
    else:
        assert len(res.groups) >= 1 and len(res.groups) <= min(n_groups, n)
    assert res.modularity == pytest.approx(modularity(res.edges, labels), abs=1e-12)
    if len(res.edges):
        assert res.modularity == pytest.approx(_nx_modularity(res.edges, labels), abs=1e-9)
        assert -0.5 - 1e-12 <= res.modularity < 1.0
    assert (res.edges[:, 0] < res.edges[:, 1]).all()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(10, 120))
def test_property_refined_at_least_paper_from_same_start(seed: int, n: int) -> None:
    p = _uniform(seed, n)
    edges, _ = build_target_graph(p)
    plain, _ = partition_graph(edges, n, 3, rng=np.random.default_rng(seed), settings=PAPER)
    refined, _ = partition_graph(edges, n, 3, rng=np.random.default_rng(seed), settings=GroupingSettings(refine=True, refined_tolerance=PAPER.tolerance))
    if len(np.unique(plain)) == 3:  # forced extra splits may cost Q; compare like with like
        assert modularity(edges, refined) >= modularity(edges, plain) - 1e-12
    assert len(np.unique(refined)) == 3
