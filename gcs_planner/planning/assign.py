"""Group-to-vehicle assignment minimising the total transition time.

The cost of sending vehicle ``v`` to group ``g`` is the time of the shortest
Dubins path from its pose onto the group's loiter circle
(:func:`.dubins.shortest_to_circle`, all pairs in one vectorised call), at the
vehicle's transition speed.  :func:`scipy.optimize.linear_sum_assignment`
picks the assignment of least total time.

* More groups than vehicles: the ``n_vehicles`` largest groups (most targets;
  lower id on ties) are planned, the others listed in
  ``AssignmentResult.unplanned_groups`` with a warning.
* More vehicles than groups: every group gets one vehicle, the extra vehicles
  go to the largest groups in turn (round robin by size), and the vehicles
  sharing a circle are spaced evenly round it.  The spacing is expressed as a
  *loiter phase*: a vehicle loitering on a circle of radius ``R`` at speed
  ``v`` is at polar angle ``psi + s (v / R) t`` at time ``t`` from now (``s =
  +1`` counter-clockwise, ``-1`` clockwise), and ``psi = phi_join - s (v / R)
  T_join`` is its phase.  The vehicle of the group with the quickest join
  (slot 0) keeps its optimal join; the vehicle in slot ``j`` of ``k`` gets the
  join angle whose shortest path gives phase ``psi_0 - s 2 pi j / k``, i.e. it
  trails the first by ``j / k`` of a lap.  Among the join angles that meet the
  phase the one with the shortest path is taken; when none meets it within
  ``phase_tolerance_rad`` the closest is used, ``Assignment.phase_error_rad``
  says by how much, and a warning is added.  A vehicle that starts close to
  the circle cannot reach every phase with a shortest path (joining further
  round only means flying along the circle), so the residual must be taken up
  while loitering (a speed offset: at 20 vs 30 m/s on a 250 m circle a lap
  gains 1/3 of a lap).  Same-speed loiters are assumed.  The followers take
  the trailing slots in the order that has them in their slots soonest
  (:func:`scipy.optimize.linear_sum_assignment` over the time to join plus
  the time phase keeping takes to remove what phase error is left), so
  aircraft already spaced round the circle keep their places; with phase
  keeping, an aircraft a few degrees off its slot flies its own shortest
  join and catches up by speed rather than flying a loop to meet the phase.
* Stability across re-plans: each vehicle's previous targets are matched to
  the new groups by Jaccard overlap; the group of largest overlap (at least
  ``min_overlap``) *continues* the vehicle's old one, and its cost is lowered by
  ``hysteresis_s``, so the vehicle is moved to another group only if that
  shortens the total transition time by more than ``hysteresis_s``.

Pure: arrays and dataclasses in, new ones out.
"""

from __future__ import annotations

__all__ = [
    "Assignment",
    "AssignmentResult",
    "AssignmentSettings",
    "assign_groups",
    "jaccard_matrix",
    "transition_times",
]

import math
from collections.abc import Collection, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import InputError
from ..settings import AssignmentSettings
from ..model import Airframe, Assignment, AssignmentResult, CircleLike, VehicleState
from .dubins import join_lengths, join_times_in_wind, shortest_to_circle, shortest_to_circle_in_wind
from .wind import air_start, calm, loiter_phase
from .layout import circle_name

_PHASE_SWEEP = 720  # join angles searched for a phase-spaced join
_CATCH_UP_WARN_S = 60.0  # a phase error phase keeping takes longer than this to close is warned about
_NEVER_S_RAD = 1e6  # the time a phase error costs when nothing takes it up (no phase keeping), s/rad


def _speeds(vehicles: Sequence[VehicleState], airframe: Airframe, speed_m_s: float | None) -> np.ndarray:
    """(n_v,) transition speeds, m/s, each clipped to its vehicle's own envelope (``airframe`` for those without)."""
    v = np.array([veh.speed_m_s if speed_m_s is None else speed_m_s for veh in vehicles], dtype=float)
    if not np.all(np.isfinite(v)):
        raise InputError("vehicle speeds must be finite")
    lo = np.array([(veh.airframe or airframe).speed_min_m_s for veh in vehicles], dtype=float)
    hi = np.array([(veh.airframe or airframe).speed_max_m_s for veh in vehicles], dtype=float)
    return np.clip(v, lo, hi)


def _turn_radii(vehicles: Sequence[VehicleState], airframe: Airframe) -> np.ndarray:
    """(n_v,) minimum turn radii, m: each vehicle's own airframe's, ``airframe``'s for those without."""
    return np.array([float((v.airframe or airframe).turn_radius_min_m) for v in vehicles], dtype=float)


def _joins_by_radius(
    poses: np.ndarray, centers: np.ndarray, radii: np.ndarray, ccw: np.ndarray, rho: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shortest joins of P poses onto P circles, each with its own minimum turn radius.

    A circle tighter than its aircraft can fly is taken at the aircraft's
    minimum (the radius it would be flown at, see
    :func:`gcs_planner.planning.pipeline.build_plan`).  One vectorised call per
    distinct turn radius (one call for a fleet of one airframe).

    Parameters
    ----------
    poses : (P, 3) float, ENU m and rad
    centers : (P, 2) float, ENU m
    radii : (P,) float, m
    ccw : (P,) bool
    rho : (P,) float, m

    Returns
    -------
    length_m : (P,) float, m
    join_angle_rad : (P,) float, rad
    """
    length = np.empty(len(poses))
    angle = np.empty(len(poses))
    for r in np.unique(rho):
        sel = rho == r
        join = shortest_to_circle(poses[sel], centers[sel], np.maximum(radii[sel], r), ccw[sel], float(r))
        length[sel] = join.length_m
        angle[sel] = join.join_angle_rad
    return length, angle


def _circle_arrays(circles: Sequence[CircleLike]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centers = np.array([np.asarray(c.center_m, dtype=float).reshape(2) for c in circles]).reshape(-1, 2)
    radii = np.array([float(c.radius_m) for c in circles], dtype=float)
    for c in circles:
        if c.direction not in ("cw", "ccw"):
            raise InputError(f"circle direction must be 'cw' or 'ccw', got {c.direction!r}")
    ccw = np.array([c.direction == "ccw" for c in circles], dtype=bool)
    if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii)) and np.all(radii > 0)):
        raise InputError("circle centres and radii must be finite, radii positive")
    return centers, radii, ccw


def _poses(vehicles: Sequence[VehicleState]) -> np.ndarray:
    poses = np.array([[v.position_m[0], v.position_m[1], v.course_rad] for v in vehicles], dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(poses)):
        raise InputError("vehicle positions and courses must be finite")
    return poses


def transition_times(
    vehicles: Sequence[VehicleState],
    circles: Sequence[CircleLike],
    airframe: Airframe,
    *,
    speed_m_s: float | None = None,
    winds_m_s: Sequence[tuple[float, float]] | None = None,
) -> np.ndarray:
    """Optimal (Dubins) transition time of every vehicle onto every circle.

    Parameters
    ----------
    vehicles : sequence of VehicleState, length n_v
    circles : sequence of CircleLike, length n_c
    airframe : Airframe
        The envelope of the vehicles without their own (``VehicleState.airframe``).
    speed_m_s : float, optional
        Transition speed; default each vehicle's own, clipped to its airframe's range.
    winds_m_s : sequence of (east, north) m/s, optional, length n_v
        Each vehicle's wind: the times are those of the air-frame paths of
        :func:`.dubins.shortest_to_circle_in_wind`.  None or all zero: calm air.

    Returns
    -------
    (n_v, n_c) float, s
        At each vehicle's own minimum turn radius, onto each circle as that
        vehicle would fly it (at least its minimum turn radius).
    """
    nv, nc = len(vehicles), len(circles)
    if nv == 0 or nc == 0:
        return np.zeros((nv, nc))
    poses = _poses(vehicles)
    centers, radii, ccw = _circle_arrays(circles)
    rho_v = _turn_radii(vehicles, airframe)
    if _windy(winds_m_s):
        air, va, wind = _air_poses(vehicles, poses, airframe, speed_m_s, winds_m_s)
        out = np.empty((nv, nc))
        for i in range(nv):  # each vehicle at its own minimum turn radius, onto each circle as it would fly it
            join = shortest_to_circle_in_wind(
                np.repeat(air[i : i + 1], nc, axis=0), centers, np.maximum(radii, rho_v[i]), ccw, float(rho_v[i]),
                airspeed_m_s=np.full(nc, va[i]), wind_m_s=np.repeat(wind[i : i + 1], nc, axis=0),
            )
            out[i] = join.time_s
        return out
    length, _ = _joins_by_radius(
        np.repeat(poses, nc, axis=0),
        np.tile(centers, (nv, 1)),
        np.tile(radii, nv),
        np.tile(ccw, nv),
        np.repeat(_turn_radii(vehicles, airframe), nc),
    )
    return length.reshape(nv, nc) / _speeds(vehicles, airframe, speed_m_s)[:, None]


def _windy(winds_m_s: Sequence[tuple[float, float]] | None) -> bool:
    return winds_m_s is not None and not all(calm(w) for w in winds_m_s)


def _air_poses(
    vehicles: Sequence[VehicleState], poses: np.ndarray, airframe: Airframe, speed_m_s: float | None,
    winds_m_s: Sequence[tuple[float, float]] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses with AIR headings (n_v, 3), airspeeds (n_v,) and winds (n_v, 2), as :func:`.transition.plan_transition`."""
    wind = np.array(winds_m_s if winds_m_s is not None else [(0.0, 0.0)] * len(vehicles), dtype=float).reshape(-1, 2)
    if wind.shape != (len(vehicles), 2) or not np.all(np.isfinite(wind)):
        raise InputError(f"one finite wind per vehicle expected, got shape {wind.shape}")
    air = poses.copy()
    va = np.empty(len(vehicles))
    for i, v in enumerate(vehicles):
        own = v.airframe or airframe
        va[i], air[i, 2] = air_start(float(v.course_rad), float(v.speed_m_s), wind[i], speed_min_m_s=own.speed_min_m_s,
                                     speed_max_m_s=own.speed_max_m_s, airspeed_m_s=speed_m_s)
    return air, va, wind


def _phase_join_wind(
    air_pose: np.ndarray, center: np.ndarray, radius: float, ccw: bool, rho: float, airspeed: float, wind: np.ndarray,
    target_phase: float,
) -> tuple[float, float, float]:
    """:func:`_phase_join` in wind: the loiter phase is the time phase (:func:`.wind.loiter_phase`)."""
    s = 1.0 if ccw else -1.0
    phi = np.linspace(0.0, 2.0 * np.pi, _PHASE_SWEEP, endpoint=False)

    def resid_of(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = join_times_in_wind(air_pose[None, :], center[None, :], np.array([radius]), np.array([ccw]), angles[None, :],
                               rho, airspeed_m_s=np.array([airspeed]), wind_m_s=wind[None, :])[0]
        u, lap = loiter_phase(angles, ccw=ccw, radius_m=radius, airspeed_m_s=airspeed, wind_m_s=wind)
        phase = s * (u - 2.0 * np.pi * t / lap)
        return t, np.remainder(phase - target_phase + np.pi, 2.0 * np.pi) - np.pi

    t, resid = resid_of(phi)
    resid = np.where(np.isfinite(t), resid, np.pi)
    nxt = np.roll(resid, -1)
    cross = (np.sign(resid) != np.sign(nxt)) & (np.abs(resid - nxt) < np.pi) & np.isfinite(t) & np.isfinite(np.roll(t, -1))
    if np.any(cross):
        i = np.flatnonzero(cross)
        roots = phi[i] + resid[i] / (resid[i] - nxt[i]) * (2.0 * np.pi / _PHASE_SWEEP)
        tr, rr = resid_of(roots)
        rr = np.where(np.isfinite(tr), rr, np.pi)
        tr = np.where(np.isfinite(tr), tr, 1e12)
        best = int(np.argmin(np.where(np.abs(rr) < np.radians(1.0), tr, tr + 1e12 * np.abs(rr))))
        if abs(rr[best]) < np.pi:
            return float(_wrap2pi(roots[best])), float(tr[best]), float(abs(rr[best]))
    j = int(np.argmin(np.abs(resid)))
    return float(phi[j]), float(t[j]), float(abs(resid[j]))


def jaccard_matrix(previous: Sequence[Collection[int]], current: Sequence[Collection[int]]) -> np.ndarray:
    """Jaccard overlap ``|A & B| / |A | B|`` of every previous set with every current one.

    Returns
    -------
    (len(previous), len(current)) float in [0, 1]; 0 where both sets are empty.
    """
    prev = [frozenset(int(i) for i in a) for a in previous]
    cur = [frozenset(int(i) for i in b) for b in current]
    out = np.zeros((len(prev), len(cur)))
    for i, a in enumerate(prev):
        for j, b in enumerate(cur):
            union = len(a | b)
            out[i, j] = len(a & b) / union if union else 0.0
    return out


def _slots_per_group(n_vehicles: int, sizes: np.ndarray) -> np.ndarray:
    """How many vehicles each planned group gets: one each, extras round robin by size."""
    n_groups = len(sizes)
    counts = np.ones(n_groups, dtype=np.int64)
    order = np.lexsort((np.arange(n_groups), -sizes))
    for k in range(n_vehicles - n_groups):
        counts[order[k % n_groups]] += 1
    return counts


def _wrap2pi(a: float | np.ndarray) -> np.ndarray:
    return np.mod(a, 2.0 * np.pi)


def _phase_join(
    pose: np.ndarray, center: np.ndarray, radius: float, ccw: bool, rho: float, speed: float, target_phase: float
) -> tuple[float, float, float]:
    """Join angle whose shortest path gives the target loiter phase: (phi, time_s, phase_error_rad)."""
    s = 1.0 if ccw else -1.0
    omega = speed / radius
    phi = np.linspace(0.0, 2.0 * np.pi, _PHASE_SWEEP, endpoint=False)[None, :]
    one = (pose[None, :], center[None, :], np.array([radius]), np.array([ccw]))
    length, _, _ = join_lengths(*one, phi, rho)
    length = length[0]
    phi = phi[0]
    resid = np.remainder(phi - s * omega * length / speed - target_phase + np.pi, 2.0 * np.pi) - np.pi
    nxt = np.roll(resid, -1)
    # Sign changes of the residual that are not wrap-arounds of +-pi.
    cross = (np.sign(resid) != np.sign(nxt)) & (np.abs(resid - nxt) < np.pi)
    if np.any(cross):
        i = np.flatnonzero(cross)
        w = resid[i] / (resid[i] - nxt[i])
        roots = phi[i] + w * (2.0 * np.pi / _PHASE_SWEEP)
        # Refine each root by a few secant steps, all at once.
        lo = phi[i]
        hi = phi[i] + 2.0 * np.pi / _PHASE_SWEEP
        r_lo, r_hi = resid[i], nxt[i]
        for _ in range(3):
            lr, _, _ = join_lengths(
                np.repeat(pose[None, :], len(roots), 0), np.repeat(center[None, :], len(roots), 0),
                np.full(len(roots), radius), np.full(len(roots), ccw), roots[:, None], rho,
            )
            rr = np.remainder(roots - s * omega * lr[:, 0] / speed - target_phase + np.pi, 2.0 * np.pi) - np.pi
            left = np.sign(rr) == np.sign(r_lo)
            lo = np.where(left, roots, lo)
            r_lo = np.where(left, rr, r_lo)
            hi = np.where(left, hi, roots)
            r_hi = np.where(left, r_hi, rr)
            denom = np.where(r_lo != r_hi, r_lo - r_hi, 1.0)
            roots = lo + (r_lo / denom) * (hi - lo)
        lr, _, _ = join_lengths(
            np.repeat(pose[None, :], len(roots), 0), np.repeat(center[None, :], len(roots), 0),
            np.full(len(roots), radius), np.full(len(roots), ccw), roots[:, None], rho,
        )
        lr = lr[:, 0]
        rr = np.remainder(roots - s * omega * lr / speed - target_phase + np.pi, 2.0 * np.pi) - np.pi
        best = int(np.argmin(np.where(np.abs(rr) < np.radians(1.0), lr, lr + 1e12 * np.abs(rr))))
        return float(_wrap2pi(roots[best])), float(lr[best] / speed), float(abs(rr[best]))
    j = int(np.argmin(np.abs(resid)))
    return float(phi[j]), float(length[j] / speed), float(abs(resid[j]))


def assign_groups(
    vehicles: Sequence[VehicleState],
    group_ids: Sequence[int],
    circles: Sequence[CircleLike],
    group_targets: Sequence[Collection[int]],
    airframe: Airframe,
    *,
    previous: Mapping[int, Collection[int]] | None = None,
    settings: AssignmentSettings = AssignmentSettings(),
    speed_m_s: float | None = None,
    winds_m_s: Sequence[tuple[float, float]] | None = None,
    phase_keeping: bool = True,
) -> AssignmentResult:
    """Assign groups (their loiter circles) to vehicles.

    Parameters
    ----------
    vehicles : sequence of VehicleState
    group_ids : sequence of int
        Id of each group; ``circles`` and ``group_targets`` follow this order.
    circles : sequence of CircleLike
        Each group's loiter circle.
    group_targets : sequence of collections of int
        Each group's target ids (their count ranks the groups).
    airframe : Airframe
        The envelope of the vehicles without their own (``VehicleState.airframe``);
        each vehicle's speeds and turns are its own airframe's.
    previous : mapping of vehicle id to target ids, optional
        The targets each vehicle's group held in the previous plan.
    settings : AssignmentSettings
    speed_m_s : float, optional
        Transition speed, as in :class:`.transition.TransitionSettings`.
    winds_m_s : sequence of (east, north) m/s, optional
        Each vehicle's wind (ENU, the air mass's velocity): transition times of
        the air-frame paths, and on a shared circle the loiter phase is the
        time phase of :func:`.wind.loiter_phase` (at each vehicle's airspeed).
    phase_keeping : bool
        Whether phase keeping (``planner.loiter.phase_keeping``) takes up a
        phase error on the circle.  With it, an aircraft that is in its slot
        sooner by flying its own shortest join and catching up by speed (the
        envelope's half width) than by a longer path that meets the phase flies
        the shortest; without it, only a path that meets the phase does.

    Returns
    -------
    AssignmentResult
        No vehicles or no groups: no assignments (and a warning for the latter).
    """
    n_v, n_g = len(vehicles), len(group_ids)
    if len(circles) != n_g or len(group_targets) != n_g:
        raise InputError(f"{n_g} group ids, {len(circles)} circles and {len(group_targets)} target sets disagree")
    if len({v.id for v in vehicles}) != n_v:
        raise InputError("vehicle ids must be unique")
    warnings: list[str] = []
    times = transition_times(vehicles, circles, airframe, speed_m_s=speed_m_s, winds_m_s=winds_m_s)
    if n_v == 0 or n_g == 0:
        if n_g == 0 and n_v:
            warnings.append("no groups to assign: vehicles keep their current missions")
        return AssignmentResult(
            assignments=(), unplanned_groups=tuple(int(g) for g in group_ids), times_s=times,
            total_time_s=0.0, warnings=tuple(warnings),
        )
    sizes = np.array([len(t) for t in group_targets], dtype=np.int64)
    gids = np.array([int(g) for g in group_ids], dtype=np.int64)

    planned = np.arange(n_g)
    if n_g > n_v:
        order = np.lexsort((gids, -sizes))
        planned = np.sort(order[:n_v])
        dropped = np.sort(order[n_v:])
        warnings.append(
            f"{n_g} groups for {n_v} vehicle(s): planned the {n_v} largest "
            f"(groups {', '.join(str(int(gids[i])) for i in planned)}); "
            f"groups {', '.join(str(int(gids[i])) for i in dropped)} "
            f"({int(sizes[dropped].sum())} targets) have no vehicle"
        )
    counts = _slots_per_group(n_v, sizes[planned])
    col_group = np.repeat(planned, counts)  # group row index of every slot column

    # Hysteresis: the group continuing a vehicle's previous one is cheaper by hysteresis_s.
    cont = np.full(n_v, -1, dtype=np.int64)
    if previous:
        prev_sets = [previous.get(v.id, ()) for v in vehicles]
        jac = jaccard_matrix(prev_sets, group_targets)
        best = np.argmax(jac, axis=1)
        ok = jac[np.arange(n_v), best] >= settings.min_overlap
        cont = np.where(ok, best, -1)
    cost = times[:, col_group].copy()
    bonus = (cont[:, None] == col_group[None, :]) & (cont[:, None] >= 0)
    cost[bonus] -= settings.hysteresis_s
    rows, cols = linear_sum_assignment(cost)
    group_of = np.empty(n_v, dtype=np.int64)
    group_of[rows] = col_group[cols]

    poses = _poses(vehicles)
    centers, radii, ccw = _circle_arrays(circles)
    speeds = _speeds(vehicles, airframe, speed_m_s)
    rho = _turn_radii(vehicles, airframe)
    windy = _windy(winds_m_s)
    if windy:
        air, speeds, wind = _air_poses(vehicles, poses, airframe, speed_m_s, winds_m_s)
        join_angles = np.empty(n_v)
        for i in range(n_v):
            g = group_of[i]
            wj = shortest_to_circle_in_wind(air[i : i + 1], centers[g : g + 1], np.array([max(radii[g], rho[i])]), ccw[g : g + 1],
                                            float(rho[i]), airspeed_m_s=speeds[i : i + 1], wind_m_s=wind[i : i + 1])
            join_angles[i] = wj.join_angle_rad[0]
    else:
        _, join_angles = _joins_by_radius(poses, centers[group_of], radii[group_of], ccw[group_of], rho)

    result: dict[int, Assignment] = {}
    for g in planned:
        members = np.flatnonzero(group_of == g)
        members = members[np.argsort(times[members, g], kind="stable")]
        k = len(members)
        s = 1.0 if ccw[g] else -1.0
        lead = members[0]
        omega = speeds[lead] / max(radii[g], rho[lead])
        if windy:
            u0, lap0 = loiter_phase(np.array([join_angles[lead]]), ccw=bool(ccw[g]), radius_m=float(max(radii[g], rho[lead])),
                                    airspeed_m_s=float(speeds[lead]), wind_m_s=wind[lead])
            phase0 = float(_wrap2pi(s * (float(u0[0]) - 2.0 * np.pi * times[lead, g] / lap0)))
        else:
            phase0 = float(_wrap2pi(join_angles[lead] - s * omega * times[lead, g]))

        # the time to be in a slot: the join, then a phase error taken up by phase keeping's speed offset
        catch_up_s_rad = (float(max(radii[g], rho[lead])) / max(0.5 * (airframe.speed_max_m_s - airframe.speed_min_m_s), 1.0)
                          if phase_keeping else _NEVER_S_RAD)

        def natural_phase(i: int) -> float:
            """The loiter phase of vehicle ``i``'s own shortest join."""
            r_i = float(max(radii[g], rho[i]))
            if windy:
                u, lap = loiter_phase(np.array([join_angles[i]]), ccw=bool(ccw[g]), radius_m=r_i,
                                      airspeed_m_s=float(speeds[i]), wind_m_s=wind[i])
                return float(_wrap2pi(s * (float(u[0]) - 2.0 * np.pi * times[i, g] / lap)))
            return float(_wrap2pi(join_angles[i] - s * speeds[i] / r_i * times[i, g]))

        def phase_join(i: int, target: float) -> tuple[float, float, float, bool]:
            """(join angle, time s, phase error rad, whether the error is only what no join meets).

            The join that meets the phase, or the shortest join when being in
            the slot by phase keeping is sooner than a longer path (an aircraft
            on the circle a few degrees off its slot flies on instead of a loop)."""
            if windy:
                phi, t_s, err = _phase_join_wind(air[i], centers[g], float(max(radii[g], rho[i])), bool(ccw[g]),
                                                 float(rho[i]), float(speeds[i]), wind[i], target)
            else:
                phi, t_s, err = _phase_join(poses[i], centers[g], float(max(radii[g], rho[i])), bool(ccw[g]),
                                            float(rho[i]), float(speeds[i]), target)
            own = abs(math.remainder(natural_phase(i) - target, 2.0 * np.pi))
            if float(times[i, g]) + catch_up_s_rad * own <= t_s + catch_up_s_rad * err:
                return float(join_angles[i]), float(times[i, g]), own, err > settings.phase_tolerance_rad
            return phi, t_s, err, True

        # the followers take the trailing slots in the order that joins them soonest (aircraft spaced round the
        # circle already keep their places: a slot taken by time order alone would send them round to swap)
        targets = [float(_wrap2pi(phase0 - s * 2.0 * np.pi * j / k)) for j in range(1, k)]
        joins = {(m, j): phase_join(int(i), targets[j]) for m, i in enumerate(members[1:]) for j in range(k - 1)}
        late = np.array([[joins[m, j][1] + catch_up_s_rad * joins[m, j][2] for j in range(k - 1)]
                         for m in range(k - 1)]).reshape(k - 1, k - 1)
        slot_of = dict(zip(*linear_sum_assignment(late), strict=True)) if k > 1 else {}
        for m, i in enumerate(members):
            if m == 0:
                slot, phi, t_s, phase, fixed, err = 0, float(join_angles[i]), float(times[i, g]), phase0, None, 0.0
            else:
                j = int(slot_of[m - 1])
                slot, target = j + 1, targets[j]
                phi, t_s, err, unmet = joins[m - 1, j]
                phase, fixed = target, phi
                # phase keeping takes a small error up on the circle; a large one, or none without it, is worth a line
                if unmet and err > settings.phase_tolerance_rad and (not phase_keeping or catch_up_s_rad * err > _CATCH_UP_WARN_S):
                    warnings.append(
                        f"vehicle {vehicles[i].id}: loiter phase on the {circle_name(int(gids[g]))} is "
                        f"{math.degrees(err):.1f} deg off the even spacing"
                        + (f" (phase keeping takes about {catch_up_s_rad * err:.0f} s to close it)" if phase_keeping else "")
                    )
            result[int(i)] = Assignment(
                vehicle_id=int(vehicles[i].id), group_id=int(gids[g]), slot=slot, n_sharing=k,
                join_angle_rad=fixed, phase_rad=phase, transition_time_s=t_s, phase_error_rad=err, continued=bool(cont[i] == g),
            )
    assignments = tuple(result[i] for i in range(n_v))
    unplanned = tuple(int(gids[i]) for i in range(n_g) if i not in set(planned.tolist()))
    return AssignmentResult(
        assignments=assignments, unplanned_groups=unplanned, times_s=times,
        total_time_s=float(sum(a.transition_time_s for a in assignments)), warnings=tuple(warnings),
    )
