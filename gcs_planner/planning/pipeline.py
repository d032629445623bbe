"""The planning pipeline: one function from tracks and vehicle states to a plan.

tracks -> groups -> circles -> fleet layout -> assignments -> transitions -> mission items.

``gcs-planner plan``, the daemon, ``demo`` and the Monte Carlo all call
:func:`build_plan`; only where its inputs come from differs.  Pure but for the
clock, which the caller passes in (``time.perf_counter`` at the edges, a fake
in tests) to time each stage.  The line-of-sight engine, costly to build, is
made once per scenario with :meth:`PlanningContext.from_scenario`.
"""

from __future__ import annotations

__all__ = ["Clock", "PlanningContext", "build_plan", "previous_targets"]

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any
from dataclasses import dataclass, field, replace

import numpy as np

from ..mav_enums import MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_WAYPOINT
from ..model import Airframe, AssignmentResult, Grouping, Plan, SeparationReport, Tracks, VehicleState
from ..scenario import Scenario
from ..text import num
from .assign import assign_groups
from .geofence import Geofence, check_mission, clip_circles, fence_contains
from .city import buildings_containing, search_grid, tall_buildings
from .grouping import group_targets
from .layout import NO_TARGETS_GROUP, SHARED_GROUP, FleetLayout, choose_layout, circle_name, group_label, shared_circle
from .loiter import Keepout, LoiterCircle, circle_visibility, loiter_flight_area, mean_slant_range, plan_circles
from .missions import LoiterKey, MissionItem, build_mission
from .transition import Transition, plan_transition
from .phasing import ON_CIRCLE_M, ON_CIRCLE_RAD
from .clearance import circle_path_m, grown_footprints, leg_floor_m, leg_floors_m, transition_clears
from .separation import altitude_layers, check_separation, layer_grid, loiter_gaps_m, phase_kept_gaps_m, predict_paths
from .wind import calm, vehicle_wind
from .line_of_sight import LineOfSight

Clock = Callable[[], float]
"""A monotonic clock in seconds (``time.perf_counter``)."""



@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PlanningContext:
    """What the pipeline reuses between cycles of one scenario.

    Attributes
    ----------
    los : LineOfSight
        The city's line-of-sight engine (building it takes tens of ms).
    search_xy : (p, 2) float, ENU m
        The cameras' search points (:func:`~gcs_planner.planning.city.search_grid`
        at ``camera.search_spacing_m``), also the shared circle's ground points
        and the ground the idle circle of a plan without targets is chosen for.
    """

    los: LineOfSight
    search_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @staticmethod
    def from_scenario(scenario: Scenario) -> PlanningContext:
        cam = scenario.camera
        search = search_grid(scenario.buildings, scenario.area, cam.search_spacing_m)
        search.setflags(write=False)
        return PlanningContext(
            los=LineOfSight.from_buildings(
                scenario.buildings, mesh=scenario.city_mesh, backend=scenario.line_of_sight_backend
            ),
            search_xy=search,
        )


def previous_targets(plan: Plan | None) -> dict[int, frozenset[int]] | None:
    """Each vehicle's group, as target ids, in a previous plan (for assignment stability)."""
    if plan is None or plan.assignment is None:
        return None
    members = {g.id: frozenset(g.target_ids) for g in plan.grouping.groups}
    return {a.vehicle_id: members.get(a.group_id, frozenset()) for a in plan.assignment.assignments}


def build_plan(
    tracks: Tracks,
    vehicles: Sequence[VehicleState],
    scenario: Scenario,
    *,
    rng: np.random.Generator,
    clock: Clock,
    context: PlanningContext | None = None,
    previous: Plan | None = None,
    flavours: Mapping[int, str] | None = None,
    flown_shared: LoiterKey | None = None,
) -> Plan:
    """Run the pipeline once.

    Parameters
    ----------
    tracks : Tracks
        Every known target; only those inside ``scenario.area`` are planned for
        (the paper's "inside X").
    vehicles : sequence of VehicleState
        The aircraft to plan for (may be empty: groups and circles only).
    scenario : Scenario
        City, airframe, camera and planner settings.
    rng : numpy.random.Generator
        All randomness of the run.
    clock : callable returning seconds
        Used only to fill ``Plan.timing_ms``.
    context : PlanningContext, optional
        Reused line-of-sight engine; built from the scenario when omitted.
    previous : Plan, optional
        The last plan, so that vehicles keep continuing groups (hysteresis).
    flavours : mapping of vehicle id to ``ardupilot`` / ``px4``, optional
        Mission flavour per vehicle (from telemetry); default
        ``VehicleState.flavour``.
    flown_shared : (east m, north m, radius m, direction), optional
        A circle every vehicle already flies (a restarted daemon's adopted
        missions), kept like a previous plan's shared circle when ``previous``
        has none.

    Returns
    -------
    Plan
    """
    t_start = clock()
    planner = scenario.planner
    ctx = context or PlanningContext.from_scenario(scenario)
    inside = scenario.area.contains(tracks.positions_m)
    planned = tracks.subset(inside)
    warnings: list[str] = []
    timing: dict[str, float] = {}

    n_groups = planner.groups
    if vehicles and len(vehicles) < n_groups:
        warnings.append(
            f"planner.groups is {n_groups} but only {len(vehicles)} vehicle(s) are available: "
            f"planning {len(vehicles)} group(s)"
        )
        n_groups = len(vehicles)

    t0 = clock()
    grouping = group_targets(planned.positions_m, n_groups, rng=rng, ids=planned.ids, settings=planner.grouping)
    timing["grouping"] = 1e3 * (clock() - t0)
    if grouping.stop_reason == "fewer_targets_than_groups":
        warnings.append(
            f"only {len(planned)} target(s) inside the area for {n_groups} groups: planned {len(grouping.groups)} group(s)"
        )
    elif grouping.stop_reason == "no_positive_split":
        warnings.append(f"stopped at {len(grouping.groups)} of {n_groups} groups: no further split raises modularity")

    t0 = clock()
    if grouping.groups:
        loiter = plan_circles(
            grouping.groups,
            planned.positions_m,
            los=ctx.los,
            airframe=scenario.airframe,
            camera=scenario.camera,
            area=scenario.area,
            rng=rng,
            buildings=scenario.buildings,
            settings=planner.loiter,
            threads=planner.threads,
        )
        circles = loiter.circles
        overlaps = loiter.overlaps
        warnings.extend(loiter.warnings)
        chosen = _layout(circles, planned, vehicles, scenario, ctx, previous, flown_shared)
        if chosen.kind == "shared" and scenario.geofence is not None:
            [fit], _ = clip_circles(chosen.circles, scenario.geofence)
            if fit.circle is None or fit.message:
                warnings.append("the shared circle does not fit inside the geofence as it is: one circle per group")
                chosen = replace(chosen, kind="groups", circles=circles)
        layout_kind = chosen.kind
        if chosen.kind == "shared":
            circles, overlaps = chosen.circles, ()
        warnings.extend(
            f"loiter circles of groups {o.groups[0]} and {o.groups[1]} overlap (centres {o.distance_m:.0f} m apart)"
            for o in overlaps
        )
    else:
        idle = _idle_circle(scenario, ctx, vehicles)
        circles = (idle,)
        overlaps = ()
        layout_kind = "groups"
        warnings.append(
            "no targets inside the area: every vehicle loiters on the idle circle "
            f"(centre {idle.center_m[0]:.0f}, {idle.center_m[1]:.0f} m, radius {idle.radius_m:.0f} m), "
            "the stand-off circle that sees most of the area's ground"
            if vehicles else "no targets inside the area: every vehicle loiters over the area's centre"
        )
    fence = scenario.geofence
    refused: set[int] = set()
    if fence is not None:
        circles, refused_groups = _fence_circles(circles, fence, grouping, planned, ctx, scenario, warnings)
    else:
        refused_groups = set()
    timing["circles"] = 1e3 * (clock() - t0)

    assignment = None
    safety = None
    transitions: tuple[Transition, ...] = ()
    missions: dict[int, tuple[MissionItem, ...]] = {}
    timing["assignment"] = timing["transitions"] = timing["missions"] = 0.0
    if vehicles:
        group_ids = [c.group for c in circles]
        members = {g.id: g.target_ids for g in grouping.groups}
        members[SHARED_GROUP] = tuple(int(i) for i in planned.ids)
        t0 = clock()

        def assign(circles: tuple[LoiterCircle, ...]) -> AssignmentResult:
            return assign_groups(
                vehicles,
                group_ids,
                circles,
                [members.get(gid, ()) for gid in group_ids],
                scenario.airframe,
                previous=previous_targets(previous),
                settings=planner.assignment,
                speed_m_s=planner.transition.speed_m_s,
                winds_m_s=[vehicle_wind(v, planner) for v in vehicles],
                phase_keeping=planner.loiter.phase_keeping,
            )

        assignment = assign(circles)
        circles, assignment, refused_grown = _fit_circles_to_fleet(
            circles, assignment, assign, vehicles, grouping, planned, ctx, scenario, warnings
        )
        refused_groups = refused_groups | refused_grown
        timing["assignment"] = 1e3 * (clock() - t0)
        warnings.extend(assignment.warnings)

        circle_of = {c.group: c for c in circles}
        by_id = {v.id: v for v in vehicles}
        t0 = clock()
        transitions = tuple(
            plan_transition(
                by_id[a.vehicle_id],
                circle_of[a.group_id],
                by_id[a.vehicle_id].airframe or scenario.airframe,
                planner.transition,
                join_angle_rad=a.join_angle_rad,
                wind_m_s=vehicle_wind(by_id[a.vehicle_id], planner),
            )
            for a in assignment.assignments
        )
        if planner.transition.method == "tree" and any(not calm(vehicle_wind(v, planner)) for v in vehicles):
            warnings.append("transition.method tree plans in calm air: the wind is ignored on the transitions "
                            "(dubins plans in the wind)")
        timing["transitions"] = 1e3 * (clock() - t0)
        for tr in transitions:
            if not tr.converged:
                warnings.append(f"vehicle {tr.vehicle_id}: the {tr.method} transition did not reach its circle")

        t0 = clock()
        safety = _separate(assignment.assignments, transitions, circle_of, by_id, scenario, planned, grouping, ctx, layout_kind, warnings,
                           flying=_flying(previous))
        transitions = safety.transitions
        circles = tuple(safety.circles.get(c.group, c) for c in circles)
        refused |= safety.refused
        timing["separation"] = 1e3 * (clock() - t0)

        t0 = clock()
        for a, tr in zip(assignment.assignments, transitions, strict=True):
            if a.group_id in refused_groups:
                refused.add(a.vehicle_id)
                continue
            if a.vehicle_id in refused:
                continue
            flavour = (flavours or {}).get(a.vehicle_id, by_id[a.vehicle_id].flavour)
            items = build_mission(
                tr,
                replace(circle_of[a.group_id], altitude_m=safety.altitudes_m[a.vehicle_id]),
                scenario.origin,
                flavour,  # type: ignore[arg-type]
                landing=planner.landing,
                settings=planner.missions,
            )
            if fence is not None:
                items = _fence_mission(items, fence, scenario, a.vehicle_id, warnings)
            if items is None:
                refused.add(a.vehicle_id)
                continue
            missions[a.vehicle_id] = items
        timing["missions"] = 1e3 * (clock() - t0)
        for vid in sorted(refused - safety.refused):
            warnings.append(f"vehicle {vid}: no mission uploaded (it would break the geofence); it keeps its current one")

    timing["total"] = 1e3 * (clock() - t_start)
    return Plan(
        grouping=grouping,
        tracks=planned,
        outside_ids=tuple(int(i) for i in tracks.ids[~inside]),
        circles=tuple(circles),
        overlaps=tuple(overlaps),
        assignment=assignment,
        transitions=transitions,
        missions=missions,
        timing_ms=timing,
        warnings=tuple(warnings),
        layout=layout_kind,
        altitudes_m=dict(safety.altitudes_m) if safety is not None else {},
        separation=safety.report if safety is not None else None,
    )


def _layout(
    circles: tuple[LoiterCircle, ...],
    planned: Tracks,
    vehicles: Sequence[VehicleState],
    scenario: Scenario,
    ctx: PlanningContext,
    previous: Plan | None,
    flown_shared: LoiterKey | None,
) -> FleetLayout:
    """The fleet layout (:mod:`.layout`) over the planned targets on free ground."""
    settings = scenario.planner.loiter
    if not vehicles:  # nobody to fly a shared circle: the groups' circles, as a preview
        return FleetLayout(kind="groups", circles=circles, visibility_groups=None, visibility_shared=None)
    n = len(vehicles)
    xy = planned.positions_m
    if len(scenario.buildings) and len(xy):
        xy = xy[buildings_containing(scenario.buildings, xy) < 0]
    prev = None
    if previous is not None and previous.layout == "shared":
        prev = next((c for c in previous.circles if c.group == SHARED_GROUP), None)
    elif previous is not None and len(previous.circles) == 1 and previous.circles[0].group == NO_TARGETS_GROUP:
        prev = replace(previous.circles[0], group=SHARED_GROUP)  # the idle ring is kept as a shared circle would be
    airframe = _fleet_airframe(scenario, vehicles)
    if prev is None and flown_shared is not None:
        e, n_m, radius, direction = flown_shared[:4]
        prev = replace(
            _area_centre_circle(scenario), group=SHARED_GROUP, center_m=(float(e), float(n_m)), radius_m=float(radius),
            direction=direction,  # type: ignore[arg-type]
        )
    return choose_layout(
        circles, xy, n, los=ctx.los, airframe=airframe, camera=scenario.camera,
        flight_area=loiter_flight_area(scenario.area, airframe.turn_radius_min_m, settings), settings=settings,
        obstacles=[scenario.buildings[i] for i in tall_buildings(scenario.buildings, airframe.altitude_m)],
        previous_shared=prev, ground_m=ctx.search_xy,
    )


def _fence_circles(
    circles: tuple[LoiterCircle, ...] | Sequence[LoiterCircle],
    fence: Geofence,
    grouping: Grouping,
    planned: Tracks,
    ctx: PlanningContext,
    scenario: Scenario,
    warnings: list[str],
) -> tuple[tuple[LoiterCircle, ...], set[int]]:
    """Keep every circle inside the fence: move it (``clip``) or refuse its group."""
    results, _ = clip_circles(circles, fence)
    out: list[LoiterCircle] = []
    refused: set[int] = set()
    members = {g.id: list(g.members) for g in grouping.groups}
    for original, res in zip(circles, results, strict=True):
        if res.circle is None:
            warnings.append(f"group {group_label(original.group)}: no loiter circle fits inside the geofence: not planned")
            refused.add(original.group)
            out.append(original)
            continue
        if res.message:
            if scenario.planner.fence.action == "refuse":
                warnings.append(f"group {group_label(original.group)}: {res.message}; refused (planner.geofence.action: refuse)")
                refused.add(original.group)
                out.append(original)
                continue
            warnings.append(f"group {group_label(original.group)}: {res.message}")
            out.append(_rescored(res.circle, members, planned, ctx, scenario))  # the moved centre's visibility
        else:
            out.append(original)
    return tuple(out), refused


def _rescored(
    c: LoiterCircle, members: Mapping[int, Sequence[int]], planned: Tracks, ctx: PlanningContext, scenario: Scenario
) -> LoiterCircle:
    """A group's circle with its visibility and mean slant range recomputed (for its own centre, radius and altitude)."""
    idx = list(members.get(c.group, ()))
    if not idx:
        return c
    a = scenario.airframe
    if (c.radius_m, c.altitude_m) != (a.turn_radius_min_m, a.altitude_m):
        a = replace(a, turn_radius_min_m=c.radius_m, altitude_m=c.altitude_m)
    samples = scenario.planner.loiter.samples
    v = circle_visibility(np.array([c.center_m]), planned.positions_m[idx], los=ctx.los, airframe=a,
                          camera=scenario.camera, samples=samples, aim_m=c.aim_m)
    slant = mean_slant_range(c.center_m, c.radius_m, c.altitude_m, planned.positions_m[idx], samples=samples)
    return replace(c, visibility=float(v[0]), mean_slant_range_m=slant)


def _fit_circles_to_fleet(
    circles: tuple[LoiterCircle, ...],
    assignment: AssignmentResult,
    assign: Callable[[tuple[LoiterCircle, ...]], AssignmentResult],
    vehicles: Sequence[VehicleState],
    grouping: Grouping,
    planned: Tracks,
    ctx: PlanningContext,
    scenario: Scenario,
    warnings: list[str],
) -> tuple[tuple[LoiterCircle, ...], AssignmentResult, set[int]]:
    """Grow every circle to the minimum turn radius of the aircraft assigned to it (a mixed fleet).

    Circles are planned, before assignment, at the scenario's
    ``airframe.turn_radius_min_m``; an aircraft with its own, wider, minimum
    cannot fly such a circle.  Each circle whose radius is below the largest
    minimum of the aircraft assigned to it is grown to it about the same
    centre, its visibility recomputed, checked against the geofence again
    (``_fence_circles``) and against the buildings at its altitude (a warning),
    and the assignment is made again with the grown circles (its transition
    times and loiter phases depend on the radius).  Radii only grow, to one of
    the fleet's minima, so this ends; a fleet of one airframe returns its
    input unchanged.

    Returns
    -------
    circles : tuple of LoiterCircle
    assignment : AssignmentResult
        Made with the returned circles.
    refused : set of int
        Groups whose grown circle no longer fits inside the geofence.
    """
    default = scenario.airframe
    rho_of = {v.id: float((v.airframe or default).turn_radius_min_m) for v in vehicles}
    members = {g.id: list(g.members) for g in grouping.groups}
    refused: set[int] = set()
    for _ in range(len(circles) * len(set(rho_of.values())) + 1):
        need: dict[int, tuple[float, int]] = {}  # group -> (largest minimum assigned, its vehicle)
        for a in assignment.assignments:
            need[a.group_id] = max(need.get(a.group_id, (0.0, 0)), (rho_of[a.vehicle_id], a.vehicle_id))
        grow = [i for i, c in enumerate(circles) if need.get(c.group, (0.0, 0))[0] > c.radius_m * (1.0 + 1e-12)]
        if not grow:
            break
        out = list(circles)
        for i in grow:
            c = circles[i]
            r, vid = need[c.group]
            grown = _rescored(replace(c, radius_m=r), members, planned, ctx, scenario)
            warnings.append(
                f"{circle_name(c.group)}: radius grown from {c.radius_m:.0f} m to {r:.0f} m, the minimum turn radius of "
                f"vehicle {vid} assigned to it (visibility {c.visibility:.3f} -> {grown.visibility:.3f})"
            )
            tall = [scenario.buildings[j] for j in tall_buildings(scenario.buildings, grown.altitude_m)]
            if tall and not Keepout(tall, r).ok(np.array([grown.center_m]))[0]:
                names = ", ".join(b.name for b, hit in zip(tall, Keepout(tall, r).hits(np.array([grown.center_m]))[0],
                                                           strict=True) if hit)
                warnings.append(f"{circle_name(c.group)}: grown to {r:.0f} m it passes over buildings that reach its "
                                f"altitude ({grown.altitude_m:g} m): {names}")
            out[i] = grown
        if scenario.geofence is not None:
            fenced, bad = _fence_circles([out[i] for i in grow], scenario.geofence, grouping, planned, ctx, scenario, warnings)
            for i, c in zip(grow, fenced, strict=True):
                out[i] = c
            refused |= bad
        circles = tuple(out)
        assignment = assign(circles)
    return circles, assignment, refused


def _fence_mission(
    items: tuple[MissionItem, ...], fence: Geofence, scenario: Scenario, vehicle_id: int, warnings: list[str]
) -> tuple[MissionItem, ...] | None:
    """The last check before a mission leaves the planner (``clip`` drops waypoints outside)."""
    problems = check_mission(items, fence, origin=scenario.origin, vehicle_id=vehicle_id)
    if not problems:
        return items
    for pr in problems:
        warnings.append(pr.message)
    bad = {pr.seq for pr in problems}
    # only transition waypoints may be dropped: not PX4's landing approach after the loiter
    loiter_seq = next((it.seq for it in items if it.command == MAV_CMD_NAV_LOITER_UNLIM), len(items))
    fatal = any(pr.kind != "item" or items[pr.seq].command != MAV_CMD_NAV_WAYPOINT or pr.seq > loiter_seq for pr in problems)
    if fatal or scenario.planner.fence.action == "refuse":
        return None
    kept = [it for it in items if it.seq not in bad]
    warnings.append(f"vehicle {vehicle_id}: dropped {len(bad)} transition waypoint(s) outside the geofence")
    return tuple(replace(it, seq=i) for i, it in enumerate(kept))


def _fleet_airframe(scenario: Scenario, vehicles: Sequence[VehicleState]) -> Airframe:
    """The airframe a circle flown by the whole fleet is planned for: a mixed fleet's widest turner flies it too."""
    airframe = scenario.airframe
    widest = max(float((v.airframe or airframe).turn_radius_min_m) for v in vehicles)
    return airframe if widest == airframe.turn_radius_min_m else replace(airframe, turn_radius_min_m=widest)


def _idle_circle(scenario: Scenario, ctx: PlanningContext, vehicles: Sequence[VehicleState]) -> LoiterCircle:
    """The circle of a plan without targets: the shared circle (:func:`.layout.shared_circle`) of the area's free
    ground (the search grid) for the fleet, as if targets stood everywhere, so that the fleet waits where the
    first tracks are best seen, clear of tall buildings and with room for a layer each; over the area's centre
    when there is no vehicle or no free ground."""
    ground = ctx.search_xy
    if not vehicles or len(ground) == 0:
        return _area_centre_circle(scenario)
    airframe = _fleet_airframe(scenario, vehicles)
    settings = scenario.planner.loiter
    ring = shared_circle(
        ground, len(vehicles), los=ctx.los, airframe=airframe, camera=scenario.camera,
        flight_area=loiter_flight_area(scenario.area, airframe.turn_radius_min_m, settings), settings=settings,
        obstacles=[scenario.buildings[i] for i in tall_buildings(scenario.buildings, airframe.altitude_m)],
    )
    return replace(ring, group=NO_TARGETS_GROUP, altitude_m=scenario.airframe.altitude_m, visibility=0.0,
                   visibility_centroid=0.0, mean_slant_range_m=float("nan"), n_targets=0)


def _area_centre_circle(scenario: Scenario) -> LoiterCircle:
    """A minimum-radius circle over the area's centre, for a plan without targets."""
    c = scenario.area.center_m
    return LoiterCircle(
        group=NO_TARGETS_GROUP,
        center_m=c,
        radius_m=scenario.airframe.turn_radius_min_m,
        altitude_m=scenario.airframe.altitude_m,
        direction=scenario.planner.loiter.direction,
        visibility=0.0,
        visibility_centroid=0.0,
        visibility_paper=None,
        center_paper_m=None,
        mean_slant_range_m=float("nan"),  # no targets: no slant range (null in the plan JSON)
        aim_m=c,
        n_targets=0,
        evaluations=0,
    )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Safety:
    """What :func:`_separate` decided: altitudes, re-planned transitions, refused missions."""

    altitudes_m: dict[int, float]
    transitions: tuple[Transition, ...]
    circles: dict[int, LoiterCircle]
    refused: set[int]
    report: SeparationReport


_NEAR_S = 100.0  # the weight of a pair's closest predicted approach, in seconds near, when layers are shared
_STAYING_S = 1.0  # a transition this short: the aircraft flies on round its circle
_AROUND_ANGLES = 16  # join points tried round a circle when a transition must go round a tall building


def _airframe(vehicle: VehicleState, scenario: Scenario) -> Airframe:
    return vehicle.airframe or scenario.airframe


def _separate(
    assignments: Sequence[Any],
    transitions: tuple[Transition, ...],
    circle_of: Mapping[int, LoiterCircle],
    by_id: Mapping[int, VehicleState],
    scenario: Scenario,
    planned: Tracks,
    grouping: Grouping,
    ctx: PlanningContext,
    layout_kind: str,
    warnings: list[str],
    flying: Mapping[int, tuple[LoiterCircle, tuple[int, int] | None]] | None = None,
) -> _Safety:
    """Clearance over buildings, altitude layers and the separation check (:mod:`.separation`).

    ``flying``: the circle (at its altitude) and shared slot of the mission each aircraft flies now
    (:func:`_flying`, the previous plan's); an aircraft that keeps its current mission is predicted on
    it, onto its circle and round it, and without one flying on as it is.

    Each leg's floor is the tallest building under it plus ``planner.clearance_m``
    (:mod:`.clearance`); a transition whose floor is above its aircraft's envelope
    is planned again to another join point of its circle (round the building);
    a circle that cannot be cleared, or a transition with no clear join point,
    refuses that vehicle's mission.  The layers then give each aircraft its own
    altitude at or above its floor; the predicted paths of every pair are
    checked, and a vehicle in a conflict the layers do not resolve gets no
    mission (the later id of the pair keeps its current one).
    """
    planner = scenario.planner
    sep = planner.separation
    fence = scenario.geofence
    vids = [a.vehicle_id for a in assignments]
    vehicles = [by_id[v] for v in vids]
    frames = [_airframe(v, scenario) for v in vehicles]
    refused: set[int] = set()
    new_transitions = list(transitions)
    buildings = grown_footprints(scenario.buildings, planner.clearance_lateral_m) if len(scenario.buildings) else ()
    envelopes = np.array([[af.altitude_min_m, af.altitude_m] for af in frames], dtype=float).reshape(-1, 2)
    grid = layer_grid(envelopes, sep.vertical_m) if sep.layers else np.unique(envelopes[:, 1])[::-1]
    # an aircraft holding a layer within altitude_tolerance_m is on it (19.5 m from its neighbour's is 20 m apart)
    current = _on_layers(np.array([v.alt_m for v in vehicles], dtype=float), grid, sep.altitude_tolerance_m)
    circle_floors = np.full(len(vids), -np.inf)
    allowed = np.ones((len(vids), len(grid)), dtype=bool)

    def clears(i: int, tr: Transition) -> np.ndarray:
        """The layers vehicle ``i`` may fly with transition ``tr``: inside its envelope, clear on the way and on its circle."""
        env = envelopes[i]
        ok = (grid >= env[0] - 1e-6) & (grid <= env[1] + 1e-6) & (grid >= circle_floors[i] - 1e-6)
        if len(buildings) and ok.any():
            if current[i] >= env[0] - 1.0:  # clear at the altitudes flown on the way, from here to the layer
                ok &= transition_clears(tr.states, float(current[i]), grid, buildings, planner.clearance_m,
                                        climb_rate_m_s=sep.climb_rate_m_s)
            else:  # below its envelope (taking off, climbing out; the take-off item climbs first): at the layer
                ok &= grid >= leg_floor_m(tr.states[:, 1:3], buildings, planner.clearance_m) - 1e-6
        return ok

    if len(buildings):
        circle_floors = leg_floors_m([circle_path_m(circle_of[a.group_id], 5.0) for a in assignments], buildings,
                                     planner.clearance_m)
    for i, (a, v, af) in enumerate(zip(assignments, vehicles, frames, strict=True)):
        circle = circle_of[a.group_id]
        top = af.altitude_m
        if circle_floors[i] > top:
            warnings.append(
                f"vehicle {v.id}: its loiter circle passes {circle_floors[i] - planner.clearance_m:.0f} m buildings, higher "
                f"than {top:g} m less the {planner.clearance_m:g} m clearance: no mission uploaded"
            )
            refused.add(v.id)
            allowed[i] = False
            continue
        if fence is not None and not _inside(fence, new_transitions[i]):
            # its waypoints outside would be dropped from the mission, and the path flown would not be the one judged
            inside = _round_buildings(v, circle, af, lambda t, i=i: _inside(fence, t) and bool(clears(i, t).any()), planner)
            if inside is not None:
                warnings.append(
                    f"vehicle {v.id}: transition planned to another join point of its circle to stay inside the geofence "
                    f"({num(inside.join_time_s - new_transitions[i].join_time_s, '+.0f')} s to join)"
                )
                new_transitions[i] = inside
        allowed[i] = clears(i, new_transitions[i])
        if allowed[i].any():
            continue
        tr = new_transitions[i]
        best = _round_buildings(v, circle, af, lambda t, i=i: clears(i, t).any(), planner)
        if best is None:
            warnings.append(
                f"vehicle {v.id}: every transition onto its circle passes buildings higher than {top:g} m less the "
                f"{planner.clearance_m:g} m clearance: no mission uploaded"
            )
            refused.add(v.id)
            continue
        warnings.append(
            f"vehicle {v.id}: transition planned round a "
            f"{leg_floor_m(tr.states[:, 1:3], buildings, planner.clearance_m) - planner.clearance_m:.0f} m building "
            f"({num(best.join_time_s - tr.join_time_s, '+.0f')} s to join)"
        )
        new_transitions[i] = best
        allowed[i] = clears(i, best)
    loitering = np.array([_loitering(v, circle_of[a.group_id]) for a, v in zip(assignments, vehicles, strict=True)], dtype=bool)
    requests = np.array([np.nan if v.altitude_request_m is None else v.altitude_request_m for v in vehicles], dtype=float)
    reach = sep.horizontal_m + sep.share_layer_margin_m
    positions = np.array([v.position_m for v in vehicles], dtype=float).reshape(-1, 2)
    calm_air = np.array([calm(vehicle_wind(v, planner)) for v in vehicles], dtype=bool)
    close_now = np.hypot(*(positions[:, None] - positions[None, :]).transpose(2, 0, 1)) < reach
    layers = None
    for attempt in range(2):
        apart, near_s = _apart(new_transitions, [circle_of[a.group_id] for a in assignments], assignments, loitering, sep,
                               reach, positions, calm_air)
        if not sep.layers:
            break
        layers = altitude_layers(vids, current, envelopes, spacing_m=sep.vertical_m, requests_m=requests, apart=apart,
                                 allowed=allowed, near_s=near_s, close_now=close_now)
        if attempt or not layers.shared or not len(buildings):
            break
        # a neighbour on its layer because buildings on its transition rule out the free ones: round them
        moved = False
        for vid in sorted({v for pair in layers.shared for v in pair}):
            i = vids.index(vid)
            if vid in refused:
                continue
            others = [j for j in range(len(vids)) if j != i and not apart[i, j]]
            free = np.array([all(abs(L - layers.altitudes_m[j]) >= sep.vertical_m - 1e-6 for j in others) for L in grid])
            env = envelopes[i]
            free &= (grid >= env[0] - 1e-6) & (grid <= env[1] + 1e-6) & (grid >= circle_floors[i] - 1e-6)
            if not free.any():
                continue
            best = _round_buildings(vehicles[i], circle_of[assignments[i].group_id], frames[i],
                                    lambda t, i=i, free=free: bool((clears(i, t) & free).any()), planner)
            if best is not None:
                warnings.append(
                    f"vehicle {vid}: transition planned round buildings to fly a layer of its own "
                    f"({num(best.join_time_s - new_transitions[i].join_time_s, '+.0f')} s to join)"
                )
                new_transitions[i] = best
                allowed[i] = clears(i, best)
                moved = True
        if not moved:
            break
    if layers is not None:
        alts = layers.altitudes_m
        for vid in layers.unmet:
            i = vids.index(vid)
            warnings.append(
                f"vehicle {vid}: no altitude layer clears the buildings under its legs by planner.clearance_m: "
                f"it flies at {alts[i]:g} m"
            )
        for pair in layers.crossing:
            warnings.append(
                f"vehicles {pair[0]} and {pair[1]} are within {reach:g} m of each other and one climbs or descends through "
                f"the other's layer ({alts[vids.index(pair[0])]:g} and {alts[vids.index(pair[1])]:g} m)"
            )
        for pair in layers.shared:
            warnings.append(
                f"vehicles {pair[0]} and {pair[1]} come within {reach:g} m of each other but fly less than "
                f"{sep.vertical_m:g} m apart in altitude ({alts[vids.index(pair[0])]:g} and {alts[vids.index(pair[1])]:g} m; "
                f"too few layers between airframe.altitude_min_m and altitude_m, or buildings under their legs)"
            )
    else:
        alts = envelopes[:, 1].copy()
    altitudes = {v: float(alts[i]) for i, v in enumerate(vids)}

    # a group circle flown by one aircraft is judged at that aircraft's altitude
    circles: dict[int, LoiterCircle] = {}
    if layout_kind != "shared":
        members = {g.id: list(g.members) for g in grouping.groups}
        for a in assignments:
            c = circle_of[a.group_id]
            alt = altitudes[a.vehicle_id]
            if abs(alt - c.altitude_m) < 1e-9 or a.group_id in circles:
                continue
            c = replace(c, altitude_m=alt)
            idx = members.get(c.group)
            if idx and c.n_targets:
                af = replace(_airframe(by_id[a.vehicle_id], scenario), altitude_m=alt, turn_radius_min_m=c.radius_m)
                centroid = next(g.centroid_m for g in grouping.groups if g.id == c.group)
                v = circle_visibility(np.array([c.center_m, centroid]), planned.positions_m[idx], los=ctx.los, airframe=af,
                                      camera=scenario.camera, samples=planner.loiter.samples, aim_m=c.aim_m)
                slant = mean_slant_range(c.center_m, c.radius_m, alt, planned.positions_m[idx], samples=planner.loiter.samples)
                c = replace(c, visibility=float(v[0]), visibility_centroid=float(v[1]), mean_slant_range_m=slant)
            circles[a.group_id] = c

    flown = [replace(circles.get(a.group_id, circle_of[a.group_id]), altitude_m=altitudes[a.vehicle_id]) for a in assignments]
    starts = current
    loiter_slots = [(a.slot, a.n_sharing) if a.n_sharing > 1 else None for a in assignments]

    loitering_close: set[tuple[int, int]] = set()

    flying = flying or {}
    kept_paths: dict[int, Transition] = {}

    def kept_transition(k: int) -> Transition:
        """The path of vehicle ``k`` on the mission it flies now: onto its current circle (then round it)."""
        if k not in kept_paths:
            kept_paths[k] = plan_transition(vehicles[k], flying[vehicles[k].id][0], frames[k], planner.transition,
                                            wind_m_s=vehicle_wind(vehicles[k], planner))
        return kept_paths[k]

    def paths_of(trs: Sequence[Transition], kept: frozenset[int]) -> Any:
        """The predicted paths; ``kept``: indices of vehicles that keep their current missions: on the circle of the
        mission they fly (``flying``), or flying on as they are when it is not known."""
        paths = predict_paths(trs, flown, starts, alts, climb_rate_m_s=sep.climb_rate_m_s, sample_period_s=sep.sample_period_s)
        if kept:
            xyz = paths.xyz_m.copy()
            for k in kept:
                v = vehicles[k]
                if v.id in flying:
                    own = predict_paths([kept_transition(k)], [flying[v.id][0]], starts[k:k + 1], starts[k:k + 1],
                                        climb_rate_m_s=sep.climb_rate_m_s, sample_period_s=sep.sample_period_s,
                                        horizon_s=float(paths.t_s[-1]))
                    xyz[k] = own.xyz_m[0, : xyz.shape[1]]
                    continue
                xyz[k, :, 0] = v.position_m[0] + v.speed_m_s * math.cos(v.course_rad) * paths.t_s
                xyz[k, :, 1] = v.position_m[1] + v.speed_m_s * math.sin(v.course_rad) * paths.t_s
                xyz[k, :, 2] = starts[k]
            paths = replace(paths, xyz_m=xyz)
        return paths

    def judge(trs: Sequence[Transition], kept: frozenset[int] = frozenset(), of: int | None = None) -> SeparationReport:
        """The predicted separation of these transitions; loiters on one layer closer than the minimum are conflicts.

        ``kept``: indices of vehicles that keep their current missions instead, taken as flying on as they are;
        ``of``: only the pairs of this index."""
        loitering_close.clear()
        paths = paths_of(trs, kept)
        rep = check_separation(paths, horizontal_m=sep.horizontal_m, vertical_m=sep.vertical_m, of=of)
        # the minimum with a margin: flown by waypoints and phase keeping, climbing at their own rates, aircraft
        # stray from the paths predicted by tens of metres (measured in the Monte Carlo), so a pair predicted
        # inside horizontal_m + share_layer_margin_m while less than vertical_m apart is a conflict too
        wide = check_separation(paths, horizontal_m=sep.horizontal_m + sep.share_layer_margin_m, vertical_m=sep.vertical_m,
                                of=of)
        rep = replace(rep, pairs=tuple(
            replace(p, conflict_at_s=w.conflict_at_s) if p.conflict_at_s is None and w.conflict_at_s is not None else p
            for p, w in zip(rep.pairs, wide.pairs, strict=True)
        ))
        # loiters last beyond the lap predicted: on one layer, circles that come close meet sooner or later (a
        # vehicle keeping its current mission loiters on that mission's circle, at the altitude it flies)
        centers = np.array([c.center_m for c in flown], dtype=float)
        radii = np.array([c.radius_m for c in flown], dtype=float)
        z, slots = alts.copy(), list(loiter_slots)
        unknown = set()
        for k in kept:
            if vehicles[k].id in flying:
                c, slot = flying[vehicles[k].id]
                centers[k], radii[k], z[k], slots[k] = c.center_m, c.radius_m, starts[k], slot
            else:
                unknown.add(k)
        gaps = loiter_gaps_m(centers, radii, z, slots, vertical_m=sep.vertical_m)
        joined = {tr.vehicle_id: float(tr.join_time_s) for tr in trs}
        for k in kept:
            joined[vehicles[k].id] = float(kept_transition(k).join_time_s) if k not in unknown else 0.0
        pairs = []
        for p in rep.pairs:
            i, j = vids.index(p.vehicles[0]), vids.index(p.vehicles[1])
            if p.conflict_at_s is None and gaps[i, j] < sep.horizontal_m + sep.share_layer_margin_m and not {i, j} & unknown:
                loitering_close.add(p.vehicles)
                p = replace(p, conflict_at_s=max(joined[p.vehicles[0]], joined[p.vehicles[1]]),
                            min_horizontal_m=min(p.min_horizontal_m, float(gaps[i, j])))
            pairs.append(p)
        return replace(rep, pairs=tuple(pairs))

    kept = frozenset(vids.index(v) for v in refused)  # refused already (clearance): flying on as they are

    def involved(vid: int, trs: Sequence[Transition], kept_now: frozenset[int]) -> bool:
        return bool(judge(trs, kept_now, of=vids.index(vid)).conflicts)

    # a conflict the layers leave: one of the pair (the later id first) joins its circle another way round (the
    # quickest that clears the buildings at its layer and every other aircraft), or keeps its current mission if
    # that keeps clear; failing both, the shortest predicted loss of the three is flown
    for p in judge(new_transitions, kept).conflicts:
        if not any(q.vehicles == p.vehicles for q in judge(new_transitions, kept).conflicts):
            continue  # resolved by an earlier pair's change
        done = False
        for who in sorted(p.vehicles, reverse=True):
            i = vids.index(who)
            if i in kept:
                continue
            layer = int(np.argmin(np.abs(grid - alts[i])))
            best = None
            tries = [plan_transition(vehicles[i], circle_of[assignments[i].group_id], frames[i], planner.transition,
                                     join_angle_rad=float(phi), wind_m_s=vehicle_wind(vehicles[i], planner))
                     for phi in np.linspace(0.0, 2 * np.pi, _AROUND_ANGLES, endpoint=False)]
            # the quickest join that keeps clear: tried quickest first (ties in angle order), the first that passes
            for k in sorted(range(len(tries)), key=lambda k: float(tries[k].join_time_s)):
                tr = tries[k]
                if len(buildings) and not clears(i, tr)[layer]:
                    continue
                if fence is not None and not _inside(fence, tr):  # its waypoints outside would be dropped
                    continue
                trial = list(new_transitions)
                trial[i] = tr
                if not involved(who, trial, kept):
                    best = tr
                    break
            if best is not None:
                warnings.append(
                    f"vehicles {p.vehicles[0]} and {p.vehicles[1]}: predicted loss of separation in {p.conflict_at_s:.0f} s; "
                    f"vehicle {who} joins its circle another way round to keep clear "
                    f"({num(best.join_time_s - new_transitions[i].join_time_s, '+.0f')} s to join)"
                )
                new_transitions[i] = best
                done = True
                break
        if done:
            continue
        for who in sorted(p.vehicles, reverse=True):
            i = vids.index(who)
            if i not in kept and not involved(who, new_transitions, kept | {i}):
                warnings.append(
                    f"vehicles {p.vehicles[0]} and {p.vehicles[1]}: predicted loss of separation in {p.conflict_at_s:.0f} s "
                    f"(closest {p.min_horizontal_m:.0f} m horizontally): no mission uploaded to vehicle {who}; it keeps its "
                    f"current one"
                )
                kept = kept | {i}
                refused.add(who)
                done = True
                break
        if done:
            continue
        # no way clear: of the new missions and either aircraft keeping its current one, the shortest loss
        options = [(frozenset(), None)] + [(frozenset({vids.index(w)}), w) for w in sorted(p.vehicles, reverse=True)
                                           if vids.index(w) not in kept]
        losses = []
        for extra, who in options:
            q = next(q for q in judge(new_transitions, kept | extra).pairs if q.vehicles == p.vehicles)
            # loitering for ever on one layer closer than the minimum: they meet sooner or later
            forever = math.inf if p.vehicles in loitering_close else 0.0
            losses.append((q.loss_s + forever, who is not None, q, extra, who))
        loss, _, q, extra, who = min(losses, key=lambda x: (x[0], x[1]))
        if who is None:
            warnings.append(
                f"vehicles {p.vehicles[0]} and {p.vehicles[1]}: predicted loss of separation in {p.conflict_at_s:.0f} s "
                f"(closest {p.min_horizontal_m:.0f} m horizontally, {loss:.0f} s inside the minima): uploaded all the same, "
                f"either keeping its current mission would be longer inside"
            )
        else:
            warnings.append(
                f"vehicles {p.vehicles[0]} and {p.vehicles[1]}: predicted loss of separation in {p.conflict_at_s:.0f} s "
                f"(closest {p.min_horizontal_m:.0f} m horizontally): no mission uploaded to vehicle {who}; it keeps its "
                f"current one, the shortest loss ({loss:.0f} s inside the minima)"
            )
            kept = kept | extra
            refused.add(who)
    def parting(trs: Sequence[Transition], kept: frozenset[int]) -> SeparationReport:
        """The separation at ``horizontal_m`` plus the margin: how long pairs take to get that far apart."""
        return check_separation(paths_of(trs, kept), horizontal_m=sep.horizontal_m + sep.share_layer_margin_m,
                                vertical_m=sep.vertical_m)

    new_transitions = _part_soonest(new_transitions, judge, parting, kept, alts, vids, sep.vertical_m,
                                    lambda i, phi: plan_transition(vehicles[i], circle_of[assignments[i].group_id], frames[i],
                                                                   planner.transition, join_angle_rad=phi,
                                                                   wind_m_s=vehicle_wind(vehicles[i], planner)),
                                    lambda i, tr: ((fence is None or _inside(fence, tr))
                                                   and (not len(buildings) or bool(clears(i, tr)[int(np.argmin(np.abs(grid - alts[i])))]))),
                                    warnings)
    report = judge(new_transitions, kept)
    for pair in sorted(loitering_close):
        p = next(q for q in report.pairs if q.vehicles == pair)
        warnings.append(
            f"vehicles {pair[0]} and {pair[1]} would loiter {p.min_horizontal_m:.0f} m apart on one altitude layer "
            f"(less than {sep.horizontal_m:g} m)"
        )
    for p in report.pairs:
        if p.initial_loss_s > 0:
            warnings.append(
                f"vehicles {p.vehicles[0]} and {p.vehicles[1]} start inside the separation minima "
                f"({sep.horizontal_m:g} m horizontally, {sep.vertical_m:g} m vertically): predicted apart in {p.initial_loss_s:.0f} s"
            )
    return _Safety(altitudes_m=altitudes, transitions=tuple(new_transitions), circles=circles, refused=refused, report=report)


def _flying(previous: Plan | None) -> dict[int, tuple[LoiterCircle, tuple[int, int] | None]]:
    """The circle (at the altitude planned) and shared slot of each aircraft's mission in ``previous``: what an
    aircraft that keeps its current mission goes on flying."""
    if previous is None or previous.assignment is None:
        return {}
    circles = {c.group: c for c in previous.circles}
    out: dict[int, tuple[LoiterCircle, tuple[int, int] | None]] = {}
    for a in previous.assignment.assignments:
        c = circles.get(a.group_id)
        if c is None or a.vehicle_id not in previous.missions:
            continue
        alt = previous.altitudes_m.get(a.vehicle_id, c.altitude_m)
        out[a.vehicle_id] = (replace(c, altitude_m=alt), (a.slot, a.n_sharing) if a.n_sharing > 1 else None)
    return out


def _part_soonest(
    transitions: list[Transition], judge: Callable[..., SeparationReport], parting: Callable[..., SeparationReport],
    kept: frozenset[int], alts: np.ndarray, vids: Sequence[int], vertical_m: float,
    transition_at: Callable[[int, float], Transition], clear: Callable[[int, Transition], bool], warnings: list[str],
) -> list[Transition]:
    """Transitions that part aircraft starting inside the minima on one layer as soon as they can.

    More aircraft than layers (the paper's start: three aircraft 20 m apart, and
    buildings that rule out the lowest layer) leave a pair on one layer that only
    flying apart separates.  For each such pair, the later id first, every join
    point of its circle is tried (inside the geofence, clear of the buildings at
    its layer, no new conflict); the one kept parts the pair soonest by the minimum plus the
    margin (``parting``: flown paths stray from the predicted ones), then has the
    least predicted time inside the minima over all pairs, then joins soonest.
    """
    rep = judge(transitions, kept)
    for p in rep.pairs:
        a, b = vids.index(p.vehicles[0]), vids.index(p.vehicles[1])
        if p.initial_loss_s <= 0 or abs(alts[a] - alts[b]) >= vertical_m - 1e-6:
            continue

        def parted_s(trs: Sequence[Transition]) -> float:
            return next(q for q in parting(trs, kept).pairs if q.vehicles == p.vehicles).initial_loss_s

        rep = judge(transitions, kept)
        conflicts = {q.vehicles for q in rep.conflicts}
        now = (parted_s(transitions), sum(q.loss_s for q in rep.pairs))
        best: tuple[tuple[float, float, float], int, Transition] | None = None
        for i in (b, a) if vids[b] > vids[a] else (a, b):
            if i in kept:
                continue
            for phi in np.linspace(0.0, 2 * np.pi, _AROUND_ANGLES, endpoint=False):
                tr = transition_at(i, float(phi))
                trial = list(transitions)
                trial[i] = tr
                # the cheap test first: only a join that parts the pair no later is judged in full
                wide_s = parted_s(trial)
                if wide_s > now[0] or (best is not None and wide_s > best[0][0]):
                    continue
                trep = judge(trial, kept)
                key = (wide_s, sum(q.loss_s for q in trep.pairs), float(tr.join_time_s))
                if not (key[:2] < now and (best is None or key < best[0])):
                    continue
                if {q.vehicles for q in trep.conflicts} - conflicts or not clear(i, tr):
                    continue
                best = (key, i, tr)
        if best is not None:
            (wide_s, _, _), i, tr = best
            warnings.append(
                f"vehicles {p.vehicles[0]} and {p.vehicles[1]} start inside the separation minima on one altitude layer: "
                f"vehicle {vids[i]} joins its circle another way round to part sooner "
                f"(predicted well apart in {wide_s:.0f} s instead of {now[0]:.0f} s, "
                f"{num(tr.join_time_s - transitions[i].join_time_s, '+.0f')} s to join)"
            )
            transitions = list(transitions)
            transitions[i] = tr
    return transitions


def _on_layers(alt_m: np.ndarray, layers_m: np.ndarray, tolerance_m: float) -> np.ndarray:
    """(n,) float, m: each altitude, or the layer it holds within ``tolerance_m`` (``altitude_tolerance_m``)."""
    alt = np.asarray(alt_m, dtype=float).copy()
    if len(layers_m) and len(alt):
        gap = alt[:, None] - np.asarray(layers_m, dtype=float)[None, :]
        k = np.argmin(np.abs(gap), axis=1)
        near = np.abs(gap[np.arange(len(alt)), k]) <= tolerance_m
        alt[near] = np.asarray(layers_m, dtype=float)[k[near]]
    return alt


def _inside(fence: Geofence, tr: Transition) -> bool:
    """Whether a transition's whole path lies inside the geofence."""
    return bool(fence_contains(fence, tr.states[:, 1:3]).all())


def _round_buildings(
    vehicle: VehicleState, circle: LoiterCircle, airframe: Airframe, good: Callable[[Transition], bool], planner: Any
) -> Transition | None:
    """The quickest transition to another join point of the circle that ``good`` accepts (clear of the buildings), or None."""
    best = None
    for phi in np.linspace(0.0, 2 * np.pi, _AROUND_ANGLES, endpoint=False):
        tr = plan_transition(vehicle, circle, airframe, planner.transition, join_angle_rad=float(phi),
                             wind_m_s=vehicle_wind(vehicle, planner))
        if (best is None or tr.join_time_s < best.join_time_s) and good(tr):
            best = tr
    return best


def _loitering(vehicle: VehicleState, circle: LoiterCircle) -> bool:
    """Whether a vehicle already flies its circle (within phase keeping's ``ON_CIRCLE_M`` and ``ON_CIRCLE_RAD``)."""
    dx, dy = vehicle.position_m[0] - circle.center_m[0], vehicle.position_m[1] - circle.center_m[1]
    if abs(math.hypot(dx, dy) - circle.radius_m) > ON_CIRCLE_M:
        return False
    tangent = math.atan2(dy, dx) + (0.5 * math.pi if circle.direction == "ccw" else -0.5 * math.pi)
    return abs(math.remainder(vehicle.course_rad - tangent, 2.0 * math.pi)) <= ON_CIRCLE_RAD


def _apart(
    transitions: Sequence[Transition], circles: Sequence[LoiterCircle], assignments: Sequence[Any], loitering: np.ndarray,
    sep: Any, reach_m: float, positions_m: np.ndarray, calm_air: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(n, n) bool: pairs that may share an altitude layer; (n, n) s: how long each pair is predicted within ``reach_m``.

    Only aircraft already loitering (a transition is flown by waypoints, off
    the path predicted by tens of metres, and paths that cross are the rule):
    on circles of their own whose predicted paths and loiters keep ``reach_m``
    apart, with ``planner.separation.share_layers``; on one shared circle, with
    ``share_circle``, while phase keeping keeps them ``reach_m`` apart.  The
    time each pair is near decides which pair shares when the layers run out.
    """
    n = len(transitions)
    if n == 0:
        return np.zeros((0, 0), dtype=bool), np.zeros((0, 0))
    flat = [replace(c, altitude_m=0.0) for c in circles]
    plane = predict_paths(transitions, flat, np.zeros(n), np.zeros(n), climb_rate_m_s=sep.climb_rate_m_s,
                          sample_period_s=sep.sample_period_s)
    xy = plane.xyz_m[:, :, :2]
    dist = np.hypot(*(xy[:, None] - xy[None, :]).transpose(3, 0, 1, 2))
    closest = dist.min(axis=2)
    # how much a pair would mind sharing a layer: its seconds within reach, and how near it comes within twice
    # that (the paths flown stray from the predicted ones; a pair predicted just outside reach is not safe)
    near_s = (dist < reach_m).sum(axis=2) * sep.sample_period_s + _NEAR_S * np.clip(1.0 - closest / (2.0 * reach_m), 0.0, 1.0)
    gaps = loiter_gaps_m(np.array([c.center_m for c in flat], dtype=float).reshape(-1, 2),
                         np.array([c.radius_m for c in flat], dtype=float), np.zeros(n),
                         [(a.slot, a.n_sharing) if a.n_sharing > 1 else None for a in assignments], vertical_m=sep.vertical_m)
    group = np.array([a.group_id for a in assignments])
    apart = (closest >= reach_m) & (gaps >= reach_m) & loitering[:, None] & loitering[None, :]
    # not two of one circle: phase keeping changes their airspeeds by up to the envelope's width, and they close
    # on each other faster than one lap at one speed shows (measured in the Monte Carlo)
    apart &= group[:, None] != group[None, :]
    if not sep.share_layers:
        apart[:] = False
    if sep.share_circle:
        # loitering and staying on: a transition of its own (a detour to another phase) is not phase keeping
        staying = loitering & np.array([tr.join_time_s <= _STAYING_S for tr in transitions], dtype=bool)
        apart |= _phase_kept_apart(circles, assignments, staying, positions_m, calm_air, reach_m)
    return apart, near_s


def _phase_kept_apart(
    circles: Sequence[LoiterCircle], assignments: Sequence[Any], loitering: np.ndarray, positions_m: np.ndarray,
    calm_air: np.ndarray, reach_m: float,
) -> np.ndarray:
    """(n, n) bool: pairs loitering on one shared circle that phase keeping keeps ``reach_m`` apart or more.

    Only circles whose every aircraft is on it and flies on round it (phase
    keeping runs; ``loitering`` says which), in calm air
    (in wind the even spacing is in time, not in angle), with the lower bound
    of :func:`~.separation.phase_kept_gaps_m`.
    """
    n = len(assignments)
    apart = np.zeros((n, n), dtype=bool)
    by_group: dict[int, list[int]] = {}
    for i, a in enumerate(assignments):
        if a.n_sharing > 1:
            by_group.setdefault(a.group_id, []).append(i)
    for members in by_group.values():
        idx = np.array(members)
        if len(idx) != assignments[idx[0]].n_sharing or not loitering[idx].all() or not calm_air[idx].all():
            continue
        c = circles[idx[0]]
        d = positions_m[idx] - np.asarray(c.center_m, dtype=float)
        gaps = phase_kept_gaps_m(np.arctan2(d[:, 1], d[:, 0]), c.radius_m, ccw=c.direction == "ccw")
        apart[np.ix_(idx, idx)] = gaps >= reach_m
    np.fill_diagonal(apart, False)
    return apart
