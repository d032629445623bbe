"""Target grouping by modularity (paper section 3.1, Newman 2006).

The targets are joined into a graph by Delaunay triangulation; the graph is
split in two along the sign of the leading eigenvector of the modularity
matrix ``B = A - k k^T / 2m``, found by power iteration; the largest group is
split again with the generalised subgroup matrix ``B^g`` (eq. 9) until there
are ``n`` groups or no split raises the modularity.  The project's default
then fine-tunes the partition by moving single vertices between groups while
Q rises (Newman's vertex-moving refinement), keeping exactly ``n`` non-empty
groups.

Above ``GroupingSettings.dense_max`` vertices no dense ``n x n`` matrix is
formed: ``B`` is applied as ``B x = A x - k (k^T x) / 2m`` on the sparse ``A``.

Pure: arrays in, dataclasses out; randomness only from the ``Generator``
argument.
"""

from __future__ import annotations

__all__ = [
    "build_target_graph",
    "group_targets",
    "modularity",
    "partition_graph",
]

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, QhullError

from ..errors import InputError
from ..model import Group, Grouping, StopReason
from ..settings import GroupingSettings

_RADIUS_STEPS = 20  # unshifted steps that estimate the spectral radius for the shift
_EPS_GAIN = 1e-12  # smallest modularity change (in units of 1/m) that counts as a rise


# --------------------------------------------------------------------------- graph


def build_target_graph(positions_m: np.ndarray) -> tuple[np.ndarray, str]:
    """Join target positions into an undirected graph.

    Delaunay triangulation where it exists; points Qhull leaves out (exact
    duplicates) are joined to the vertex they coincide with; collinear or all
    coincident points, where no triangulation exists, are joined in a path along
    their principal axis (the Euclidean minimum spanning tree of collinear points).

    Parameters
    ----------
    positions_m : (n, 2) float, ENU m

    Returns
    -------
    edges : (m, 2) int
        Unique undirected edges as row-index pairs, ``edges[:, 0] < edges[:, 1]``.
    kind : str
        ``empty``, ``path``, ``delaunay`` or ``delaunay+duplicates``.
    """
    p = _check_positions(positions_m)
    n = len(p)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64), "empty"
    if n >= 3 and _spans_plane(p):
        try:
            tri = Delaunay(p)
        except QhullError:
            pass
        else:
            s = tri.simplices
            e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
            kind = "delaunay"
            if len(tri.coplanar):
                e = np.concatenate([e, tri.coplanar[:, [0, 2]]])
                kind = "delaunay+duplicates"
            return _unique_edges(e), kind
    return _path_edges(p), "path"


def _check_positions(positions_m: np.ndarray) -> np.ndarray:
    p = np.asarray(positions_m, dtype=float)
    if p.size == 0:
        return p.reshape(0, 2)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"positions_m must have shape (n, 2), got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise InputError(f"positions_m has non-finite coordinates in rows {np.flatnonzero(bad)[:10].tolist()}")
    return p


def _spans_plane(p: np.ndarray) -> bool:
    centred = p - p.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return bool(sv[0] > 0 and sv[-1] > 1e-9 * sv[0])


def _path_edges(p: np.ndarray) -> np.ndarray:
    centred = p - p.mean(axis=0)
    if np.any(centred):
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        order = np.argsort(centred @ axis, kind="stable")
    else:
        order = np.arange(len(p))
    return _unique_edges(np.stack([order[:-1], order[1:]], axis=1))


def _unique_edges(e: np.ndarray) -> np.ndarray:
    e = np.sort(np.asarray(e, dtype=np.int64).reshape(-1, 2), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    if len(e) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    base = int(e.max()) + 1
    code = np.unique(e[:, 0] * base + e[:, 1])
    return np.stack([code // base, code % base], axis=1)


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    if len(edges) == 0:
        return sp.csr_matrix((n, n), dtype=float)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    a = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    a.sum_duplicates()
    a.data[:] = 1.0
    return a


# --------------------------------------------------------------------------- modularity


def modularity(edges: np.ndarray, labels: np.ndarray) -> float:
    """Newman's modularity Q of a partition.

    ``Q = sum_c [L_c / m - (K_c / 2m)^2]`` with ``L_c`` the edges inside group c
    and ``K_c`` the sum of its degrees; equal to the paper's eq. (7) for two groups.

    Parameters
    ----------
    edges : (m, 2) int
        Undirected edges, each listed once.
    labels : (n,) int
        Group of every vertex.

    Returns
    -------
    float
        Q, 0 for a graph without edges.
    """
    labels = np.asarray(labels, dtype=np.int64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    m = len(edges)
    if m == 0:
        return 0.0
    _, lab = np.unique(labels, return_inverse=True)
    g = int(lab.max()) + 1 if len(lab) else 0
    deg = np.bincount(edges.ravel(), minlength=len(labels)).astype(float)
    k_c = np.bincount(lab, weights=deg, minlength=g)
    inside = lab[edges[:, 0]] == lab[edges[:, 1]]
    l_c = np.bincount(lab[edges[inside, 0]], minlength=g).astype(float)
    return float(np.sum(l_c / m - (k_c / (2.0 * m)) ** 2))


# --------------------------------------------------------------------------- spectral bisection


@dataclass(frozen=True, slots=True, kw_only=True)
class _Eigen:
    vector: np.ndarray
    value: float
    iterations: int
    converged: bool


def _power_iteration(
    apply: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    tolerance: float,
    max_iterations: int,
) -> _Eigen:
    """Leading (most positive) eigenpair of ``B^g`` by shifted power iteration.

    The paper's loop, ``x <- (B + sigma I) x / ||(B + sigma I) x||`` until
    ``||x_{k+1} - x_k|| <= tolerance`` or ``max_iterations``.  Power iteration
    finds the eigenvalue of largest magnitude, which for a modularity matrix is
    often the most negative one.  Every row of ``B^g`` sums to zero, so 0 is an
    eigenvalue and ``lambda_max >= 0``; a shift ``sigma >= |lambda_min| / 2``
    therefore makes ``lambda_max + sigma`` dominant.  ``|lambda_min|`` is bounded
    by the spectral radius, estimated by a few unshifted steps (with a 10% margin).
    """
    x0 = x0 / np.sqrt(x0 @ x0)
    x = x0
    radius = 0.0
    for _ in range(_RADIUS_STEPS):
        y = apply(x)
        norm = float(np.sqrt(y @ y))
        if norm == 0.0:  # x0 lies in the null space
            break
        radius = max(radius, norm)
        x = y / norm
    shift = 0.55 * radius
    x = x0
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        y = apply(x)
        y += shift * x
        norm = float(np.sqrt(y @ y))
        if norm == 0.0:
            break
        y /= norm
        d = y - x
        x = y
        if d @ d <= tolerance * tolerance:
            converged = True
            break
    return _Eigen(vector=x, value=float(x @ apply(x)), iterations=it + _RADIUS_STEPS, converged=converged)


class _Subgraph:
    """The generalised modularity matrix ``B^g`` of one group (eq. 9), as an operator.

    ``B^g x = A_g x - k_g (k_g . x) / 2m - diag(d) x``, ``d_i = sum_{j in g} B_ij``.
    A dense matrix when the whole graph is small (``dense`` given), otherwise a
    sparse operator that never forms an ``n_g x n_g`` array.
    """

    def __init__(
        self,
        adj: sp.csr_matrix,
        dense: np.ndarray | None,
        degree: np.ndarray,
        two_m: float,
        members: np.ndarray,
    ):
        self.members = members
        self.k = degree[members]
        self.two_m = two_m
        if dense is not None:
            b = dense[np.ix_(members, members)]
            k_in = b.sum(axis=1)
            self.d = k_in - self.k * (self.k.sum() / two_m)
            b -= np.outer(self.k, self.k) / two_m
            b[np.diag_indices_from(b)] -= self.d
            self.apply: Callable[[np.ndarray], np.ndarray] = b.__matmul__
        else:
            self._a = adj[members][:, members].tocsr()
            k_in = np.asarray(self._a.sum(axis=1)).ravel()
            self.d = k_in - self.k * (self.k.sum() / two_m)
            self.apply = self._apply_sparse

    def _apply_sparse(self, x: np.ndarray) -> np.ndarray:
        return self._a @ x - self.k * (self.k @ x / self.two_m) - self.d * x

    def split_gain(self, s: np.ndarray) -> float:
        """Modularity gain ``s^T B^g s / 4m`` of splitting by the sign vector ``s``."""
        return float(s @ self.apply(s)) / (2.0 * self.two_m)


def _bisect(
    sub: _Subgraph,
    rng: np.random.Generator,
    settings: GroupingSettings,
    x0: np.ndarray | None,
) -> tuple[np.ndarray, float, float]:
    """Split one group by the sign of the leading eigenvector of ``B^g``.

    Returns
    -------
    side : (n_g,) bool
        True for the vertices that form the new group.
    gain : float
        Modularity gain of the split.
    eigenvalue : float
        Leading eigenvalue (<= 0 means the paper would not split).
    """
    n_g = len(sub.members)
    start = rng.standard_normal(n_g) if x0 is None else x0 + 1e-3 * rng.standard_normal(n_g)
    tolerance = settings.refined_tolerance if settings.refine else settings.tolerance
    eig = _power_iteration(sub.apply, start, tolerance=tolerance, max_iterations=settings.max_iterations)
    side = eig.vector > 0
    s = np.where(side, 1.0, -1.0)
    return side, sub.split_gain(s), eig.value


# --------------------------------------------------------------------------- refinement


class _MoveState:
    """Incremental bookkeeping for vertex moves between a fixed number of groups.

    ``e[c, i]`` counts the neighbours of vertex i in group c, ``kc[c]`` sums the
    degrees of group c; the gain of moving i from a to b is, in units of 1/m,
    ``e[b, i] - e[a, i] - k_i (K_b - K_a + k_i) / 2m``.  Arrays are laid out
    group-major so that a move touches contiguous rows.
    """

    def __init__(self, adj: sp.csr_matrix, degree: np.ndarray, two_m: float, labels: np.ndarray, n_groups: int):
        self.indptr = adj.indptr
        self.indices = adj.indices
        coo = adj.tocoo()
        self.src = coo.row.astype(np.int64)
        self.dst = coo.col.astype(np.int64)
        self.k = degree
        self.k_over_2m = degree / two_m
        self.two_m = two_m
        self.labels = labels.copy()
        self.g = n_groups
        n = len(labels)
        self.cols = np.arange(n)
        self.e = np.zeros((n_groups, n))
        np.add.at(self.e, (labels[self.dst], self.src), 1.0)
        self.kc = np.bincount(labels, weights=degree, minlength=n_groups)
        self.sizes = np.bincount(labels, minlength=n_groups)

    def gains(self, frozen: np.ndarray | None = None) -> np.ndarray:
        """Gain (times m) of moving each vertex to each group, shape (g, n).

        Moves into a vertex's own group, moves that would empty a group and
        moves of ``frozen`` vertices are -inf.
        """
        lab = self.labels
        own = self.e[lab, self.cols] - self.k_over_2m * (self.kc[lab] - self.k)
        gain = self.e - np.multiply.outer(self.kc, self.k_over_2m)
        gain -= own
        gain[lab, self.cols] = -np.inf
        blocked = self.sizes[lab] <= 1
        if frozen is not None:
            blocked |= frozen
        gain[:, blocked] = -np.inf
        return gain

    def move(self, i: int, c: int) -> None:
        a = int(self.labels[i])
        nbrs = self.indices[self.indptr[i] : self.indptr[i + 1]]
        self.e[a][nbrs] -= 1.0
        self.e[c][nbrs] += 1.0
        self.kc[a] -= self.k[i]
        self.kc[c] += self.k[i]
        self.sizes[a] -= 1
        self.sizes[c] += 1
        self.labels[i] = c

    def move_many(self, verts: np.ndarray, targets: np.ndarray) -> None:
        """Move an independent set of vertices at once (no two adjacent)."""
        old = self.labels[verts]
        sel = np.zeros(len(self.labels), dtype=bool)
        sel[verts] = True
        sel = sel[self.dst]
        moved_to = np.empty(len(self.labels), dtype=np.int64)
        moved_from = np.empty(len(self.labels), dtype=np.int64)
        moved_to[verts] = targets
        moved_from[verts] = old
        np.add.at(self.e, (moved_from[self.dst[sel]], self.src[sel]), -1.0)
        np.add.at(self.e, (moved_to[self.dst[sel]], self.src[sel]), 1.0)
        np.add.at(self.kc, old, -self.k[verts])
        np.add.at(self.kc, targets, self.k[verts])
        np.add.at(self.sizes, old, -1)
        np.add.at(self.sizes, targets, 1)
        self.labels[verts] = targets

    def q_times_m(self) -> float:
        """m * Q, from the bookkeeping."""
        inside = self.e[self.labels, self.cols].sum() / 2.0
        return float(inside - np.sum(self.kc**2) / (2.0 * self.two_m))

    def independent_leaders(self, cand: np.ndarray, best: np.ndarray) -> np.ndarray:
        """Candidates whose gain beats every neighbouring candidate's (ties by index)."""
        score = np.full(len(self.labels), -np.inf)
        score[cand] = best[cand]
        s, d = self.src, self.dst
        live = np.isfinite(score[s]) & np.isfinite(score[d])
        s, d = s[live], d[live]
        beaten = (score[d] > score[s]) | ((score[d] == score[s]) & (d < s))
        lose = np.zeros(len(self.labels), dtype=bool)
        lose[s[beaten]] = True
        return cand[~lose[cand]]


def _greedy_moves(state: _MoveState, max_rounds: int = 100_000) -> None:
    """Move vertices to the group that raises Q most until no move raises it.

    Each round moves, at once, every vertex whose best gain is positive and
    beats that of every neighbouring candidate (an independent set, so the edge
    terms of the gains stay exact); a batch that does not raise Q, or would
    empty a group, is replaced by the single best move.
    """
    n = len(state.labels)
    for _ in range(max_rounds):
        gain = state.gains()
        best_c = np.argmax(gain, axis=0)
        best = gain[best_c, np.arange(n)]
        cand = np.flatnonzero(best > _EPS_GAIN)
        if len(cand) == 0:
            return
        if len(cand) > 1:
            batch = state.independent_leaders(cand, best)
            leaving = np.bincount(state.labels[batch], minlength=state.g)
            if len(batch) > 1 and np.all(leaving < state.sizes):
                old = state.labels[batch].copy()
                before = state.q_times_m()
                state.move_many(batch, best_c[batch])
                if state.q_times_m() - before > _EPS_GAIN:
                    continue
                state.move_many(batch, old)
        i = int(cand[np.argmax(best[cand])])
        state.move(i, int(best_c[i]))


def _kernighan_lin(state: _MoveState, *, max_passes: int = 1, patience: int = 10) -> None:
    """Newman's fine-tuning: move each vertex once per pass, best move first, even
    when it lowers Q; keep the best intermediate partition; repeat while it helps.

    A pass stops after ``patience`` moves without a new best, which bounds its cost
    without changing where it stops in practice (the best state comes early).
    """
    n = len(state.labels)
    for _ in range(max_passes):
        unmoved = np.ones(n, dtype=bool)
        history: list[tuple[int, int]] = []
        total = 0.0
        best_total = 0.0
        best_len = 0
        while unmoved.any() and len(history) - best_len <= patience:
            gain = state.gains(~unmoved)
            flat = int(np.argmax(gain))
            c, i = divmod(flat, n)
            if not np.isfinite(gain[c, i]):
                break
            history.append((i, int(state.labels[i])))
            total += float(gain[c, i])
            state.move(i, c)
            unmoved[i] = False
            if total > best_total + _EPS_GAIN:
                best_total, best_len = total, len(history)
        for i, c in reversed(history[best_len:]):
            state.move(i, c)
        if best_len == 0:
            return


# --------------------------------------------------------------------------- driver


def partition_graph(
    edges: np.ndarray,
    n_vertices: int,
    n_groups: int,
    *,
    rng: np.random.Generator,
    settings: GroupingSettings = GroupingSettings(),
    start_vector: Callable[[np.ndarray], np.ndarray | None] | None = None,
) -> tuple[np.ndarray, StopReason]:
    """Partition any undirected graph into at most ``n_groups`` by modularity.

    Parameters
    ----------
    edges : (m, 2) int
        Undirected edges, each once; the graph may be disconnected.
    n_vertices : int
    n_groups : int, >= 1
    rng : numpy.random.Generator
        Source of the power iteration's start vectors.
    settings : GroupingSettings
    start_vector : callable, optional
        Given a group's vertex indices, returns a start vector for its power
        iteration (or None for a random one).  Used in refined mode to start from
        the group's principal spatial axis, which converges in far fewer steps.

    Returns
    -------
    labels : (n_vertices,) int
        Group of every vertex, 0 .. g-1.
    stop_reason : str
        See :class:`gcs_planner.model.Grouping`.
    """
    if n_groups < 1:
        raise InputError(f"n_groups must be at least 1, got {n_groups}")
    n = int(n_vertices)
    if n == 0:
        return np.zeros(0, dtype=np.int64), "no_targets"
    if n <= n_groups:
        reason: StopReason = "fewer_targets_than_groups" if n < n_groups else "reached_groups"
        return np.arange(n, dtype=np.int64), reason
    edges = _unique_edges(np.asarray(edges, dtype=np.int64).reshape(-1, 2))
    adj = _adjacency(edges, n)
    degree = np.asarray(adj.sum(axis=1)).ravel()
    two_m = float(degree.sum())
    labels = np.zeros(n, dtype=np.int64)
    dense = adj.toarray() if n <= settings.dense_max else None
    if two_m == 0.0:  # no edges: Q is 0 for every partition; split in index order
        return np.minimum(np.arange(n) * n_groups // n, n_groups - 1).astype(np.int64), "reached_groups"

    n_current = 1
    indivisible: set[int] = set()
    reason = "reached_groups"
    while n_current < n_groups:
        sizes = np.bincount(labels, minlength=n_current)
        order = [int(g) for g in np.argsort(-sizes, kind="stable") if int(g) not in indivisible and sizes[g] > 1]
        split_done = False
        for g in order:
            members = np.flatnonzero(labels == g)
            sub = _Subgraph(adj, dense, degree, two_m, members)
            x0 = start_vector(members) if start_vector is not None else None
            side, gain, eigenvalue = _bisect(sub, rng, settings, x0)
            if eigenvalue > 1e-12 and gain > 1e-12 and side.any() and not side.all():
                labels[members[side]] = n_current
                n_current += 1
                split_done = True
                break
            indivisible.add(g)
        if not split_done:
            reason = "no_positive_split"
            break

    if settings.refine:
        if n_current < n_groups:
            labels, n_current = _force_groups(labels, n_current, n_groups)
        state = _MoveState(adj, degree, two_m, labels, n_current)
        _greedy_moves(state)
        _kernighan_lin(state)
        _greedy_moves(state)
        labels = state.labels
    return labels, reason


def _force_groups(labels: np.ndarray, n_current: int, n_groups: int) -> tuple[np.ndarray, int]:
    """Reach exactly ``n_groups`` when no split raises Q: split the largest group
    in index halves; the vertex moves that follow repair the cut."""
    labels = labels.copy()
    while n_current < n_groups:
        sizes = np.bincount(labels, minlength=n_current)
        g = int(np.argmax(sizes))
        members = np.flatnonzero(labels == g)
        labels[members[len(members) // 2 :]] = n_current
        n_current += 1
    return labels, n_current


def _principal_axis_start(positions_m: np.ndarray) -> Callable[[np.ndarray], np.ndarray | None]:
    def start(members: np.ndarray) -> np.ndarray | None:
        p = positions_m[members]
        centred = p - p.mean(axis=0)
        if not np.any(centred):
            return None
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        x = centred @ axis
        return x / (np.linalg.norm(x) or 1.0)

    return start


def group_targets(
    positions_m: np.ndarray,
    n_groups: int,
    *,
    rng: np.random.Generator,
    ids: np.ndarray | None = None,
    settings: GroupingSettings = GroupingSettings(),
) -> Grouping:
    """Group targets by modularity of their Delaunay graph (paper section 3.1).

    Parameters
    ----------
    positions_m : (n, 2) float, ENU m
        Target positions.
    n_groups : int, >= 1
        Number of groups wanted (usually the number of vehicles).
    rng : numpy.random.Generator
        Randomness for the power iteration's start vectors: the same seed gives
        the same grouping.
    ids : (n,) int, optional
        Track ids; default ``0 .. n-1``.
    settings : GroupingSettings
        ``refine=False`` is the paper's plain method: random start vectors, stop
        when no split raises Q.  The default (refined) starts each power
        iteration from the group's principal spatial axis and fine-tunes by
        vertex moves, always giving exactly ``min(n_groups, n)`` groups.

    Returns
    -------
    Grouping
        Groups (largest first), modularity Q, the graph's edges, how the graph
        was built and why splitting stopped.

    Raises
    ------
    InputError
        Positions of the wrong shape or with NaN/inf; ids of the wrong length.
    """
    p = _check_positions(positions_m)
    n = len(p)
    if ids is None:
        id_arr = np.arange(n, dtype=np.int64)
    else:
        id_arr = np.asarray(ids, dtype=np.int64).reshape(-1)
        if len(id_arr) != n:
            raise InputError(f"ids has {len(id_arr)} entries for {n} positions")
    if n_groups < 1:
        raise InputError(f"n_groups must be at least 1, got {n_groups}")
    edges, kind = build_target_graph(p)
    start = _principal_axis_start(p) if settings.refine else None
    labels, reason = partition_graph(edges, n, n_groups, rng=rng, settings=settings, start_vector=start)
    return Grouping(
        groups=_make_groups(labels, p, id_arr),
        modularity=modularity(edges, labels) if n else 0.0,
        edges=edges,
        graph=kind,
        stop_reason=reason,
        n_requested=n_groups,
        refined=settings.refine,
    )


def _make_groups(labels: np.ndarray, p: np.ndarray, ids: np.ndarray) -> tuple[Group, ...]:
    if len(labels) == 0:
        return ()
    uniq = np.unique(labels)
    members = [np.flatnonzero(labels == u) for u in uniq]
    members.sort(key=lambda idx: (-len(idx), int(idx[0])))
    groups = []
    for gid, idx in enumerate(members):
        order = np.argsort(ids[idx], kind="stable")
        idx = idx[order]
        c = p[idx].mean(axis=0)
        groups.append(
            Group(
                id=gid,
                target_ids=tuple(int(i) for i in ids[idx]),
                members=tuple(int(i) for i in idx),
                centroid_m=(float(c[0]), float(c[1])),
            )
        )
    return tuple(groups)
