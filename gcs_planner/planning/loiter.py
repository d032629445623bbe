"""Visibility-optimal loiter circles (paper section 3.2).

The objective
-------------
For a centre ``c``, radius ``r = airframe.turn_radius_min_m``, altitude
``h = airframe.altitude_m`` and ``K`` equally spaced circle points
``p_k(c) = (c + r (cos 2 pi k / K, sin 2 pi k / K), h)``, the visibility of a
group of targets ``g`` (on the ground, z = 0) is

    V(c) = 1 / (K |g|)  sum_k sum_{j in g}  visible(p_k(c), target_j)

with the camera at ``p_k`` aimed at the group's centroid on the ground and
``visible`` the camera model of :func:`~gcs_planner.planning.camera.camera_visible`.
:func:`circle_visibility` computes it for many centres in one line-of-sight
batch; every optimiser here is judged by that number.

The optimisers
--------------
``paper`` (:func:`paper_circle`), the four steps of section 3.2:

1. sample points: the group's targets are the ground samples; the building
   samples of the paper's reference [5] only serve to decide whether a line of
   sight is blocked, which the exact line-of-sight engine decides instead;
2. for each circle point around the centroid, count the blocked lines of sight
   to the ground samples (the point cost);
3. the worst direction is the one from the centre to the circle point of
   highest point cost (the mean direction of the tied points);
4. move the centre away from the worst direction in steps of
   ``LoiterSettings.paper_step_m`` while the integrated cost (the sum of the
   point costs) keeps falling.

``optimised`` (the project's default, :func:`optimise_circle`): a global
candidate set (the centroid, every centre the paper's method visits, rings
around the centroid and a seeded jittered grid over the flight area) screened
in one batch on a cheaper version of V (every sixth circle point, a seeded
subset of the targets); the best few are scored on the full V; then a compass
pattern search (axes, then diagonals, then half the step) on the cheap V from
the best, whose best few points are scored on the full V.  The answer is the
best centre scored on the full V, ties going to the smaller mean slant range;
the centroid and the paper's result are among them, so the chosen V is never
below either.

Direction of flight: V does not depend on it (the gimballed camera is aimed
at the centroid from every circle point), so it is a convention,
``LoiterSettings.direction``: counter-clockwise by default, the same for every
circle so that aircraft sharing one fly it consistently (paper section 3.3).

Circles are chosen independently per group (the fleet layout stage,
:mod:`.layout`, then decides whether the fleet flies them or one shared
circle); :func:`plan_circles` reports the pairs that overlap (centres closer
than the sum of the radii) for a later stage to deconflict, and steers circles off buildings that reach the flight
altitude when it can (warning about those it cannot).

Pure: arrays and dataclasses in, dataclasses out; randomness only from the
``Generator`` argument.
"""

from __future__ import annotations

__all__ = [
    "CircleOverlap",
    "Keepout",
    "LoiterCircle",
    "LoiterPlan",
    "LoiterSettings",
    "check_xy",
    "circle_points",
    "circle_visibility",
    "clamp_to_area",
    "loiter_flight_area",
    "mean_slant_range",
    "optimise_circle",
    "paper_circle",
    "plan_circles",
]

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import InputError
from ..model import Airframe, Area, Building, Camera, CircleOverlap, Group, LoiterCircle, LoiterPlan
from ..settings import LoiterSettings
from .camera import boresight_towards, cone_and_range
from .city import buildings_containing
from .line_of_sight import LineOfSight

_V_TIE = 1e-12  # V values closer than this are a tie (V is a multiple of 1 / (K n))


# --------------------------------------------------------------------------- objective


def circle_points(centers_m: np.ndarray, radius_m: float, altitude_m: float, samples: int) -> np.ndarray:
    """The K equally spaced points of circles.

    Parameters
    ----------
    centers_m : (c, 2) float, ENU m
    radius_m : float, m
    altitude_m : float, m
    samples : int
        K; point k is at angle 2 pi k / K counter-clockwise from east.

    Returns
    -------
    (c, K, 3) float, ENU m
    """
    c = np.asarray(centers_m, dtype=float).reshape(-1, 2)
    ang = 2.0 * np.pi * np.arange(samples) / samples
    out = np.empty((len(c), samples, 3))
    out[..., 0] = c[:, :1] + radius_m * np.cos(ang)
    out[..., 1] = c[:, 1:] + radius_m * np.sin(ang)
    out[..., 2] = altitude_m
    return out


class _Objective:
    """V and the mean slant range of circles about one group, with call counting."""

    def __init__(
        self,
        targets_m: np.ndarray,
        aim_m: np.ndarray,
        *,
        los: LineOfSight,
        airframe: Airframe,
        camera: Camera,
        samples: int,
    ) -> None:
        self.targets = np.column_stack([targets_m, np.zeros(len(targets_m))])
        self.aim = np.array([aim_m[0], aim_m[1], 0.0])
        self.los = los
        self.camera = camera
        self.radius = airframe.turn_radius_min_m
        self.altitude = airframe.altitude_m
        self.samples = samples
        self.evaluations = 0

    def points(self, centers: np.ndarray, stride: int = 1) -> np.ndarray:
        pts = circle_points(centers, self.radius, self.altitude, self.samples)[:, ::stride]
        return pts.reshape(-1, 3)

    def score(
        self, centers: np.ndarray, *, stride: int = 1, subset: np.ndarray | None = None, counts: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """V, mean slant range, and optionally the blocked counts, of centres (c, 2).

        Returns ``(V (c,), slant (c,), blocked (c, K') int or None)`` where K'
        is the number of circle points used (``K / stride``, rounded up).
        ``counts=True`` tests the line of sight of every pair, not only those
        inside the camera cone, so that the paper's point costs come for free.
        """
        centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        self.evaluations += len(centers)
        tgt = self.targets if subset is None else self.targets[subset]
        if len(centers) == 0:
            return np.zeros(0), np.zeros(0), (np.zeros((0, 0), dtype=np.int64) if counts else None)
        pts = self.points(centers, stride)
        cone, slant = cone_and_range(pts, boresight_towards(pts, self.aim), tgt, self.camera)
        blocked = self.los.blocked_pairs(pts, tgt, mask=None if counts else cone)
        vis = cone & ~blocked
        c = len(centers)
        v = vis.reshape(c, -1).mean(axis=1)
        s = slant.reshape(c, -1).mean(axis=1)
        return v, s, (blocked.sum(axis=1).reshape(c, -1) if counts else None)


def mean_slant_range(
    center_m: Sequence[float],
    radius_m: float,
    altitude_m: float,
    targets_m: np.ndarray,
    *,
    samples: int = 72,
) -> float:
    """Mean distance from the K points of a circle to targets on the ground.

    Parameters
    ----------
    center_m : (2,) float, ENU m
    radius_m : float, m
    altitude_m : float, m
        The circle's altitude above the targets (z = 0).
    targets_m : (n, 2) float, ENU m
    samples : int
        K, the circle points of :func:`circle_points`.

    Returns
    -------
    float, m
        ``mean_k mean_j |p_k - (t_j, 0)|``: what :attr:`LoiterCircle.mean_slant_range_m`
        reports; at least ``altitude_m``; NaN when there are no targets.

    Raises
    ------
    InputError
        Wrong shapes or non-finite coordinates.
    """
    tgt = check_xy("targets_m", np.asarray(targets_m, dtype=float).reshape(-1, 2))
    c = check_xy("center_m", center_m)
    if len(tgt) == 0:
        return float("nan")
    pts = circle_points(c[:1], float(radius_m), float(altitude_m), samples)[0]
    rel = pts[:, None, :] - np.column_stack([tgt, np.zeros(len(tgt))])[None, :, :]
    return float(np.sqrt(np.einsum("knd,knd->kn", rel, rel)).mean())


def circle_visibility(
    centers_m: np.ndarray,
    targets_m: np.ndarray,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    samples: int = 72,
    aim_m: Sequence[float] | None = None,
) -> np.ndarray:
    """V of circles about one group (the objective every optimiser is judged by).

    Parameters
    ----------
    centers_m : (c, 2) float, ENU m
    targets_m : (n, 2) float, ENU m
        The group's targets, on the ground (z = 0); n >= 1.
    los : LineOfSight
    airframe : Airframe
        Radius ``turn_radius_min_m``, altitude ``altitude_m``.
    camera : Camera
    samples : int
        K.
    aim_m : (2,) float, optional, ENU m
        Camera aim point on the ground; default the targets' centroid.

    Returns
    -------
    (c,) float
        V in [0, 1].

    Raises
    ------
    InputError
        No targets, wrong shapes or non-finite coordinates.
    """
    tgt = _check_targets(targets_m)
    c = check_xy("centers_m", centers_m)
    aim = tgt.mean(axis=0) if aim_m is None else check_xy("aim_m", aim_m)[0]
    obj = _Objective(tgt, aim, los=los, airframe=airframe, camera=camera, samples=samples)
    return obj.score(c)[0]


def check_xy(name: str, arr: object) -> np.ndarray:
    """Points as a float (n, 2) array of ENU metres, one point (2,) as (1, 2).

    Parameters
    ----------
    name : str
        How to name the argument in an error.
    arr : array-like, (n, 2) or (2,), ENU m

    Raises
    ------
    InputError
        Another shape, or non-finite coordinates (the first rows are named).
    """
    a = np.asarray(arr, dtype=float)
    if a.ndim == 1 and a.shape[0] == 2:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"{name} must be (n, 2) ENU metres, got shape {a.shape}")
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise InputError(f"{name} has non-finite (NaN or infinite) coordinates in rows {bad[:5].tolist()}")
    return a


def _check_targets(targets_m: object) -> np.ndarray:
    tgt = check_xy("targets_m", targets_m)
    if len(tgt) == 0:
        raise InputError("a loiter circle needs at least one target: the group is empty")
    return tgt


def _better(v_a: float, s_a: float, v_b: float, s_b: float) -> bool:
    """Whether (V, slant) a beats b: higher V, ties to the smaller slant range."""
    if v_a > v_b + _V_TIE:
        return True
    return abs(v_a - v_b) <= _V_TIE and s_a < s_b


def _best_index(v: np.ndarray, s: np.ndarray) -> int:
    top = v.max()
    tied = np.flatnonzero(v >= top - _V_TIE)
    return int(tied[np.argmin(s[tied])])


# --------------------------------------------------------------------------- feasibility


class Keepout:
    """Circles must not pass over buildings that reach the flight altitude.

    Parameters
    ----------
    obstacles : sequence of Building
        The buildings to keep out of (those that reach the flight altitude).
    radius_m : float, m
        The radius of the circles tested.
    """

    def __init__(self, obstacles: Sequence[Building], radius_m: float) -> None:
        self.radius = radius_m
        self.polys = [Polygon(b.footprint_m) for b in obstacles]
        self.verts = [np.asarray(b.footprint_m, dtype=float) for b in obstacles]
        self.names = [b.name or f"building {i}" for i, b in enumerate(obstacles)]

    def hits(self, centers: np.ndarray) -> np.ndarray:
        """(c, o) bool: circle of each centre meets each obstacle's footprint."""
        centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        out = np.zeros((len(centers), len(self.polys)), dtype=bool)
        if not self.polys or not len(centers):
            return out
        pts = shapely.points(centers)
        for j, (poly, v) in enumerate(zip(self.polys, self.verts, strict=True)):
            near = shapely.distance(pts, poly)
            far = np.linalg.norm(centers[:, None, :] - v[None, :, :], axis=2).max(axis=1)
            out[:, j] = (near <= self.radius) & (far >= self.radius)
        return out

    def ok(self, centers: np.ndarray) -> np.ndarray:
        """(c,) bool: the circle of each centre meets no obstacle."""
        return ~self.hits(centers).any(axis=1)


# --------------------------------------------------------------------------- optimisers


def loiter_flight_area(area: Area, radius_m: float, settings: LoiterSettings) -> Area:
    """Where loiter centres may be: the area grown by ``settings.flight_margin_m`` (default: the radius)."""
    margin = radius_m if settings.flight_margin_m is None else settings.flight_margin_m
    return area.grown(margin)


def clamp_to_area(centers: np.ndarray, fa: Area) -> np.ndarray:
    """Centres (c, 2) ENU m moved to the nearest point of ``fa`` (clipped per axis), (c, 2)."""
    c = np.asarray(centers, dtype=float).reshape(-1, 2)
    return np.column_stack([np.clip(c[:, 0], fa.x_min_m, fa.x_max_m), np.clip(c[:, 1], fa.y_min_m, fa.y_max_m)])


class _Pool:
    """Every centre scored on the full V, to pick the best feasible one."""

    def __init__(self) -> None:
        self.c: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.s: list[np.ndarray] = []

    def add(self, centers: np.ndarray, v: np.ndarray, s: np.ndarray) -> None:
        self.c.append(np.asarray(centers, dtype=float).reshape(-1, 2))
        self.v.append(np.asarray(v, dtype=float))
        self.s.append(np.asarray(s, dtype=float))

    def best(self, keepout: Keepout) -> tuple[np.ndarray, float, float]:
        c, v, s = np.vstack(self.c), np.concatenate(self.v), np.concatenate(self.s)
        feasible = keepout.ok(c)
        pick = np.flatnonzero(feasible) if feasible.any() else np.arange(len(c))
        i = pick[_best_index(v[pick], s[pick])]
        return c[i], float(v[i]), float(s[i])


def _paper_search(
    obj: _Objective, start: np.ndarray, cost: np.ndarray, fa: Area, settings: LoiterSettings, pool: _Pool
) -> np.ndarray:
    """Steps 3-4 of the paper's method from ``start``, whose point costs (K,) are given.

    Every centre visited is scored on the full V and added to ``pool``.
    Returns the centre (2,).
    """
    if cost.max() == 0:
        return start
    ang = 2.0 * np.pi * np.arange(obj.samples) / obj.samples
    worst = cost == cost.max()
    w = np.array([np.cos(ang[worst]).sum(), np.sin(ang[worst]).sum()])
    if np.linalg.norm(w) < 1e-9:  # tied points cancel out: take the first
        w = np.array([np.cos(ang[worst][0]), np.sin(ang[worst][0])])
    away = -w / np.linalg.norm(w)
    best_c, best_j = start, int(cost.sum())
    m = 0
    while m < settings.paper_max_steps:
        steps = np.arange(m + 1, min(m + settings.paper_batch, settings.paper_max_steps) + 1)
        cand = start[None, :] + settings.paper_step_m * steps[:, None] * away[None, :]
        inside = fa.contains(cand)
        cut = not inside.all()
        cand = cand[: int(np.argmin(inside))] if cut else cand
        if len(cand) == 0:
            break
        v, s, counts = obj.score(cand, counts=True)
        pool.add(cand, v, s)
        for c, j in zip(cand, counts.sum(axis=1), strict=True):
            if j >= best_j:
                return best_c
            best_c, best_j = c, int(j)
        if cut:
            break
        m = int(steps[-1])
    return best_c


def _screen_set(
    centroid: np.ndarray, fa: Area, radius: float, settings: LoiterSettings, rng: np.random.Generator
) -> np.ndarray:
    """Rings about the centroid and a seeded jittered grid over the flight area, (m, 2)."""
    parts: list[np.ndarray] = []
    n_ring = settings.screen_ring_points
    for i, f in enumerate(settings.screen_rings):
        ang = 2.0 * np.pi * (np.arange(n_ring) + 0.5 * (i % 2)) / n_ring  # alternate rings are staggered
        parts.append(centroid + f * radius * np.column_stack([np.cos(ang), np.sin(ang)]))
    if settings.screen_candidates > 0:
        w, h = fa.x_max_m - fa.x_min_m, fa.y_max_m - fa.y_min_m
        nx = max(1, int(round(np.sqrt(settings.screen_candidates * w / h))))
        ny = max(1, int(round(settings.screen_candidates / nx)))
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
        cells = np.column_stack([ix.ravel(), iy.ravel()]) + rng.uniform(0.0, 1.0, (nx * ny, 2))
        parts.append(np.array([fa.x_min_m, fa.y_min_m]) + cells * np.array([w / nx, h / ny]))
    return clamp_to_area(np.vstack(parts), fa) if parts else np.zeros((0, 2))


def _local_search(
    obj: _Objective, start: np.ndarray, fa: Area, keepout: Keepout, settings: LoiterSettings, pool: _Pool,
    subset: np.ndarray | None = None,
) -> None:
    """Compass pattern search on the cheap V (every ``local_stride``-th circle
    point, the targets of ``subset`` when given) from ``start``; the best
    points it visits are scored on the full V and added to ``pool``."""
    stride = settings.local_stride
    step = settings.local_step_m if settings.local_step_m is not None else obj.radius / 10.0
    v0, s0, _ = obj.score(start, stride=stride, subset=subset)
    c, v, s = start, float(v0[0]), float(s0[0])
    seen_c, seen_v, seen_s = [start[None, :]], [v0], [s0]
    axes = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    diagonals = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) / np.sqrt(2.0)
    polls = 0
    use_diag = False
    while step >= settings.local_tolerance_m and polls < settings.local_max_polls:
        cand = clamp_to_area(c[None, :] + step * (diagonals if use_diag else axes), fa)
        cand = cand[np.linalg.norm(cand - c, axis=1) > 1e-9]
        cand = cand[keepout.ok(cand)] if len(cand) else cand
        polls += 1
        moved = False
        if len(cand):
            vv, ss, _ = obj.score(cand, stride=stride, subset=subset)
            seen_c.append(cand)
            seen_v.append(vv)
            seen_s.append(ss)
            i = _best_index(vv, ss)
            if _better(float(vv[i]), float(ss[i]), v, s):
                c, v, s = cand[i], float(vv[i]), float(ss[i])
                moved = True
        if not moved:
            if use_diag:
                step *= 0.5
            use_diag = not use_diag
    all_c, all_v, all_s = np.vstack(seen_c), np.concatenate(seen_v), np.concatenate(seen_s)
    order = np.lexsort((all_s, -all_v))
    order = order[np.linalg.norm(all_c[order] - start, axis=1) > 1e-9][: settings.local_finalists]
    if len(order):
        fv, fs, _ = obj.score(all_c[order])
        pool.add(all_c[order], fv, fs)


def paper_circle(
    targets_m: np.ndarray,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    flight_area: Area,
    settings: LoiterSettings = LoiterSettings(),
) -> tuple[tuple[float, float], float]:
    """The paper's method (section 3.2, four steps; see the module docstring).

    Parameters
    ----------
    targets_m : (n, 2) float, ENU m
    los : LineOfSight
    airframe : Airframe
    camera : Camera
    flight_area : Area
        The centre stays inside it.
    settings : LoiterSettings

    Returns
    -------
    center_m : (float, float), ENU m
    visibility : float
        V at that centre (the same objective as every other optimiser).
    """
    tgt = _check_targets(targets_m)
    aim = tgt.mean(axis=0)
    obj = _Objective(tgt, aim, los=los, airframe=airframe, camera=camera, samples=settings.samples)
    start = clamp_to_area(aim, flight_area)[0]
    v0, s0, cost = obj.score(start, counts=True)
    pool = _Pool()
    c = _paper_search(obj, start, cost[0], flight_area, settings, pool)
    if c is start:
        return (float(c[0]), float(c[1])), float(v0[0])
    v = float(obj.score(c)[0][0])
    return (float(c[0]), float(c[1])), v


def optimise_circle(
    targets_m: np.ndarray,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    flight_area: Area,
    rng: np.random.Generator,
    settings: LoiterSettings = LoiterSettings(),
    group: int = 0,
    obstacles: Sequence[Building] = (),
) -> LoiterCircle:
    """Choose the loiter circle of one group.

    Parameters
    ----------
    targets_m : (n, 2) float, ENU m
        The group's targets on free ground, n >= 1.
    los : LineOfSight
    airframe : Airframe
    camera : Camera
    flight_area : Area
        Where the centre may lie.
    rng : numpy.random.Generator
        Seeds the jittered grid of candidates and the screening subset.
    settings : LoiterSettings
    group : int
        Copied into the result.
    obstacles : sequence of Building
        Buildings the circle must not pass over (those reaching the flight
        altitude); centres whose circle meets one are taken only when no
        candidate avoids them all.

    Returns
    -------
    LoiterCircle

    Raises
    ------
    InputError
        No targets or non-finite coordinates.
    """
    tgt = _check_targets(targets_m)
    keepout = Keepout(obstacles, airframe.turn_radius_min_m)
    draws = _draw(tgt, flight_area, airframe.turn_radius_min_m, keepout, settings, rng)
    return _optimise(tgt, draws, los=los, airframe=airframe, camera=camera, flight_area=flight_area,
                     settings=settings, group=group, keepout=keepout)


class _Draws:
    """Every random choice of one group's circle search, drawn before any scoring.

    Drawn for the groups in order on the caller's thread, so that scoring the
    groups on worker threads (:func:`plan_circles`) gives the same circles as
    scoring them one after the other.
    """

    __slots__ = ("candidates", "local", "screen")

    def __init__(self, candidates: np.ndarray, screen: np.ndarray | None, local: np.ndarray | None) -> None:
        self.candidates = candidates
        self.screen = screen
        self.local = local


def _draw(tgt: np.ndarray, fa: Area, r: float, keepout: Keepout, settings: LoiterSettings,
          rng: np.random.Generator) -> _Draws:
    if settings.method == "paper":
        return _Draws(np.zeros((0, 2)), None, None)
    centroid = clamp_to_area(tgt.mean(axis=0), fa)[0]
    cand = _screen_set(centroid, fa, r, settings, rng)
    cand = cand[keepout.ok(cand)]
    n = len(tgt)
    screen = np.sort(rng.choice(n, settings.screen_targets, replace=False)) if len(cand) and n > settings.screen_targets else None
    local = np.sort(rng.choice(n, settings.local_targets, replace=False)) if n > settings.local_targets else None
    return _Draws(cand, screen, local)


def _optimise(
    tgt: np.ndarray,
    draws: _Draws,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    flight_area: Area,
    settings: LoiterSettings,
    group: int,
    keepout: Keepout,
) -> LoiterCircle:
    aim = tgt.mean(axis=0)
    r = airframe.turn_radius_min_m
    obj = _Objective(tgt, aim, los=los, airframe=airframe, camera=camera, samples=settings.samples)
    centroid = clamp_to_area(aim, flight_area)[0]
    pool = _Pool()

    # the centroid circle (its blocked counts are the paper's point costs)
    run_paper = settings.method == "paper" or bool(settings.report_paper)
    v0, s0, cost = obj.score(centroid, counts=run_paper)
    pool.add(centroid, v0, s0)
    v_centroid = float(v0[0])
    paper_c: np.ndarray | None = None
    v_paper: float | None = None
    if run_paper:
        assert cost is not None
        paper_pool = _Pool()
        paper_pool.add(centroid, v0, s0)
        paper_c = _paper_search(obj, centroid, cost[0], flight_area, settings, paper_pool)
        pc, pv, ps = np.vstack(paper_pool.c), np.concatenate(paper_pool.v), np.concatenate(paper_pool.s)
        k = int(np.argmin(np.linalg.norm(pc - paper_c, axis=1)))
        v_paper = float(pv[k])
        pool.add(pc, pv, ps)

    if settings.method == "paper":
        assert paper_c is not None and v_paper is not None
        best_c, best_v = paper_c, v_paper
        best_s = float(np.concatenate(paper_pool.s)[k])
    else:
        # global: screen a candidate set on the cheap V, full V for the finalists
        cand = draws.candidates
        if len(cand):
            sv, ss, _ = obj.score(cand, stride=settings.screen_stride, subset=draws.screen)
            finalists = cand[np.lexsort((ss, -sv))[: settings.finalists]]
            if draws.local is not None:  # a large group: the finalists ranked on the search's subset, the best on all
                lv, ls, _ = obj.score(finalists, subset=draws.local)
                finalists = finalists[[_best_index(lv, ls)]]
            fv, fs, _ = obj.score(finalists)
            pool.add(finalists, fv, fs)
        # local: pattern search from the best so far
        start, _, _ = pool.best(keepout)
        _local_search(obj, start, flight_area, keepout, settings, pool, draws.local)
        best_c, best_v, best_s = pool.best(keepout)

    return LoiterCircle(
        group=group,
        center_m=(float(best_c[0]), float(best_c[1])),
        radius_m=float(r),
        altitude_m=float(airframe.altitude_m),
        direction=settings.direction,
        visibility=best_v,
        visibility_centroid=v_centroid,
        visibility_paper=v_paper,
        center_paper_m=(float(paper_c[0]), float(paper_c[1])) if paper_c is not None else None,
        mean_slant_range_m=best_s,
        aim_m=(float(aim[0]), float(aim[1])),
        n_targets=len(tgt),
        evaluations=obj.evaluations,
    )


# --------------------------------------------------------------------------- all groups


def plan_circles(
    groups: Sequence[Group],
    positions_m: np.ndarray,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    area: Area,
    rng: np.random.Generator,
    buildings: Sequence[Building] = (),
    settings: LoiterSettings = LoiterSettings(),
    threads: int = 1,
) -> LoiterPlan:
    """Choose every group's loiter circle, independently, and report overlaps.

    Parameters
    ----------
    groups : sequence of Group
        ``members`` index rows of ``positions_m``.
    positions_m : (n, 2) float, ENU m
        Target positions (the grouped tracks).
    los : LineOfSight
    airframe : Airframe
    camera : Camera
    area : Area
        The operational area; centres lie in it grown by
        ``settings.flight_margin_m`` (default the radius).
    rng : numpy.random.Generator
    buildings : sequence of Building
        The footprints of ``los``: targets inside one are left out of the
        objective (warned), and circles are kept off those reaching the flight
        altitude when possible (warned otherwise).
    settings : LoiterSettings
    threads : int
        Groups scored at once on worker threads (the line-of-sight engine and
        numpy release the GIL); the circles do not depend on it: every random
        choice is drawn first, group by group, on the caller's thread.

    Returns
    -------
    LoiterPlan

    Raises
    ------
    InputError
        A group with no members, a member index out of range, or non-finite
        coordinates.
    """
    pos = check_xy("positions_m", np.asarray(positions_m, dtype=float).reshape(-1, 2))
    r = airframe.turn_radius_min_m
    fa = loiter_flight_area(area, r, settings)
    warnings: list[str] = []
    inside = buildings_containing(buildings, pos) if len(buildings) else np.full(len(pos), -1)
    tall = [b for b in buildings if b.height_m >= airframe.altitude_m]
    keepout = Keepout(tall, r)
    circles: list[LoiterCircle | None] = []
    jobs: list[tuple[int, int, np.ndarray, _Draws]] = []
    for g in groups:
        members = np.asarray(g.members, dtype=np.int64)
        if len(members) == 0:
            raise InputError(f"group {g.id} has no targets: a loiter circle needs at least one")
        if members.min() < 0 or members.max() >= len(pos):
            raise InputError(f"group {g.id} refers to target rows outside the {len(pos)} positions given")
        free = members[inside[members] < 0]
        if len(free) < len(members):
            ids = [g.target_ids[i] for i in np.flatnonzero(inside[members] >= 0)] if len(g.target_ids) == len(members) else []
            shown = ", ".join(str(i) for i in ids[:5]) + (" ..." if len(ids) > 5 else "")
            warnings.append(
                f"group {g.id}: {len(members) - len(free)} target(s) inside buildings left out of the visibility objective"
                + (f" (ids {shown})" if ids else "")
            )
        if len(free) == 0:
            c = clamp_to_area(pos[members].mean(axis=0), fa)[0]
            warnings.append(f"group {g.id}: every target is inside a building; circle centred on the centroid, visibility 0")
            circles.append(
                LoiterCircle(
                    group=g.id,
                    center_m=(float(c[0]), float(c[1])),
                    radius_m=float(r),
                    altitude_m=float(airframe.altitude_m),
                    direction=settings.direction,
                    visibility=0.0,
                    visibility_centroid=0.0,
                    visibility_paper=0.0 if (settings.report_paper or settings.method == "paper") else None,
                    center_paper_m=(float(c[0]), float(c[1])) if (settings.report_paper or settings.method == "paper") else None,
                    mean_slant_range_m=float("nan"),
                    aim_m=(float(c[0]), float(c[1])),
                    n_targets=0,
                    evaluations=0,
                )
            )
            continue
        tgt = _check_targets(pos[free])
        jobs.append((len(circles), g.id, tgt, _draw(tgt, fa, r, keepout, settings, rng)))
        circles.append(None)

    def optimise(job: tuple[int, int, np.ndarray, _Draws]) -> tuple[int, LoiterCircle]:
        k, gid, tgt, draws = job
        return k, _optimise(tgt, draws, los=los, airframe=airframe, camera=camera, flight_area=fa, settings=settings,
                            group=gid, keepout=keepout)

    if threads > 1 and len(jobs) > 1:
        with ThreadPoolExecutor(max_workers=min(threads, len(jobs)), thread_name_prefix="loiter") as pool:
            done = list(pool.map(optimise, jobs))
    else:
        done = [optimise(job) for job in jobs]
    for k, circle in done:
        circles[k] = circle
        if tall:
            hit = np.flatnonzero(keepout.hits(np.array(circle.center_m))[0])
            if len(hit):
                names = ", ".join(keepout.names[i] for i in hit)
                warnings.append(
                    f"group {circle.group}: the circle passes over building(s) reaching the flight altitude "
                    f"({airframe.altitude_m:g} m), which the aircraft would hit: {names}"
                )
    overlaps: list[CircleOverlap] = []
    for i in range(len(circles)):
        for j in range(i + 1, len(circles)):
            a, b = circles[i], circles[j]
            dist = float(np.hypot(a.center_m[0] - b.center_m[0], a.center_m[1] - b.center_m[1]))
            if dist < a.radius_m + b.radius_m:
                lo, hi = sorted((a.group, b.group))
                overlaps.append(CircleOverlap(groups=(lo, hi), distance_m=dist))
    return LoiterPlan(circles=tuple(circles), overlaps=tuple(overlaps), warnings=tuple(warnings))
