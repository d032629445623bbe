"""The geofence: where the planned aircraft may fly, and what to do about a plan that leaves it.

A :class:`~gcs_planner.model.Geofence` (a value of the model) is a simple
polygon (or a box) in local ENU metres plus an altitude band ``[alt_min_m,
alt_max_m]`` above the origin, and a horizontal ``margin_m`` to stay inside the
boundary (ArduPlane flies a commanded 200 m loiter at about 219 m, and L1 cuts
corners).  The geometry is here: :func:`fence_shape` checks a fence (and
refuses a bad one), :func:`fence_clearance_m` and :func:`fence_contains`
measure against it.

* :func:`check_plan` lists every way a plan breaks the fence: a loiter circle
  not wholly inside (its centre nearer the boundary than radius + margin) or
  outside the altitude band, a transition state outside, a mission item
  outside horizontally (loiter items with their radius) or vertically.
  :func:`check_mission` does the same for one vehicle's mission items alone:
  the last gate before an upload.
* :func:`clip_circle` moves a circle's centre to the nearest point where the
  whole circle (plus margin) fits, and clamps its altitude into the band;
  when the fence is too small for the circle it says so.  A moved circle
  needs its transition and mission rebuilt, and its visibility is stale.

Conventions for mission items: item 0 in ArduPilot's home frame (``frame`` 0,
``MAV_FRAME_GLOBAL``) is home, which the vehicle overwrites, and is not
checked; items without a position (``x == y == 0``) are not checked
horizontally; ``MAV_FRAME_GLOBAL(_INT)`` altitudes are above mean sea level
and compared after subtracting the origin's altitude, the relative frames
are compared as they are; landing and take-off items (NAV_LAND, NAV_TAKEOFF,
DO_LAND_START) may go below ``alt_min_m``.

Pure: arrays and dataclasses in, new ones out; shapely for the geometry.
"""

from __future__ import annotations

__all__ = [
    "ClipResult",
    "FenceProblem",
    "Geofence",
    "check_mission",
    "check_plan",
    "clip_circle",
    "clip_circles",
    "fence_clearance_m",
    "fence_contains",
    "fence_shape",
]

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points

from ..errors import InputError
from ..geo import geodetic_to_enu
from ..mav_enums import (
    MAV_CMD_DO_LAND_START,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
)
from ..model import ClipResult, FenceProblem, Geofence, LoiterCircle, MissionItem, Origin, Transition
from ..text import nums
from .layout import circle_name

# MAV_CMD numbers not (yet) in mav_enums

#: commands with a position, and which param holds a loiter radius (None: none)
_POSITIONED: dict[int, str | None] = {
    MAV_CMD_NAV_WAYPOINT: None,
    MAV_CMD_NAV_LOITER_UNLIM: "param3",
    MAV_CMD_NAV_LOITER_TURNS: "param3",
    MAV_CMD_NAV_LOITER_TIME: "param3",
    MAV_CMD_NAV_LOITER_TO_ALT: "param2",
    MAV_CMD_NAV_LAND: None,
    MAV_CMD_NAV_TAKEOFF: None,
    MAV_CMD_DO_LAND_START: None,
}
_MAY_GO_LOW = frozenset({MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_LAND_START})
_AMSL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})
_QUAD_SEGS = 32


def fence_shape(fence: Geofence) -> Polygon:
    """The fence's polygon as shapely geometry, once the fence is checked.

    Every measurement below goes through here, so a bad fence is refused
    before anything is computed with it (the config loader calls it too, to
    report the problem at load time).

    Raises
    ------
    InputError
        A non-finite, self-intersecting or degenerate polygon, an empty band,
        a negative margin.
    """
    poly = fence.polygon_m
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise InputError(f"geofence polygon must be (k >= 3, 2) points, got shape {poly.shape}")
    if not np.isfinite(poly).all():
        raise InputError("geofence polygon has non-finite coordinates")
    shape = Polygon(poly)
    if not shape.is_valid or shape.area <= 0.0:
        raise InputError("geofence polygon must be simple (no self-intersection) with non-zero area")
    for name in ("alt_min_m", "alt_max_m", "margin_m"):
        if not math.isfinite(getattr(fence, name)):
            raise InputError(f"geofence {name} must be finite")
    if not fence.alt_min_m < fence.alt_max_m:
        raise InputError(f"geofence alt_min_m ({fence.alt_min_m}) must be below alt_max_m ({fence.alt_max_m})")
    if fence.margin_m < 0.0:
        raise InputError(f"geofence margin_m must be >= 0, got {fence.margin_m}")
    return shape


def fence_clearance_m(fence: Geofence, points_m: np.ndarray) -> np.ndarray:
    """Signed distance to the fence's boundary: positive inside, negative outside.

    Parameters
    ----------
    fence : Geofence
    points_m : (n, 2) float, ENU m

    Returns
    -------
    (n,) float, m
    """
    shape = fence_shape(fence)
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros(0)
    d = shapely.distance(shape.exterior, shapely.points(p))
    inside = shapely.contains_xy(shape, p[:, 0], p[:, 1])
    return np.where(inside, d, -d)


def fence_contains(fence: Geofence, points_m: np.ndarray, *, radius_m: float | np.ndarray = 0.0) -> np.ndarray:
    """Whether discs of ``radius_m`` about the points fit inside the fence, with its margin.

    Parameters
    ----------
    fence : Geofence
    points_m : (n, 2) float, ENU m
    radius_m : float or (n,) float, m

    Returns
    -------
    (n,) bool
    """
    return fence_clearance_m(fence, points_m) >= np.asarray(radius_m, dtype=float) + fence.margin_m - 1e-9


def _circle_problems(circle: LoiterCircle, fence: Geofence, vehicle_id: int | None) -> list[FenceProblem]:
    out = []
    c = np.array([circle.center_m])
    need = circle.radius_m + fence.margin_m
    clear = float(fence_clearance_m(fence, c)[0])
    who = f"vehicle {vehicle_id}: " if vehicle_id is not None else ""
    if clear < need - 1e-9:
        out.append(
            FenceProblem(
                kind="circle",
                vehicle_id=vehicle_id,
                group=circle.group,
                seq=None,
                position_m=(float(circle.center_m[0]), float(circle.center_m[1])),
                excess_m=need - clear,
                message=(
                    f"{who}{circle_name(circle.group)} at ({nums(circle.center_m)}) m, "
                    f"radius {circle.radius_m:.0f} m, leaves the geofence by {need - clear:.1f} m (margin {fence.margin_m:g} m)"
                ),
            )
        )
    if not fence.altitude_ok(circle.altitude_m):
        excess = max(fence.alt_min_m - circle.altitude_m, circle.altitude_m - fence.alt_max_m)
        out.append(
            FenceProblem(
                kind="circle_altitude",
                vehicle_id=vehicle_id,
                group=circle.group,
                seq=None,
                position_m=(float(circle.center_m[0]), float(circle.center_m[1])),
                excess_m=float(excess),
                message=(
                    f"{who}{circle_name(circle.group)} at {circle.altitude_m:g} m is outside the geofence's "
                    f"altitudes [{fence.alt_min_m:g}, {fence.alt_max_m:g}] m"
                ),
            )
        )
    return out


def _transition_problems(tr: Transition, fence: Geofence) -> list[FenceProblem]:
    xy = np.asarray(tr.states, dtype=float)[:, 1:3]
    if len(xy) == 0:
        return []
    clear = fence_clearance_m(fence, xy)
    bad = np.flatnonzero(clear < fence.margin_m - 1e-9)
    if len(bad) == 0:
        return []
    worst = int(bad[np.argmin(clear[bad])])
    excess = float(fence.margin_m - clear[worst])
    return [
        FenceProblem(
            kind="transition",
            vehicle_id=tr.vehicle_id,
            group=None,
            seq=worst,
            position_m=(float(xy[worst, 0]), float(xy[worst, 1])),
            excess_m=excess,
            message=(
                f"vehicle {tr.vehicle_id}: transition leaves the geofence for {len(bad)} of {len(xy)} states, "
                f"worst at ({nums(xy[worst])}) m by {excess:.1f} m"
            ),
        )
    ]


def check_mission(items: Sequence[MissionItem], fence: Geofence, *, origin: Origin, vehicle_id: int) -> tuple[FenceProblem, ...]:
    """Every mission item outside the fence (see the module docstring's conventions).

    Parameters
    ----------
    items : sequence of MissionItem (or anything with MISSION_ITEM_INT's fields)
    fence : Geofence
    origin : Origin
        The ENU origin the items' latitude and longitude are converted about.
    vehicle_id : int

    Returns
    -------
    tuple of FenceProblem
    """
    rows = [
        it
        for it in items
        if it.command in _POSITIONED and not (it.seq == 0 and it.frame == MAV_FRAME_GLOBAL and it.command == MAV_CMD_NAV_WAYPOINT)
    ]
    if not rows:
        return ()
    lat = np.array([it.x for it in rows], dtype=float) * 1e-7
    lon = np.array([it.y for it in rows], dtype=float) * 1e-7
    e, n, _ = geodetic_to_enu(lat, lon, np.full(len(rows), origin.alt_m), lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m)
    xy = np.column_stack([np.atleast_1d(e), np.atleast_1d(n)])
    clear = fence_clearance_m(fence, xy)
    out: list[FenceProblem] = []
    for k, it in enumerate(rows):
        radius_param = _POSITIONED[it.command]
        radius = abs(float(getattr(it, radius_param))) if radius_param else 0.0
        pos = (float(xy[k, 0]), float(xy[k, 1]))
        if not (it.x == 0 and it.y == 0):
            need = radius + fence.margin_m
            if clear[k] < need - 1e-9:
                what = f"loiter (radius {radius:.0f} m)" if radius else "item"
                out.append(
                    FenceProblem(
                        kind="item",
                        vehicle_id=vehicle_id,
                        group=None,
                        seq=int(it.seq),
                        position_m=pos,
                        excess_m=float(need - clear[k]),
                        message=(
                            f"vehicle {vehicle_id}: mission item {it.seq} (command {it.command}) {what} at "
                            f"({nums(pos)}) m leaves the geofence by {need - clear[k]:.1f} m"
                        ),
                    )
                )
        alt = float(it.z) - (origin.alt_m if it.frame in _AMSL_FRAMES else 0.0)
        low = alt < fence.alt_min_m - 1e-9 and it.command not in _MAY_GO_LOW
        high = alt > fence.alt_max_m + 1e-9
        if low or high:
            out.append(
                FenceProblem(
                    kind="item_altitude",
                    vehicle_id=vehicle_id,
                    group=None,
                    seq=int(it.seq),
                    position_m=pos,
                    excess_m=float(fence.alt_min_m - alt if low else alt - fence.alt_max_m),
                    message=(
                        f"vehicle {vehicle_id}: mission item {it.seq} (command {it.command}) at {alt:g} m is outside "
                        f"the geofence's altitudes [{fence.alt_min_m:g}, {fence.alt_max_m:g}] m"
                    ),
                )
            )
    return tuple(out)


def check_plan(plan: Any, fence: Geofence, *, origin: Origin) -> tuple[FenceProblem, ...]:
    """Every way ``plan`` breaks ``fence``: circles, transitions, mission items.

    Parameters
    ----------
    plan : Plan
        Uses ``circles``, ``assignment`` (for which vehicle flies which
        circle), ``transitions`` and ``missions``.
    fence : Geofence
    origin : Origin

    Returns
    -------
    tuple of FenceProblem
        Empty when the plan keeps to the fence.
    """
    flown_by: dict[int, list[int]] = {}
    assignment = getattr(plan, "assignment", None)
    for a in getattr(assignment, "assignments", ()) or ():
        flown_by.setdefault(int(a.group_id), []).append(int(a.vehicle_id))
    out: list[FenceProblem] = []
    for circle in plan.circles:
        vehicles = flown_by.get(circle.group) or [None]
        for vid in vehicles:
            out.extend(_circle_problems(circle, fence, vid))
    for tr in plan.transitions:
        out.extend(_transition_problems(tr, fence))
    missions: Mapping[int, Sequence[MissionItem]] = plan.missions
    for vid, items in missions.items():
        out.extend(check_mission(items, fence, origin=origin, vehicle_id=vid))
    return tuple(out)


def clip_circle(circle: LoiterCircle, fence: Geofence) -> ClipResult:
    """Move a circle's centre inside the fence, and its altitude into the band.

    The new centre is the nearest point to the old one from which the whole
    circle, plus the margin, lies inside the polygon.

    Returns
    -------
    ClipResult
    """
    alt = min(max(circle.altitude_m, fence.alt_min_m), fence.alt_max_m)
    alt_changed = alt != circle.altitude_m
    need = circle.radius_m + fence.margin_m
    c = np.asarray(circle.center_m, dtype=float)
    if bool(fence_contains(fence, c[None, :], radius_m=circle.radius_m)[0]):
        if not alt_changed:
            return ClipResult(circle=circle, moved_m=0.0, altitude_changed=False, message="")
        return ClipResult(
            circle=replace(circle, altitude_m=alt),
            moved_m=0.0,
            altitude_changed=True,
            message=f"{circle_name(circle.group)}: altitude {circle.altitude_m:g} m clipped to {alt:g} m (geofence)",
        )
    # the centres that keep the disc inside: the polygon eroded by the radius; the
    # polygonal arcs of the erosion lie inside the true ones by at most the sagitta
    sagitta = need * (1.0 - math.cos(math.pi / (4 * _QUAD_SEGS)))
    region = fence_shape(fence).buffer(-(need + sagitta + 0.01), quad_segs=_QUAD_SEGS)
    if region.is_empty:
        return ClipResult(
            circle=None,
            moved_m=0.0,
            altitude_changed=alt_changed,
            message=f"{circle_name(circle.group)} (radius {circle.radius_m:.0f} m + margin {fence.margin_m:g} m) fits nowhere inside the geofence",
        )
    p, _ = nearest_points(region, Point(float(c[0]), float(c[1])))
    new = np.array([p.x, p.y])
    if not bool(fence_contains(fence, new[None, :], radius_m=circle.radius_m)[0]):  # numerically at the edge: step inside
        inner = region.representative_point()
        new = new + 1e-3 * (np.array([inner.x, inner.y]) - new)
    moved = float(np.hypot(*(new - c)))
    clipped = replace(circle, center_m=(float(new[0]), float(new[1])), altitude_m=alt)
    text = (
        f"{circle_name(circle.group)} moved {moved:.1f} m from ({nums(c)}) to "
        f"({nums(new)}) m to stay inside the geofence"
    )
    if alt_changed:
        text += f"; altitude {circle.altitude_m:g} m clipped to {alt:g} m"
    return ClipResult(circle=clipped, moved_m=moved, altitude_changed=alt_changed, message=text)


def clip_circles(circles: Sequence[LoiterCircle], fence: Geofence) -> tuple[tuple[ClipResult, ...], bool]:
    """:func:`clip_circle` for each circle; also whether every one fits."""
    results = tuple(clip_circle(c, fence) for c in circles)
    return results, all(r.circle is not None for r in results)
