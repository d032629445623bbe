"""The gimballed-camera model and its pointing.

A target is visible from a UAV when the line of sight is not blocked
(:mod:`.line_of_sight`), the slant range is at most ``camera.range_max_m`` and
the angle between the boresight and the line of sight is at most
``camera.fov_deg / 2`` (:func:`camera_visible`).  Boresight policies:
:func:`boresight_towards` (aimed at the assigned group's centroid on the
ground) and :func:`boresight_max_coverage` (the cone placed to hold as many
targets as it can); :func:`point_cameras` applies the ``camera.boresight``
policy to what the ground station knows, and :func:`judge_visible` is the one
judge of which ground targets some camera sees (the demo, the Monte Carlo and
its recomputation from the exports).

Pure: arrays and dataclasses in, arrays out.
"""

from __future__ import annotations

__all__ = [
    "LosFn",
    "boresight_max_coverage",
    "boresight_towards",
    "camera_visible",
    "cone_and_range",
    "ground_aim",
    "in_camera_cone",
    "judge_visible",
    "point_cameras",
]

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import InputError
from ..model import Area, Camera
from .line_of_sight import LineOfSight

LosFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Line of sight as a function: ``blocked(origins (M, 3), targets (M, 3)) -> (M,) bool``."""

_DOWN = np.array([0.0, 0.0, -1.0])


def _check_points(name: str, arr: np.ndarray) -> np.ndarray:
    a = np.asarray(arr, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must be (rows, 3) ENU metres, got shape {a.shape}")
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise InputError(f"{name} has non-finite (NaN or infinite) coordinates in rows {bad[:5].tolist()}")
    return a



def _unit_boresights(boresight: np.ndarray, uav: np.ndarray) -> np.ndarray:
    """``boresight`` checked against ``uav``'s (a, 3) shape and normalised; InputError for a zero vector."""
    bore = _check_points("boresight", boresight)
    if bore.shape != uav.shape:
        raise InputError(f"boresight {bore.shape} must match uav_xyz {uav.shape}")
    norm = np.linalg.norm(bore, axis=1)
    if (norm == 0).any():
        raise InputError("a boresight vector has zero length")
    return bore / norm[:, None]

def camera_visible(
    los: LineOfSight | LosFn,
    uav_xyz: np.ndarray,
    boresight: np.ndarray | None,
    targets_xyz: np.ndarray,
    camera: Camera,
) -> np.ndarray:
    """Which targets each UAV's camera sees.

    Visible = line of sight not blocked, slant range <= ``camera.range_max_m``
    and angle(boresight, line of sight) <= ``camera.fov_deg / 2``.  Only the
    pairs that pass the two camera tests (:func:`in_camera_cone`) are sent to
    the line-of-sight engine.

    Parameters
    ----------
    los : LineOfSight or callable
        A :class:`LineOfSight` gets the pairs in one batch
        (:meth:`LineOfSight.blocked_pairs`); any other ``blocked(origins (M, 3),
        targets (M, 3)) -> (M,) bool`` (such as ``LineOfSight.blocked``, which
        the SITL world uses) gets them as a list of segments.  The two give the
        same answer but for float32 rounding of grazing rays under embree.
    uav_xyz : (a, 3) float, ENU m
    boresight : (a, 3) float or None
        Unit vectors (they are normalised again here).  None: every camera
        points straight down (the SITL world's nadir camera, see
        :func:`in_camera_cone`).
    targets_xyz : (n, 3) float, ENU m
    camera : Camera

    Returns
    -------
    (a, n) bool

    Raises
    ------
    InputError
        Wrong shapes, non-finite values or a zero boresight.
    """
    uav = _check_points("uav_xyz", uav_xyz)
    tgt = _check_points("targets_xyz", targets_xyz)
    bore = None if boresight is None else _unit_boresights(boresight, uav)
    ok = in_camera_cone(uav, bore, tgt, camera)
    if ok.any():
        if isinstance(los, LineOfSight):
            ok &= ~los.blocked_pairs(uav, tgt, mask=ok)
        else:
            ua, tn = np.nonzero(ok)
            ok[ua, tn] = ~los(uav[ua], tgt[tn])
    return ok


def in_camera_cone(
    uav_xyz: np.ndarray, boresight: np.ndarray | None, targets_xyz: np.ndarray, camera: Camera
) -> np.ndarray:
    """The camera half of :func:`camera_visible`: range and cone, no line of sight.

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    boresight : (a, 3) float or None
        Unit vectors.  None: straight down, the SITL world's nadir camera; its
        arithmetic is its own (``numpy.linalg.norm`` for the range, the
        cone's edge without the 1e-9 slack) so that seeded SITL and Monte Carlo
        runs replay bit for bit.  The two differ only on a cone's edge within
        1e-9 relative.
    targets_xyz : (n, 3) float, ENU m
    camera : Camera

    Returns
    -------
    (a, n) bool
        Slant range <= ``range_max_m`` and angle(boresight, line of sight) <= ``fov_deg / 2``.
    """
    rel = targets_xyz[None, :, :] - uav_xyz[:, None, :]  # (a, n, 3): UAV -> target
    cos_half = np.cos(np.radians(0.5 * camera.fov_deg))
    if boresight is None:
        rng = np.linalg.norm(rel, axis=2)
        return (rng <= camera.range_max_m) & (-rel[:, :, 2] >= rng * cos_half)
    return cone_and_range(uav_xyz, boresight, targets_xyz, camera)[0]


def cone_and_range(
    uav_xyz: np.ndarray, boresight: np.ndarray, targets_xyz: np.ndarray, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`in_camera_cone` with a boresight, and the slant ranges it measured on the way.

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    boresight : (a, 3) float
        Unit vectors.
    targets_xyz : (n, 3) float, ENU m
    camera : Camera

    Returns
    -------
    in_cone : (a, n) bool
    range_m : (a, n) float, m
        ``|target - uav|`` of every pair (the loiter objective's slant range).
    """
    rel = targets_xyz[None, :, :] - uav_xyz[:, None, :]  # (a, n, 3): UAV -> target
    cos_half = np.cos(np.radians(0.5 * camera.fov_deg))
    rng = np.sqrt(np.einsum("ank,ank->an", rel, rel))
    along = np.einsum("ank,ak->an", rel, boresight)
    return (rng <= camera.range_max_m) & (along >= rng * cos_half - 1e-9 * np.maximum(rng, 1.0)), rng


def judge_visible(
    los: LineOfSight, uav_xyz: np.ndarray, boresight: np.ndarray, targets_xy: np.ndarray, camera: Camera
) -> np.ndarray:
    """Which ground targets some UAV's camera sees: the one visibility judge.

    The demo's visible fraction, the Monte Carlo's metric and its recomputation
    from a map's exports (:func:`gcs_planner.sim.export.recompute_map`) all
    judge with this.

    Parameters
    ----------
    los : LineOfSight
    uav_xyz : (a, 3) float, ENU m
        Any float dtype (the Monte Carlo passes its exported float32 values).
    boresight : (a, 3) float
        Unit vectors.
    targets_xy : (n, 2) float, ENU m
        On the ground (z = 0).
    camera : Camera

    Returns
    -------
    (n,) bool
        Seen by at least one UAV's camera (:func:`camera_visible`).
    """
    xy = np.asarray(targets_xy, dtype=np.float64)
    uav = np.asarray(uav_xyz, dtype=np.float64)
    if len(xy) == 0 or len(uav) == 0:
        return np.zeros(len(xy), bool)
    tgt = np.column_stack([xy, np.zeros(len(xy))])
    return camera_visible(los, uav, np.asarray(boresight, dtype=np.float64), tgt, camera).any(axis=0)


def point_cameras(
    uav_xyz: np.ndarray,
    camera: Camera,
    *,
    los: LineOfSight,
    area: Area,
    picture_xy: np.ndarray,
    aims_xy: np.ndarray,
    groups_xy: Sequence[np.ndarray] | None = None,
    search_xy: np.ndarray | None = None,
) -> np.ndarray:
    """Boresights by the ``camera.boresight`` policy, from what the ground station knows.

    ``max_coverage`` with some picture point inside the area: the cameras are
    aimed jointly at the picture's points inside the area
    (:func:`boresight_max_coverage` with ``joint=True``).  Otherwise, per UAV:
    without a task (``aims_xy`` NaN) straight down; with its group's points in
    the picture (``groups_xy[i]`` not empty) at their centroid on the ground
    (``centroid``) or at as many of them as the cone holds (``max_coverage``);
    else at its aim point on the ground.

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    camera : Camera
    los : LineOfSight
        Targets hidden by buildings do not count for ``max_coverage``.
    area : Area
    picture_xy : (k, 2) float, ENU m
        The targets the ground station knows now (tracks or the last scan).
    aims_xy : (a, 2) float, ENU m
        Each UAV's aim point, usually the plan's centroid of its assigned
        group; NaN for a UAV without a task.
    groups_xy : sequence of a (k_i, 2) float arrays, optional
        The picture's points of each UAV's group; None: aim at ``aims_xy``.
    search_xy : (p, 2) float, ENU m, optional
        The search points of the joint ``max_coverage`` aim, each counting
        ``camera.search_weight`` of a target (``PlanningContext.search_xy``).

    Returns
    -------
    (a, 3) float
        Unit vectors.
    """
    uav = np.asarray(uav_xyz, dtype=float)
    picture = np.asarray(picture_xy, dtype=float).reshape(-1, 2)
    out = np.tile(_DOWN, (len(uav), 1))
    policy = camera.boresight
    if policy == "max_coverage":
        inside = area.contains(picture)
        if inside.any():
            xyz = np.column_stack([picture[inside], np.zeros(int(inside.sum()))])
            search = None if search_xy is None else np.asarray(search_xy, dtype=float).reshape(-1, 2)
            if search is not None and len(search):
                search = np.column_stack([search, np.zeros(len(search))])
            return boresight_max_coverage(uav, xyz, camera, los=los, joint=True, search_xyz=search,
                                          search_weight=camera.search_weight)
    for i, aim in enumerate(np.asarray(aims_xy, dtype=float).reshape(-1, 2)):
        if np.isnan(aim).any():
            continue
        mine = groups_xy[i] if groups_xy is not None else np.zeros((0, 2))
        if len(mine) == 0:
            out[i] = boresight_towards(uav[i : i + 1], np.array([aim[0], aim[1], 0.0]))[0]
            continue
        xyz = np.column_stack([mine, np.zeros(len(mine))])
        if policy == "max_coverage":
            out[i] = boresight_max_coverage(uav[i : i + 1], xyz, camera, los=los)[0]
        else:
            out[i] = boresight_towards(uav[i : i + 1], xyz.mean(axis=0))[0]
    return out


def boresight_towards(uav_xyz: np.ndarray, aim_xyz: np.ndarray) -> np.ndarray:
    """Unit boresights from each UAV towards an aim point (the default policy).

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    aim_xyz : (3,) or (a, 3) float, ENU m
        Usually the assigned group's centroid on the ground (z = 0).

    Returns
    -------
    (a, 3) float
        Straight down ``(0, 0, -1)`` where a UAV sits on its aim point.
    """
    uav = _check_points("uav_xyz", uav_xyz)
    aim = np.broadcast_to(np.asarray(aim_xyz, dtype=float), uav.shape)
    if not np.isfinite(aim).all():
        raise InputError("aim_xyz has non-finite (NaN or infinite) coordinates")
    v = aim - uav
    n = np.linalg.norm(v, axis=1)
    out = np.tile([0.0, 0.0, -1.0], (len(uav), 1))
    good = n > 0
    out[good] = v[good] / n[good, None]
    return out


def boresight_max_coverage(
    uav_xyz: np.ndarray,
    targets_xyz: np.ndarray,
    camera: Camera,
    *,
    los: LineOfSight | None = None,
    refine_iterations: int = 2,
    joint: bool = False,
    search_xyz: np.ndarray | None = None,
    search_weight: float = 0.0,
) -> np.ndarray:
    """Boresights that put as many targets as possible inside each camera cone.

    Candidate axes per UAV: towards the targets' centroid and towards each
    target.  The candidate holding most targets (within range and, when
    ``los`` is given, with a clear line of sight) wins, ties going to the
    earliest candidate (the centroid first).  The winner is then re-aimed at the
    mean direction of the targets it holds, ``refine_iterations`` times, kept
    only while the count does not drop.

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    targets_xyz : (n, 3) float, ENU m
    camera : Camera
    los : LineOfSight, optional
        When given, targets hidden by buildings are not counted (one batch of
        a * n segments).
    refine_iterations : int
    joint : bool
        Aim the cameras together, to hold as many targets as possible in the
        union of the cones: the UAVs are aimed one after another, each
        counting only the targets no earlier UAV holds (or, when their union
        is larger, the independent aims are kept), then each is re-aimed once
        given all the others (kept when the union does not shrink).  The union
        is never smaller than with independent aims.  Without it every UAV is
        aimed on its own.
    search_xyz : (p, 3) float, ENU m, optional
        Search points: ground where a target nobody tracks may be (the
        area's free ground on a grid).  Each held counts ``search_weight``
        of a target; they are not candidate axes of their own, so they only
        decide between aims that hold about as many of the targets.
    search_weight : float

    Returns
    -------
    (a, 3) float
        Unit vectors; towards the centroid when no target can be held.
    """
    uav = _check_points("uav_xyz", uav_xyz)
    tgt = _check_points("targets_xyz", targets_xyz)
    if len(tgt) == 0:
        raise InputError("boresight_max_coverage needs at least one target")
    n = len(tgt)
    weight = np.ones(n)
    points = tgt
    if search_xyz is not None and search_weight > 0.0:
        extra = _check_points("search_xyz", search_xyz)
        points = np.concatenate([tgt, extra])
        weight = np.concatenate([weight, np.full(len(extra), float(search_weight))])
    rel = points[None, :, :] - uav[:, None, :]  # (a, m, 3): the targets, then the search points
    dist = np.linalg.norm(rel, axis=2)
    unit = np.divide(rel, dist[..., None], out=np.zeros_like(rel), where=dist[..., None] > 0)
    usable = dist <= camera.range_max_m
    if los is not None:
        ua, tn = np.nonzero(usable)
        if len(ua):
            usable[ua, tn] = ~los.blocked(uav[ua], points[tn])
    cos_half = np.cos(np.radians(0.5 * camera.fov_deg)) - 1e-12
    centroid_dir = boresight_towards(uav, tgt.mean(axis=0))
    w = float(weight[n]) if len(weight) > n else 1.0
    aims = [_aim_one(centroid_dir[i], unit[i], usable[i], cos_half, refine_iterations, n, w, camera.aim_candidates)
            for i in range(len(uav))]
    best = np.array(aims, dtype=float).reshape(-1, 3)
    if joint and len(uav) > 1:
        return _joint_coverage(centroid_dir, unit, usable, cos_half, refine_iterations, start=best, weight=weight, n=n,
                               w=w, cap=camera.aim_candidates)
    return best


_SCREEN_POINTS = 2048  # above this many usable points, the candidate axes are screened on this many of them
_SCREEN_FINALISTS = 8  # and the best few of the screen counted on all of them


def _aim_one(
    centroid_dir: np.ndarray, u: np.ndarray, ok: np.ndarray, cos_half: float, refine_iterations: int,
    n: int, w: float, cap: int,
) -> np.ndarray:
    """One UAV's axis holding the most weight of the ``ok`` points (the search of :func:`boresight_max_coverage`).

    ``centroid_dir`` (3,), ``u`` (m, 3) unit directions to the points, ``ok`` (m,) bool; the first ``n``
    points are the targets (weight 1), whose directions are the candidate axes (with more than ``cap``
    targets, ``cap`` of the ``ok`` ones, evenly spread through them), the others search points of weight
    ``w``.  Up to ``_SCREEN_POINTS`` usable points, every candidate is counted on every point; beyond, on
    an even subset first, and the best ``_SCREEN_FINALISTS`` on all the usable points (issue 17: the work
    is then candidates x 2,048 + finalists x points, not targets x points).
    """
    rows = np.arange(n)
    if n > cap:
        rows = np.flatnonzero(ok[:n])
        if len(rows) > cap:
            rows = rows[np.unique(np.linspace(0, len(rows) - 1, cap).round().astype(np.int64))]
    cands = np.concatenate([centroid_dir[None, :], u[rows]], axis=0)
    zero = np.linalg.norm(cands, axis=1) == 0
    cands[zero] = [0.0, 0.0, -1.0]
    if int(np.count_nonzero(ok)) <= _SCREEN_POINTS:
        # the exhaustive search, in the arithmetic of the seeded runs before issue 17 (bit for bit)
        weight = np.where(np.arange(len(u)) < n, 1.0, w)
        held = (cands @ u.T >= cos_half) & ok[None, :]
        counts = held @ weight
        pick = int(counts.argmax())
        axis, count = cands[pick], float(counts[pick])
        for _ in range(refine_iterations):
            inside = (u @ axis >= cos_half) & ok
            mean = (inside * weight) @ u
            norm = float(np.linalg.norm(mean))
            if norm == 0:
                break
            new = mean / norm
            new_count = float(((u @ new >= cos_half) & ok) @ weight)
            if new_count >= count:
                axis, count = new, new_count
        return axis
    # many points: only the usable ones are held (candidates x usable points), every candidate counted on an
    # even subset of them, the best few on all of them; the weights held are counted exactly (targets and
    # search points apart), so that ties go to the earliest candidate
    live = np.flatnonzero(ok)
    n_live = int(np.searchsorted(live, n))  # the usable targets come first
    uo = u[live]  # (m', 3)

    def held_weight(inside: np.ndarray) -> np.ndarray:
        return np.count_nonzero(inside[..., :n_live], axis=-1) + w * np.count_nonzero(inside[..., n_live:], axis=-1)

    sub = np.unique(np.linspace(0, len(live) - 1, _SCREEN_POINTS).round().astype(np.int64))
    k_t = int(np.searchsorted(sub, n_live))
    inside = cands @ uo[sub].T >= cos_half
    rough = np.count_nonzero(inside[:, :k_t], axis=1) + w * np.count_nonzero(inside[:, k_t:], axis=1)
    top = np.sort(np.argsort(-rough, kind="stable")[:_SCREEN_FINALISTS])  # in candidate order: ties to the earliest
    exact = held_weight(cands[top] @ uo.T >= cos_half)
    pick = int(top[int(exact.argmax())])
    axis, count = cands[pick], float(exact.max())
    weights = np.where(np.arange(len(live)) < n_live, 1.0, w)
    for _ in range(refine_iterations):
        inside = uo @ axis >= cos_half
        mean = (inside * weights) @ uo
        norm = float(np.linalg.norm(mean))
        if norm == 0:
            break
        new = mean / norm
        new_count = float(held_weight(uo @ new >= cos_half))
        if new_count >= count:
            axis, count = new, new_count
    return axis


def _joint_coverage(
    centroid_dir: np.ndarray, unit: np.ndarray, usable: np.ndarray, cos_half: float, refine_iterations: int,
    *, start: np.ndarray, weight: np.ndarray, n: int, w: float, cap: int,
) -> np.ndarray:
    """Greedy aiming, or the independent ``start`` axes when their union is larger, then one round
    of coordinate ascent on the weight of the points in the union of the cones (never below ``start``'s)."""
    a = len(centroid_dir)
    axes = np.empty((a, 3))
    held = np.zeros(usable.shape, dtype=bool)  # (a, m): in UAV i's cone and usable from it
    for i in range(a):
        ok = usable[i] & ~held.any(axis=0)
        axes[i] = _aim_one(centroid_dir[i], unit[i], ok, cos_half, refine_iterations, n, w, cap)
        held[i] = (unit[i] @ axes[i] >= cos_half) & usable[i]
    union = float(held.any(axis=0) @ weight)
    held0 = (np.einsum("amk,ak->am", unit, start) >= cos_half) & usable
    if float(held0.any(axis=0) @ weight) > union:
        axes, held, union = start.copy(), held0, float(held0.any(axis=0) @ weight)
    for i in range(a):
        others = np.delete(held, i, axis=0).any(axis=0)
        axis = _aim_one(centroid_dir[i], unit[i], usable[i] & ~others, cos_half, refine_iterations, n, w, cap)
        mine = (unit[i] @ axis >= cos_half) & usable[i]
        new_union = float((mine | others) @ weight)
        if new_union >= union:
            axes[i], held[i], union = axis, mine, new_union
    return axes


def ground_aim(uav_xyz: np.ndarray, boresight: np.ndarray, *, max_distance_m: float) -> np.ndarray:
    """Where each boresight meets the ground (z = 0): the aim point of a region-of-interest command.

    Parameters
    ----------
    uav_xyz : (a, 3) float, ENU m
    boresight : (a, 3) float
        Directions (normalised here).
    max_distance_m : float, m
        A boresight at or above the horizon, or one meeting the ground farther
        than this horizontally, aims at the point this far along its azimuth
        (straight below when it has none).

    Returns
    -------
    (a, 2) float, ENU m
    """
    uav = _check_points("uav_xyz", uav_xyz)
    b = _unit_boresights(boresight, uav)
    horiz = np.hypot(b[:, 0], b[:, 1])
    down = b[:, 2] < -1e-9
    reach = np.full(len(uav), float(max_distance_m))
    reach[down] = np.minimum(uav[down, 2] * horiz[down] / -b[down, 2], max_distance_m)
    reach = np.maximum(reach, 0.0)
    unit = np.divide(b[:, :2], horiz[:, None], out=np.zeros((len(uav), 2)), where=horiz[:, None] > 1e-12)
    return uav[:, :2] + unit * reach[:, None]
