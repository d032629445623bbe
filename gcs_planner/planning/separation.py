"""Separation between aircraft: altitude layers, predicted paths, losses of separation.

Two aircraft are *separated* while they are at least ``horizontal_m`` apart
horizontally or at least ``vertical_m`` apart vertically
(:class:`~gcs_planner.settings.SeparationSettings`).  The plan keeps them so by
construction and then checks it:

* :func:`altitude_layers` gives every aircraft a flight level inside its
  altitude envelope, ``vertical_m`` apart from the envelope's top down, at or
  above the floor its legs need over buildings (:mod:`.clearance`), honouring
  a requested altitude: every aircraft a level apart from each aircraft whose
  predicted path comes within ``horizontal_m`` (plus a margin) of its own, so
  that aircraft far apart all along share the top layer, where the cameras
  see most.  Only when the envelope has too few layers do two neighbours
  share one (they must then be apart horizontally);
* :func:`predict_paths` samples every aircraft's predicted path in time (its
  transition, then its loiter circle, the altitude changing at the climb rate
  from where it is to its layer), from now to a full lap after the last join;
* :func:`check_separation` finds, for every pair, the closest horizontal and
  vertical distances and when they occur, and every second the pair is inside
  both minima: a loss that is already under way at the start (aircraft that
  start closer than the minima, as in the paper) is *initial*, expected to end
  as they reach their layers; any other is a *conflict*;
* :func:`predict_conflicts` is the live check of the daemon: constant-velocity
  extrapolation of the reported positions over a horizon (30 s);
* :func:`phase_kept_gaps_m` bounds how close aircraft loitering on one circle
  can come while phase keeping spaces them (they may then share a layer).

Written by hand: the geometry is a few vectorised numpy lines over (pairs,
times); no package on PyPI predicts separation for loiter and Dubins paths.
Pure: arrays and dataclasses in, new ones out.
"""

from __future__ import annotations

__all__ = [
    "LayerAssignment",
    "PairSeparation",
    "PredictedLoss",
    "PredictedPaths",
    "SeparationReport",
    "altitude_layers",
    "check_separation",
    "layer_grid",
    "loiter_gaps_m",
    "phase_kept_gaps_m",
    "predict_conflicts",
    "predict_paths",
]

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..model import CircleLike, PairSeparation, SeparationReport, Transition

_EXHAUSTIVE = 6  # up to this many aircraft, every placement order is tried (720)
_MOVE_S = 60.0  # when layers are shared, the time near another aircraft that moving one aircraft must save



@dataclass(frozen=True, slots=True, kw_only=True)
class LayerAssignment:
    """Every aircraft's flight level.

    Attributes
    ----------
    altitudes_m : (n,) float, m above the origin
        In the order of the vehicles given to :func:`altitude_layers`.
    layers_m : (k,) float, m
        The layers available, from the top down.
    shared : tuple of (int, int)
        Pairs of neighbours (not ``apart``) less than the spacing apart in
        altitude: too few layers for them.
    crossing : tuple of (int, int)
        Pairs close now whose altitude order flips: one climbs or descends
        through the other's layer.
    unmet : tuple of int
        Vehicle ids whose floor (clearance over buildings) no layer of their
        envelope meets: they are placed at their envelope's top.
    """

    altitudes_m: np.ndarray
    layers_m: np.ndarray
    shared: tuple[tuple[int, int], ...] = ()
    crossing: tuple[tuple[int, int], ...] = ()
    unmet: tuple[int, ...] = ()


def layer_grid(envelopes_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """The altitude layers, ``spacing_m`` apart from the highest envelope's top down to the lowest bottom.

    Parameters
    ----------
    envelopes_m : (n, 2) float, m
        ``[altitude_min_m, altitude_m]`` per aircraft.
    spacing_m : float, m

    Returns
    -------
    (k,) float, m, from the top down
    """
    env = np.asarray(envelopes_m, dtype=float).reshape(-1, 2)
    if len(env) == 0:
        return np.zeros(0)
    top, bottom = float(env[:, 1].max()), float(env[:, 0].min())
    count = int(math.floor((top - bottom) / spacing_m + 1e-9)) + 1 if spacing_m > 0 else 1
    return top - spacing_m * np.arange(max(count, 1))


def altitude_layers(
    vehicle_ids: Sequence[int],
    current_alt_m: np.ndarray,
    envelopes_m: np.ndarray,
    *,
    spacing_m: float,
    floors_m: np.ndarray | None = None,
    requests_m: np.ndarray | None = None,
    apart: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
    near_s: np.ndarray | None = None,
    close_now: np.ndarray | None = None,
) -> LayerAssignment:
    """Give each aircraft an altitude layer, apart from every aircraft it comes near.

    The layers are ``spacing_m`` apart from the highest envelope's top down.
    The aircraft are placed one by one; each takes the highest layer of its own
    envelope, at or above its floor, that is ``spacing_m`` from every aircraft
    placed before it that it comes near (``apart`` False); a request takes the
    free layer nearest to it.  Of the placement orders (every one, up to six
    aircraft; beyond, requests first, then from the highest flying now down,
    ties by id; and every aircraft staying on the layer it holds), the plan takes the one with the fewest neighbours sharing a
    layer (the shortest time near, with ``near_s``) or crossing one another's
    layer on the way while close now (``close_now``), then the fewest floors unmet, requests met best, the highest
    layers, and the fewest aircraft moved (a re-plan keeps each where it is).  A higher camera sees more (the paper's point
    about altitude), so aircraft that keep horizontally apart all along share
    the top layer.  An aircraft with no such layer shares one (the fewest
    neighbours, then the nearest to where it flies), and the pair is reported.

    Parameters
    ----------
    vehicle_ids : sequence of int, length n
    current_alt_m : (n,) float, m
        Where each aircraft is now.
    envelopes_m : (n, 2) float, m
        Each aircraft's ``[altitude_min_m, altitude_m]``.
    spacing_m : float, m
        Vertical distance between layers (``vertical_m``).
    floors_m : (n,) float, m, optional
        Lowest altitude each aircraft may fly (buildings under its legs plus
        the clearance); NaN or absent: none.
    requests_m : (n,) float, m, optional
        A requested altitude per aircraft (NaN: none).
    apart : (n, n) bool, optional
        Pairs that keep horizontally apart all along and may share a layer;
        default none (every aircraft a layer of its own).
    allowed : (n, k) bool, optional
        Which layers of :func:`layer_grid` each aircraft may take besides its
        envelope and floor (a transition clear of the buildings on the way).
    near_s : (n, n) float, s, optional
        How long each pair is predicted near each other: when some must share
        a layer, the pairs that are near the shortest share.
    close_now : (n, n) bool, optional
        Pairs horizontally close now (inside the minimum plus a margin).  Such a
        pair on different layers must keep its altitude order: the aircraft
        that climbs or descends through the other's layer is inside both minima
        for the time it takes (altitudes change monotonically at one rate, so
        keeping the order keeps the pair a layer apart all the way).  A
        crossing counts as a shared layer, weighted by ``near_s``.

    Returns
    -------
    LayerAssignment
    """
    ids = [int(i) for i in vehicle_ids]
    n = len(ids)
    env = np.asarray(envelopes_m, dtype=float).reshape(n, 2)
    cur = np.asarray(current_alt_m, dtype=float).reshape(n)
    if n == 0:
        return LayerAssignment(altitudes_m=np.zeros(0), layers_m=np.zeros(0))
    floor = np.full(n, -np.inf) if floors_m is None else np.nan_to_num(np.asarray(floors_m, float).reshape(n), nan=-np.inf)
    req = np.full(n, np.nan) if requests_m is None else np.asarray(requests_m, dtype=float).reshape(n)
    near = np.ones((n, n), dtype=bool) if apart is None else ~np.asarray(apart, dtype=bool).reshape(n, n)
    np.fill_diagonal(near, False)
    layers = layer_grid(env, spacing_m)
    mask = np.ones((n, len(layers)), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool).reshape(n, len(layers))
    weight = np.ones((n, n)) if near_s is None else np.asarray(near_s, dtype=float).reshape(n, n)
    close = np.zeros((n, n), dtype=bool) if close_now is None else np.asarray(close_now, dtype=bool).reshape(n, n)
    # pairs on different layers now, and close: their order in altitude must not flip
    ordered = np.triu(close & near & (np.abs(cur[:, None] - cur[None, :]) >= 0.5 * spacing_m), k=1)
    base = sorted(range(n), key=lambda i: (not np.isfinite(req[i]), -round(float(cur[i]), 6), ids[i]))
    allowed_layers = [layers[(layers >= env[i, 0] - 1e-6) & (layers <= env[i, 1] + 1e-6) & (layers >= floor[i] - 1e-6) & mask[i]]
                      for i in range(n)]

    def place(order: Sequence[int]) -> tuple[np.ndarray, list[int]]:
        alt = np.full(n, np.nan)
        unmet: list[int] = []
        for i in order:
            ok = allowed_layers[i]
            if len(ok) == 0:
                unmet.append(ids[i])
                alt[i] = env[i, 1]  # nothing meets the floor: as high as it may fly
                continue
            if np.isfinite(req[i]):
                ok = ok[np.argsort(np.abs(ok - req[i]), kind="stable")]
            placed = np.flatnonzero(near[i] & np.isfinite(alt))
            clashes = np.array([int(np.sum(np.abs(alt[placed] - L) < spacing_m - 1e-6)) for L in ok])
            free = np.flatnonzero(clashes == 0)
            if len(free):
                alt[i] = ok[free[0]]
            else:  # every layer it may fly is taken by a neighbour: the fewest, then the nearest to where it is
                alt[i] = ok[np.lexsort((np.abs(ok - cur[i]), clashes))[0]]
        return alt, unmet

    def score(alt: np.ndarray, unmet: list[int]) -> tuple[float, ...]:
        same = np.abs(alt[:, None] - alt[None, :]) < spacing_m - 1e-6
        moved = np.abs(alt - cur) > 0.5
        missed = float(np.nansum(np.abs(alt - req)))
        both = np.triu(same & near, k=1)
        both |= ordered & ((cur[:, None] - cur[None, :]) * (alt[:, None] - alt[None, :]) < 0)  # crossing on the way
        # which pair shares: the one near the shortest, but a re-plan moves aircraft for it only to gain more
        # than _MOVE_S of it per aircraft moved
        shared_cost = float(np.sum(weight[both])) + (_MOVE_S * float(moved.sum()) if both.any() else 0.0)
        return (float(both.sum()), float(len(unmet)), missed, shared_cost, -float(alt.sum()), float(moved.sum()),
                float(np.abs(alt - cur).sum()))

    # the placement order matters when floors or envelopes differ: a few aircraft, every order; more, the heuristic's
    orders = itertools.permutations(base) if n <= _EXHAUSTIVE else iter([base])
    candidates = (place(order) for order in orders)
    # and every aircraft staying on the layer it holds, if it may: what a request or a crossing is weighed against
    on = [np.flatnonzero(np.abs(allowed_layers[i] - cur[i]) < 1e-6) for i in range(n)]
    if all(len(k) for k in on):
        candidates = itertools.chain(candidates, [(cur.copy(), [])])
    best = None
    for alt, unmet in candidates:
        key = score(alt, unmet)
        if best is None or key < best[0]:
            best = (key, alt, unmet)
    assert best is not None
    _, alt, unmet = best
    shared = tuple(
        (ids[i], ids[j]) for i in range(n) for j in range(i + 1, n)
        if near[i, j] and abs(alt[i] - alt[j]) < spacing_m - 1e-6
    )
    crossing = tuple(
        (ids[i], ids[j]) for i, j in zip(*np.nonzero(ordered), strict=True)
        if (cur[i] - cur[j]) * (alt[i] - alt[j]) < 0
    )
    return LayerAssignment(altitudes_m=alt, layers_m=layers, shared=shared, crossing=crossing, unmet=tuple(sorted(unmet)))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PredictedPaths:
    """Every aircraft's predicted position over time.

    Attributes
    ----------
    vehicle_ids : tuple of int, length n
    t_s : (T,) float, s from now
    xyz_m : (n, T, 3) float, ENU m (z above the origin)
    """

    vehicle_ids: tuple[int, ...]
    t_s: np.ndarray
    xyz_m: np.ndarray


def predict_paths(
    transitions: Sequence[Transition],
    circles: Sequence[CircleLike],
    start_alt_m: np.ndarray,
    alt_m: np.ndarray,
    *,
    climb_rate_m_s: float,
    sample_period_s: float = 1.0,
    horizon_s: float | None = None,
) -> PredictedPaths:
    """Sample each aircraft's transition and then its loiter, in time.

    Parameters
    ----------
    transitions : sequence of Transition, length n
        Ground states of each path (``t_s, x_m, y_m, course_rad, speed_m_s``).
    circles : sequence of CircleLike, length n
        The circle each aircraft loiters on after its join.
    start_alt_m, alt_m : (n,) float, m
        Altitude now and the layer it flies to.
    climb_rate_m_s : float, m/s
        Rate of the altitude change (climb and descent).
    sample_period_s : float, s
    horizon_s : float, optional
        Last time sampled; default a full lap after the last join.

    Returns
    -------
    PredictedPaths
    """
    n = len(transitions)
    start = np.asarray(start_alt_m, float).reshape(n)
    goal = np.asarray(alt_m, float).reshape(n)
    speeds = np.array([max(float(tr.states[-1, 4]), 1e-3) for tr in transitions]) if n else np.zeros(0)
    radii = np.array([float(c.radius_m) for c in circles], dtype=float)
    if horizon_s is None:
        joins = [float(tr.join_time_s) for tr in transitions]
        horizon_s = (max(joins) if joins else 0.0) + (float(np.max(2 * np.pi * radii / speeds)) if n else 0.0)
    t = np.arange(0.0, float(horizon_s) + 0.5 * sample_period_s, sample_period_s)
    xyz = np.empty((n, len(t), 3))
    for i, (tr, c) in enumerate(zip(transitions, circles, strict=True)):
        st = tr.states
        join = float(tr.join_time_s)
        before = t <= join
        xyz[i, before, 0] = np.interp(t[before], st[:, 0], st[:, 1])
        xyz[i, before, 1] = np.interp(t[before], st[:, 0], st[:, 2])
        sign = 1.0 if c.direction == "ccw" else -1.0
        cx, cy = (float(v) for v in c.center_m)
        phi = float(math.atan2(st[-1, 2] - cy, st[-1, 1] - cx)) + sign * speeds[i] / radii[i] * (t[~before] - join)
        xyz[i, ~before, 0] = cx + radii[i] * np.cos(phi)
        xyz[i, ~before, 1] = cy + radii[i] * np.sin(phi)
        change = goal[i] - start[i]
        xyz[i, :, 2] = start[i] + np.sign(change) * np.minimum(abs(change), climb_rate_m_s * t)
    return PredictedPaths(vehicle_ids=tuple(int(tr.vehicle_id) for tr in transitions), t_s=t, xyz_m=xyz)


def check_separation(
    paths: PredictedPaths, *, horizontal_m: float, vertical_m: float, of: int | None = None
) -> SeparationReport:
    """Closest distances and losses of separation of every pair.

    Parameters
    ----------
    paths : PredictedPaths
    horizontal_m, vertical_m : float, m
    of : int, optional
        Only the pairs of the aircraft in this row of ``paths`` (a planner
        trying one aircraft's alternatives needs no others).

    Returns
    -------
    SeparationReport
    """
    t = paths.t_s
    n = len(paths.vehicle_ids)
    horizon = float(t[-1]) if len(t) else 0.0
    ii, jj = np.triu_indices(n, k=1)
    if of is not None:
        keep = (ii == of) | (jj == of)
        ii, jj = ii[keep], jj[keep]
    if len(ii) == 0 or len(t) == 0:
        return SeparationReport(horizontal_m=horizontal_m, vertical_m=vertical_m, horizon_s=horizon)
    d = paths.xyz_m[ii] - paths.xyz_m[jj]  # (pairs, T, 3)
    dh = np.hypot(d[..., 0], d[..., 1])
    dv = np.abs(d[..., 2])
    d3 = np.sqrt(dh**2 + dv**2)
    inside = (dh < horizontal_m) & (dv < vertical_m)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    # the initial run: inside from the first sample on
    initial = np.cumprod(inside, axis=1).astype(bool)
    later = inside & ~initial
    rows = np.arange(len(ii))
    ih, iv, i3 = np.argmin(dh, axis=1), np.argmin(dv, axis=1), np.argmin(d3, axis=1)
    any_later = later.any(axis=1)
    first = np.argmax(later, axis=1)
    loss = inside.sum(axis=1) * dt
    initial_loss = initial.sum(axis=1) * dt
    mh, mv, m3 = dh[rows, ih], dv[rows, iv], d3[rows, i3]
    ids = paths.vehicle_ids
    pairs = [
        PairSeparation(
            vehicles=(ids[ii[p]], ids[jj[p]]),
            min_horizontal_m=float(mh[p]), min_horizontal_at_s=float(t[ih[p]]),
            min_vertical_m=float(mv[p]), min_vertical_at_s=float(t[iv[p]]),
            closest_m=float(m3[p]), closest_at_s=float(t[i3[p]]),
            loss_s=float(loss[p]), initial_loss_s=float(initial_loss[p]),
            conflict_at_s=float(t[first[p]]) if any_later[p] else None,
        )
        for p in range(len(ii))
    ]
    return SeparationReport(horizontal_m=horizontal_m, vertical_m=vertical_m, horizon_s=horizon, pairs=tuple(pairs))


@dataclass(frozen=True, slots=True, kw_only=True)
class PredictedLoss:
    """A pair predicted to lose separation by constant-velocity extrapolation.

    Attributes
    ----------
    vehicles : (int, int)
    in_s : float, s
        Time from now to the first loss (0: they are inside the minima now).
    horizontal_m, vertical_m : float, m
        Their distances at that moment.
    """

    vehicles: tuple[int, int]
    in_s: float
    horizontal_m: float
    vertical_m: float


def predict_conflicts(
    vehicle_ids: Sequence[int],
    positions_m: np.ndarray,
    velocities_m_s: np.ndarray,
    *,
    horizontal_m: float,
    vertical_m: float,
    horizon_s: float = 30.0,
    step_s: float = 0.5,
    altitude_tolerance_m: float = 0.0,
    level_off_m: np.ndarray | None = None,
) -> tuple[PredictedLoss, ...]:
    """Pairs that lose separation within the horizon if every aircraft keeps its velocity.

    Parameters
    ----------
    vehicle_ids : sequence of int, length n
    positions_m : (n, 3) float, ENU m
    velocities_m_s : (n, 3) float, ENU m/s
    horizontal_m, vertical_m : float, m
    horizon_s, step_s : float, s
    altitude_tolerance_m : float, m
        Height-keeping error tolerated (``SeparationSettings.altitude_tolerance_m``):
        a pair counts as inside the vertical minimum only below
        ``vertical_m - altitude_tolerance_m``, so that aircraft on adjacent
        layers, reported a little less than ``vertical_m`` apart, are
        separated.  0 (the default): exactly ``vertical_m``.
    level_off_m : (n,) float, m, optional
        The altitude each aircraft levels off at (its planned layer; NaN: none):
        an aircraft climbing or descending towards it stops there instead of
        flying on through the layers beyond it.  Absent: pure constant velocity.

    Returns
    -------
    tuple of PredictedLoss
        Earliest loss first.
    """
    ids = [int(i) for i in vehicle_ids]
    n = len(ids)
    ii, jj = np.triu_indices(n, k=1)
    if len(ii) == 0:
        return ()
    pos = np.asarray(positions_m, float).reshape(n, 3)
    vel = np.asarray(velocities_m_s, float).reshape(n, 3)
    t = np.arange(0.0, horizon_s + 0.5 * step_s, step_s)
    xyz = pos[:, None, :] + vel[:, None, :] * t[None, :, None]  # (n, T, 3)
    if level_off_m is not None:
        level = np.asarray(level_off_m, float).reshape(n)
        z = xyz[..., 2]
        toward = np.isfinite(level) & (np.sign(vel[:, 2]) == np.sign(np.nan_to_num(level) - pos[:, 2]))
        up = (toward & (vel[:, 2] > 0))[:, None]
        down = (toward & (vel[:, 2] < 0))[:, None]
        lv = np.nan_to_num(level)[:, None]
        xyz[..., 2] = np.where(up, np.minimum(z, lv), np.where(down, np.maximum(z, lv), z))
    rel = xyz[ii] - xyz[jj]  # (pairs, T, 3)
    dh = np.hypot(rel[..., 0], rel[..., 1])
    dv = np.abs(rel[..., 2])
    inside = (dh < horizontal_m) & (dv < vertical_m - altitude_tolerance_m)
    out = []
    for p in np.flatnonzero(inside.any(axis=1)):
        k = int(np.argmax(inside[p]))
        out.append(PredictedLoss(vehicles=(ids[ii[p]], ids[jj[p]]), in_s=float(t[k]),
                                 horizontal_m=float(dh[p, k]), vertical_m=float(dv[p, k])))
    return tuple(sorted(out, key=lambda x: (x.in_s, x.vehicles)))


def loiter_gaps_m(
    centers_m: np.ndarray, radii_m: np.ndarray, alt_m: np.ndarray, shared_slots: Sequence[tuple[int, int] | None], *,
    vertical_m: float,
) -> np.ndarray:
    """The closest two aircraft can come while they loiter for ever: (n, n) m, inf where vertically apart.

    The predicted paths cover one lap after the last join; loiters last, and
    two aircraft on one layer whose circles come close meet sooner or later
    unless they share one circle, phase-kept.

    Parameters
    ----------
    centers_m : (n, 2) float, ENU m
    radii_m, alt_m : (n,) float, m
    shared_slots : sequence of (slot, n_sharing) or None, length n
        Slot on a shared circle (phase-kept, evenly spaced) or None.
    vertical_m : float, m

    Returns
    -------
    (n, n) float, m
        Pairs on one layer: the smallest horizontal distance between their
        circles (0 where they cross), or for two slots of one shared circle
        the chord between the slots; ``inf`` for pairs ``vertical_m`` apart
        or more and on the diagonal.
    """
    c = np.asarray(centers_m, dtype=float).reshape(-1, 2)
    r = np.asarray(radii_m, dtype=float).reshape(-1)
    z = np.asarray(alt_m, dtype=float).reshape(-1)
    n = len(r)
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    gap = np.maximum.reduce([np.zeros_like(d), d - r[:, None] - r[None, :], np.abs(r[:, None] - r[None, :]) - d])
    for i in range(n):
        for j in range(n):
            si, sj = shared_slots[i], shared_slots[j]
            if i != j and si is not None and sj is not None and d[i, j] < 1e-6 and abs(r[i] - r[j]) < 1e-6:
                k = max(si[1], 1)
                gap[i, j] = 2.0 * r[i] * abs(math.sin(math.pi * (si[0] - sj[0]) / k))
    gap[np.abs(z[:, None] - z[None, :]) >= vertical_m - 1e-6] = np.inf
    np.fill_diagonal(gap, np.inf)
    return gap


def phase_kept_gaps_m(polar_rad: np.ndarray, radius_m: float, *, ccw: bool) -> np.ndarray:
    """The closest aircraft loitering on one circle come while phase keeping spaces them evenly: (a, a) m.

    Phase keeping (:mod:`.phasing`, calm air) keeps the aircraft's order round
    the circle and drives each gap between neighbours in that order from where
    it is towards ``2 pi / a`` without overshoot (the gap shrinks only while it
    is wider than even, when the one ahead is slower).  A pair's angle, a sum
    of neighbouring gaps, therefore stays between the sums of each gap's lower
    and upper ends (one way round, and ``2 pi`` less the sums the other way
    round), and its chord, ``2 R sin(angle / 2)`` (concave in the angle),
    is least at one end of that interval.

    Parameters
    ----------
    polar_rad : (a,) float, rad
        The aircraft's polar angles about the centre (ENU, from east), all of
        the circle's aircraft.
    radius_m : float, m
    ccw : bool
        Direction of flight.

    Returns
    -------
    (a, a) float, m
        Lower bound of each pair's horizontal distance from now on; ``inf`` on
        the diagonal.
    """
    th = np.asarray(polar_rad, dtype=float).reshape(-1)
    a = len(th)
    out = np.full((a, a), np.inf)
    if a < 2:
        return out
    u = np.remainder((1.0 if ccw else -1.0) * th, 2.0 * np.pi)
    order = np.argsort(u, kind="stable")
    gaps = np.remainder(np.diff(u[order], append=u[order[0]] + 2.0 * np.pi), 2.0 * np.pi)
    even = 2.0 * np.pi / a
    lo = np.concatenate([[0.0], np.cumsum(np.minimum(gaps, even))])
    hi = np.concatenate([[0.0], np.cumsum(np.maximum(gaps, even))])
    for p in range(a):
        for q in range(p + 1, a):
            # the angle one way round and 2 pi less the other way round: both bounds hold
            low = max(lo[q] - lo[p], 2.0 * np.pi - (hi[a] - hi[q] + hi[p]))
            high = min(hi[q] - hi[p], 2.0 * np.pi - (lo[a] - lo[q] + lo[p]))
            chord = 2.0 * radius_m * min(math.sin(0.5 * low), math.sin(0.5 * high))
            out[order[p], order[q]] = out[order[q], order[p]] = max(chord, 0.0)
    return out
