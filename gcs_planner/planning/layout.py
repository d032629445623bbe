"""Fleet layouts: one loiter circle per group, or one shared stand-off circle.

The paper gives every group its own circle (:func:`.loiter.plan_circles`)
and judges each circle by what its own UAV sees of its own group.  The
metric of the mission is different: the fraction of *all* targets that *some*
UAV sees.  This module scores a whole fleet layout by that number and offers
a second layout beside the paper's:

``groups``
    The per-group circles, one vehicle each (the paper's structure).
``shared``
    One circle for the whole fleet, all vehicles on it, spaced evenly round it
    (the assignment's loiter phases, :mod:`.assign`).  Its centre and radius
    (at least the minimum turn radius) are chosen for the fleet's joint
    visibility, so it is usually a stand-off ring round the targets: every
    target is watched from several sides at once, and a target hiding behind
    a building from one UAV is in the open for another.

The fleet objective
-------------------
With ``K`` phase samples, ``a`` vehicles, targets ``j`` on the ground and the
camera model of :func:`~.camera.camera_visible` (each camera aimed at
its circle's aim point):

* ``shared``: the vehicles are at phases ``k, k + K/a, ...`` of one circle
  together, so ``F = mean_k mean_j [some vehicle sees j at phase k]``, exact
  for evenly spaced vehicles;
* ``groups``: the vehicles' phases on different circles are unrelated, so
  each circle ``c`` sees target ``j`` with probability ``p_cj`` (the fraction
  of its points that see it) independently, and
  ``F = mean_j [1 - prod_c (1 - p_cj)]``.

``LoiterSettings.layout``: ``auto`` (the default) flies the layout of higher
``F``; ``groups`` or ``shared`` force one.  Re-plans keep the previous shared
circle while its ``F`` on the new tracks is within ``shared_hysteresis`` of the
best candidate's: moving a phase-spaced fleet to a new circle costs more than
a small gain in ``F`` (measured in the Monte Carlo: README, Figure 8).

The shared circle's search: a grid of centres about the targets' centroid
(steps of ``shared_center_step_m``) by radii from the minimum turn radius to
``shared_radius_max_m`` (steps of ``shared_radius_step_m``), scored in one
line-of-sight batch on a cheaper ``F`` (a third of the phases, at most 48 of
the targets); the best four on the full ``F``; then a pattern search on
(east, north, radius) with halving steps on half the phases and at most 96
targets, its end point kept if its full ``F`` is higher.  Circles passing over buildings that reach the flight altitude
are not candidates.

Ground cover (``shared_ground_weight``, issue 16): evasive targets hide where
no aircraft has a line of sight, so the fewer such places a circle leaves, the
fewer targets can hide.  With a weight ``w > 0`` and ground points (the
area's free ground on a grid, :func:`~.city.search_grid`), the search
maximises ``(1 - w) F + w G``, ``G`` the mean over phases of the fraction of
the ground points in some vehicle's line of sight within the camera's range
(any direction below the horizon: the cameras turn); the circle's
``visibility`` is still its ``F``.
"""

from __future__ import annotations

__all__ = [
    "NO_TARGETS_GROUP", "SHARED_GROUP", "FleetLayout", "circle_name", "group_label", "choose_layout", "ground_cover",
    "groups_visibility", "shared_circle", "shared_visibility",
]

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..model import NO_TARGETS_GROUP, SHARED_GROUP, Airframe, Area, Building, Camera, FleetLayout, LoiterCircle, circle_name, group_label
from ..settings import LoiterSettings
from .camera import boresight_towards, camera_visible
from .line_of_sight import LineOfSight
from .loiter import Keepout, check_xy, circle_points, clamp_to_area, mean_slant_range

_POLLS = 12  # pattern-search polls on the shared circle
_SCREEN_TARGETS = 48  # targets (evenly spread over the list) when screening the grid
_SEARCH_TARGETS = 96  # targets in the pattern search
_FINALISTS = 4  # screened candidates scored on the full F
_GROUND_POINTS = 96  # ground points of the cover term G (half of them when screening and in the pattern search)


def _ground(targets_m: np.ndarray) -> np.ndarray:
    t = check_xy("targets_m", np.asarray(targets_m, dtype=float).reshape(-1, 2))
    if len(t) == 0:
        raise InputError("a fleet layout needs at least one target")
    return np.column_stack([t, np.zeros(len(t))])


def _seen(
    points: np.ndarray, aims: np.ndarray, targets: np.ndarray, los: LineOfSight, camera: Camera
) -> np.ndarray:
    """(p, m) bool: camera at each point (aimed at its aim on the ground) sees each target."""
    bore = boresight_towards(points, np.column_stack([aims, np.zeros(len(aims))]))
    return camera_visible(los, points, bore, targets, camera)


def _phases(samples: int, vehicles: int) -> int:
    """Phase samples: a multiple of the number of vehicles, at least ``samples``."""
    return vehicles * max(1, -(-samples // vehicles))


def _union_seen(
    centers: np.ndarray, radii: np.ndarray, tgt: np.ndarray, n_vehicles: int, *, los: LineOfSight, altitude_m: float,
    camera: Camera, samples: int, aim: np.ndarray | None,
) -> np.ndarray:
    """(c, K, m) bool: some of ``n_vehicles`` evenly spaced on each circle sees each ground point at each phase
    (cameras aimed at ``aim``; None: looking straight down)."""
    k = _phases(samples, n_vehicles)
    ang = 2.0 * np.pi * np.arange(k) / k
    pts = np.empty((len(centers), k, 3))
    pts[..., 0] = centers[:, :1] + radii[:, None] * np.cos(ang)
    pts[..., 1] = centers[:, 1:] + radii[:, None] * np.sin(ang)
    pts[..., 2] = altitude_m
    flat = pts.reshape(-1, 3)
    if aim is None:
        seen = camera_visible(los, flat, None, tgt, camera)
    else:
        seen = _seen(flat, np.broadcast_to(aim, (len(flat), 2)), tgt, los, camera)
    seen = seen.reshape(len(centers), k, len(tgt))
    union = seen.copy()
    for i in range(1, n_vehicles):
        union |= np.roll(seen, i * k // n_vehicles, axis=1)
    return union


def ground_cover(
    centers_m: np.ndarray,
    radii_m: np.ndarray,
    ground_m: np.ndarray,
    n_vehicles: int,
    *,
    los: LineOfSight,
    altitude_m: float,
    range_m: float,
    samples: int = 36,
) -> np.ndarray:
    """``G`` of shared circles: the mean over phases of the ground points some vehicle has a line of sight to.

    Parameters
    ----------
    centers_m : (c, 2) float, ENU m
    radii_m : (c,) float, m
    ground_m : (p, 2) float, ENU m
        Points on the ground (z = 0); p >= 1.
    n_vehicles : int
    los : LineOfSight
    altitude_m : float, m
    range_m : float, m
        Farthest slant range that counts (the camera's).
    samples : int
        Phase samples (rounded up to a multiple of ``n_vehicles``).

    Returns
    -------
    (c,) float
        In [0, 1].
    """
    if n_vehicles < 1:
        raise InputError(f"a shared circle needs at least one vehicle, got {n_vehicles}")
    pts = _ground(ground_m)
    centers = np.asarray(centers_m, dtype=float).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii_m, dtype=float), (len(centers),))
    below = Camera(fov_deg=180.0, range_max_m=float(range_m))  # any direction below the horizon
    return _union_seen(centers, radii, pts, n_vehicles, los=los, altitude_m=altitude_m, camera=below, samples=samples,
                       aim=None).mean(axis=(1, 2))


def shared_visibility(
    centers_m: np.ndarray,
    radii_m: np.ndarray,
    targets_m: np.ndarray,
    n_vehicles: int,
    *,
    los: LineOfSight,
    altitude_m: float,
    camera: Camera,
    samples: int = 36,
    aim_m: Sequence[float] | None = None,
) -> np.ndarray:
    """``F`` of shared circles flown by ``n_vehicles`` evenly spaced vehicles.

    Parameters
    ----------
    centers_m : (c, 2) float, ENU m
    radii_m : (c,) float, m
    targets_m : (m, 2) float, ENU m
        On the ground (z = 0); m >= 1.
    n_vehicles : int
        At least 1.
    los : LineOfSight
    altitude_m : float, m
    camera : Camera
    samples : int
        Phase samples K (rounded up to a multiple of ``n_vehicles``).
    aim_m : (2,) float, optional, ENU m
        Where every camera is aimed; default the targets' centroid.

    Returns
    -------
    (c,) float
        Mean over phases and targets of "some vehicle sees the target", in [0, 1].
    """
    if n_vehicles < 1:
        raise InputError(f"a shared circle needs at least one vehicle, got {n_vehicles}")
    tgt = _ground(targets_m)
    centers = np.asarray(centers_m, dtype=float).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii_m, dtype=float), (len(centers),))
    aim = tgt[:, :2].mean(axis=0) if aim_m is None else np.asarray(aim_m, dtype=float).reshape(2)
    return _union_seen(centers, radii, tgt, n_vehicles, los=los, altitude_m=altitude_m, camera=camera, samples=samples,
                       aim=aim).mean(axis=(1, 2))


def groups_visibility(
    circles: Sequence[LoiterCircle],
    targets_m: np.ndarray,
    *,
    los: LineOfSight,
    camera: Camera,
    samples: int = 36,
) -> float:
    """``F`` of separate circles, one vehicle each, with unrelated phases.

    Parameters
    ----------
    circles : sequence of LoiterCircle
        Each camera is aimed at its circle's ``aim_m``.
    targets_m : (m, 2) float, ENU m
    los : LineOfSight
    camera : Camera
    samples : int
        Points per circle.

    Returns
    -------
    float
        ``mean_j [1 - prod_c (1 - p_cj)]`` in [0, 1] (0 with no circles).
    """
    tgt = _ground(targets_m)
    if not circles:
        return 0.0
    miss = np.ones(len(tgt))
    for c in circles:
        pts = circle_points(np.array([c.center_m]), c.radius_m, c.altitude_m, samples)[0]
        p = _seen(pts, np.broadcast_to(np.asarray(c.aim_m, float), (len(pts), 2)), tgt, los, camera).mean(axis=0)
        miss *= 1.0 - p
    return float(np.mean(1.0 - miss))


def shared_circle(
    targets_m: np.ndarray,
    n_vehicles: int,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    flight_area: Area,
    settings: LoiterSettings = LoiterSettings(),
    obstacles: Sequence[Building] = (),
    ground_m: np.ndarray | None = None,
) -> LoiterCircle:
    """The shared circle of best ``F`` (grid, then pattern search; module docstring).

    Parameters
    ----------
    targets_m : (m, 2) float, ENU m
        Targets on free ground; m >= 1.
    n_vehicles : int
    los : LineOfSight
    airframe : Airframe
        ``turn_radius_min_m`` is the smallest radius, ``altitude_m`` the altitude.
    camera : Camera
    flight_area : Area
        Where the centre may lie.
    settings : LoiterSettings
        ``shared_*`` keys and ``direction``.
    obstacles : sequence of Building
        Buildings the circle must not pass over (those reaching the flight altitude).
    ground_m : (p, 2) float, ENU m, optional
        Ground points for the cover term ``G`` (``settings.shared_ground_weight``;
        at most 96 of them, evenly spread over the list, are used).

    Returns
    -------
    LoiterCircle
        Group :data:`SHARED_GROUP`; ``visibility`` is ``F``; ``visibility_centroid``
        is ``F`` of the minimum-radius circle on the targets' centroid.
    """
    tgt = _ground(targets_m)
    xy = tgt[:, :2]
    aim = xy.mean(axis=0)
    r_min = float(airframe.turn_radius_min_m)
    r_max = max(r_min, float(settings.shared_radius_max_m))
    step = float(settings.shared_center_step_m)
    evaluations = 0
    keepouts: dict[float, Keepout] = {}

    def clamp(c: np.ndarray) -> np.ndarray:
        return clamp_to_area(c, flight_area)

    def feasible(c: np.ndarray, r: np.ndarray) -> np.ndarray:
        if not obstacles:
            return np.ones(len(c), bool)
        ok = np.ones(len(c), bool)
        for rad in np.unique(r):
            ko = keepouts.setdefault(float(rad), Keepout(obstacles, float(rad)))
            sel = r == rad
            ok[sel] = ko.ok(c[sel])
        return ok

    w = float(settings.shared_ground_weight)
    ground = np.zeros((0, 2)) if ground_m is None or w == 0.0 else np.asarray(ground_m, dtype=float).reshape(-1, 2)
    if len(ground) > _GROUND_POINTS:
        ground = ground[np.linspace(0, len(ground) - 1, _GROUND_POINTS).round().astype(np.int64)]
    if len(ground) == 0:
        w = 0.0

    def visibility(c: np.ndarray, r: np.ndarray, *, phases: int = settings.shared_samples, sub: np.ndarray | None = None) -> np.ndarray:
        pts = xy if sub is None else xy[sub]
        return shared_visibility(c, r, pts, n_vehicles, los=los, altitude_m=airframe.altitude_m, camera=camera,
                                 samples=phases, aim_m=aim)

    def score(c: np.ndarray, r: np.ndarray, *, phases: int = settings.shared_samples, sub: np.ndarray | None = None) -> np.ndarray:
        """The search's objective: ``F``, or ``(1 - w) F + w G`` with the ground cover."""
        nonlocal evaluations
        evaluations += len(c)
        f = visibility(c, r, phases=phases, sub=sub)
        if w == 0.0:
            return f
        g = ground_cover(c, r, ground if sub is None else ground[::2], n_vehicles, los=los, altitude_m=airframe.altitude_m,
                         range_m=camera.range_max_m, samples=phases)
        return (1.0 - w) * f + w * g

    m = len(xy)
    screen = None if m <= _SCREEN_TARGETS else np.linspace(0, m - 1, _SCREEN_TARGETS).round().astype(np.int64)
    medium = None if m <= _SEARCH_TARGETS else np.linspace(0, m - 1, _SEARCH_TARGETS).round().astype(np.int64)
    phases_screen = max(n_vehicles, settings.shared_samples // 3)
    phases_search = max(n_vehicles, settings.shared_samples // 2)

    offsets = step * np.array([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=float)
    centers = clamp(np.vstack([aim + offsets, [flight_area.center_m]]))
    radii = np.arange(r_min, r_max + 1e-9, float(settings.shared_radius_step_m))
    cand_c = np.repeat(centers, len(radii), axis=0)
    cand_r = np.tile(radii, len(centers))
    ok = feasible(cand_c, cand_r)
    v_centroid = float(score(clamp(aim[None, :]), np.array([r_min]))[0])
    if not ok.any():  # every ring meets a tall building: take the grid's best anyway
        ok[:] = True
    cand_c, cand_r = cand_c[ok], cand_r[ok]
    # screen the grid cheaply, score the finalists on the full F
    sv = score(cand_c, cand_r, phases=phases_screen, sub=screen)
    top = np.argsort(-sv, kind="stable")[:_FINALISTS]
    fv = score(cand_c[top], cand_r[top])
    i = int(top[int(np.argmax(fv))])
    best_c, best_r, best_v = cand_c[i], float(cand_r[i]), float(fv.max())

    # pattern search on (east, north, radius) on a cheaper F, its end point scored on the full F
    moves = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    d_xy, d_r = step / 2.0, float(settings.shared_radius_step_m) / 2.0
    c_s, r_s = best_c, best_r
    v_s = float(score(c_s[None, :], np.array([r_s]), phases=phases_search, sub=medium)[0])
    for _ in range(_POLLS):
        if d_xy < settings.local_tolerance_m and d_r < settings.local_tolerance_m:
            break
        c = clamp(c_s[None, :] + moves[:, :2] * d_xy)
        r = np.clip(r_s + moves[:, 2] * d_r, r_min, r_max)
        keep = feasible(c, r) & ((np.abs(c - c_s).sum(axis=1) > 1e-9) | (np.abs(r - r_s) > 1e-9))
        if keep.any():
            vv = score(c[keep], r[keep], phases=phases_search, sub=medium)
            j = int(np.argmax(vv))
            if vv[j] > v_s + 1e-12:
                c_s, r_s, v_s = c[keep][j], float(r[keep][j]), float(vv[j])
                continue
        d_xy, d_r = d_xy / 2.0, d_r / 2.0
    if np.abs(c_s - best_c).sum() > 1e-9 or abs(r_s - best_r) > 1e-9:
        v_end = float(score(c_s[None, :], np.array([r_s]))[0])
        if v_end > best_v:
            best_c, best_r, best_v = c_s, r_s, v_end

    # the grid's start, the centroid's circle, when the screening dropped it and nothing found beats it
    c0 = clamp(aim[None, :])
    if v_centroid > best_v and bool(feasible(c0, np.array([r_min]))[0]):
        best_c, best_r, best_v = c0[0], float(r_min), v_centroid

    if w > 0.0:  # the circle reports its F, the visibility of the targets, whatever the search maximised
        best_v = float(visibility(best_c[None, :], np.array([best_r]))[0])
        v_centroid = float(visibility(clamp(aim[None, :]), np.array([r_min]))[0])
    # over the circle's points (where the vehicles are), as for a group's circle; not each target's closest approach
    slant = mean_slant_range(best_c, best_r, airframe.altitude_m, xy, samples=settings.samples)
    return LoiterCircle(
        group=SHARED_GROUP,
        center_m=(float(best_c[0]), float(best_c[1])),
        radius_m=best_r,
        altitude_m=float(airframe.altitude_m),
        direction=settings.direction,
        visibility=best_v,
        visibility_centroid=v_centroid,
        visibility_paper=None,
        center_paper_m=None,
        mean_slant_range_m=slant,
        aim_m=(float(aim[0]), float(aim[1])),
        n_targets=len(xy),
        evaluations=evaluations,
    )


def choose_layout(
    group_circles: Sequence[LoiterCircle],
    targets_m: np.ndarray,
    n_vehicles: int,
    *,
    los: LineOfSight,
    airframe: Airframe,
    camera: Camera,
    flight_area: Area,
    settings: LoiterSettings = LoiterSettings(),
    obstacles: Sequence[Building] = (),
    previous_shared: LoiterCircle | None = None,
    ground_m: np.ndarray | None = None,
) -> FleetLayout:
    """The fleet's layout: the per-group circles or one shared circle.

    Parameters
    ----------
    group_circles : sequence of LoiterCircle
        From :func:`.loiter.plan_circles`.
    targets_m : (m, 2) float, ENU m
        Every planned target on free ground (may be empty: the groups are kept).
    n_vehicles : int
        Vehicles that will fly the layout.
    los, airframe, camera, flight_area, obstacles
        As for :func:`shared_circle`.
    settings : LoiterSettings
        ``layout``, ``shared_*``.
    previous_shared : LoiterCircle, optional
        The shared circle of the previous plan, kept while within
        ``shared_hysteresis`` of the best.
    ground_m : (p, 2) float, ENU m, optional
        Ground points of the shared circle's cover term (:func:`shared_circle`).

    Returns
    -------
    FleetLayout
    """
    groups = tuple(group_circles)
    xy = np.asarray(targets_m, dtype=float).reshape(-1, 2)
    if settings.layout == "groups" or n_vehicles < 1 or len(xy) == 0 or not groups:
        return FleetLayout(kind="groups", circles=groups, visibility_groups=None, visibility_shared=None)
    shared = shared_circle(xy, n_vehicles, los=los, airframe=airframe, camera=camera, flight_area=flight_area,
                           settings=settings, obstacles=obstacles, ground_m=ground_m)
    f_groups = None
    if settings.layout == "auto":
        f_groups = groups_visibility(groups[:n_vehicles], xy, los=los, camera=camera, samples=settings.shared_samples)
    best = max(shared.visibility, f_groups if f_groups is not None else -1.0)
    if previous_shared is not None and previous_shared.radius_m >= airframe.turn_radius_min_m:
        v_prev = float(shared_visibility(np.array([previous_shared.center_m]), np.array([previous_shared.radius_m]), xy,
                                         n_vehicles, los=los, altitude_m=airframe.altitude_m, camera=camera,
                                         samples=settings.shared_samples, aim_m=shared.aim_m)[0])
        if v_prev >= best - settings.shared_hysteresis:
            kept = replace(previous_shared, visibility=v_prev, aim_m=shared.aim_m, n_targets=shared.n_targets,
                           direction=settings.direction, altitude_m=float(airframe.altitude_m),
                           mean_slant_range_m=mean_slant_range(previous_shared.center_m, previous_shared.radius_m,
                                                               airframe.altitude_m, xy, samples=settings.samples))
            return FleetLayout(kind="shared", circles=(kept,), visibility_groups=f_groups, visibility_shared=v_prev,
                               kept=True)
    if f_groups is not None and f_groups >= shared.visibility:
        return FleetLayout(kind="groups", circles=groups, visibility_groups=f_groups, visibility_shared=shared.visibility)
    return FleetLayout(kind="shared", circles=(shared,), visibility_groups=f_groups, visibility_shared=shared.visibility)
