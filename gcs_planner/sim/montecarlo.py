"""One map of the closed-loop Monte Carlo (issue 7, the paper's section 4).

Per map, everything drawn from the map's own seed
(``SeedSequence(run_seed, spawn_key=(map,))``, so results do not depend on how
maps are spread over workers):

* a random city (:func:`gcs_planner.planning.city.random_buildings`) in the
  operational area;
* a target population on free ground in the area grown by
  ``population_margin_m``, sized so that about ``targets_inside`` are inside
  (the paper's Figure 2: 424 of 1,000 inside); the targets move with the SITL
  world (:class:`sitl.world.World`: wandering, evasive ``hide`` policy), so they
  drift in and out of the area.  Their evasion is triggered as
  ``evasion_trigger`` says (``camera``, the default of the config's
  ``sitl.targets.evasion_trigger``: the camera model with the boresights the
  cameras have; ``nadir``: as if they looked straight down) and they hide as
  ``sitl.targets.hide_from`` says (default: from every aircraft they can see);
* the aircraft: :class:`sitl.sim.Simulation` without MAVLink links (its
  dynamics, guidance and autopilot), starting at the configured poses with
  random headings (the paper: "chosen randomly");
* the GMTI sensor, as ``sitl.gmti.model`` says: the legacy sensor
  (:class:`sitl.gmti.GmtiSensor`, track ids and full velocities, every second)
  or the radar (:class:`sitl.radar.GmtiRadar`: no ids, range rates, building
  shadows, the minimum detectable velocity, every ``revisit_s``); its reports
  are the only thing the planner sees.

Every scan goes through the feed's wire format (JSON lines,
:func:`gcs_planner.tracks.gmti.parse_line`, then
:func:`~gcs_planner.tracks.gmti.dwell_from_records`) into the multi-target
tracker (:class:`~gcs_planner.tracks.tracker.MultiTargetTracker`, the
config's ``tracks.tracker``) as in the daemon; every second the cameras are
pointed from its tracks predicted to now, and every ``regroup_period_s``
:func:`~gcs_planner.planning.pipeline.build_plan` plans from them.

Guidance ``mission``: each plan's mission (ArduPilot flavour) is validated
item by item as the SITL's mission server does (:func:`sitl.mission.item_from_message`),
installed, set to item 1 and flown in AUTO, for the aircraft whose circle
changed by the daemon's rule (:func:`~gcs_planner.planning.missions.loiter_changed`,
``daemon.circle_tolerance_m``); the others keep flying their mission, as
with the daemon.  Every second the phase keeping of shared circles
(:func:`~gcs_planner.planning.phasing.plan_speeds`) sets the airspeed demands
the daemon would send as DO_CHANGE_SPEED.  Guidance ``tree``: every ``dt``
the paper's tree search (:func:`~gcs_planner.planning.transition.tree_decision`)
picks a branch towards the assigned circle and its bank angle is commanded
(:meth:`sitl.sim.Simulation.command_roll`).  In both, the SITL limits banks to
the minimum turn radius at the current airspeed.

Cameras are pointed from the latest GMTI scan (the detections whose track
ids are in the vehicle's group): ``camera.boresight: centroid`` at their
centroid on the ground (the plan's centroid when none is detected),
``max_coverage`` by :func:`~gcs_planner.planning.camera.boresight_max_coverage`
(:func:`~gcs_planner.planning.camera.point_cameras`, as the demo points them).
With ``camera.gimbal.model: slew`` (the default) that choice is a command to
each aircraft's gimbal, sent every ``1 / camera.gimbal.command_rate_hz`` s
from the aircraft's position at that instant, held in between (yaw-locked, as
the daemon sends it), and the mount turns towards it at most
``slew_rate_deg_s`` inside its limits, in steps of 0.1 s
(:func:`~gcs_planner.planning.gimbal.slew`; commands are sent at the first
step at or after their instant); the cameras look along the
boresight so reached.  With ``ideal`` the cameras look along the choice itself,
made every second, at once and without limits (the behaviour before issue 14).

The metric, judged from ground truth every second with the camera model
(:func:`~gcs_planner.planning.camera.judge_visible`, the demo's judge too) and
the boresights the cameras have: the fraction of the targets inside the area
that some UAV's camera sees.  It is computed on the
float32 values exported, so anyone can recompute it from the exports alone
(:mod:`.export`).
"""

from __future__ import annotations

__all__ = ["MapResult", "StageClock", "map_seed_sequence", "run_map"]

import dataclasses
import io
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from gcs_planner.errors import GcsPlannerError
from gcs_planner.geo import course_rad_to_heading_deg
from gcs_planner.mavlink.link import mavlink2 as _m
from gcs_planner.model import Airframe, Area, Building, Gimbal, Plan, Tracks, VehicleState
from gcs_planner.scenario import Scenario
from gcs_planner.planning.city import random_buildings, sample_free_ground
from gcs_planner.planning.missions import LoiterKey, MissionItem, loiter_changed, loiter_key
from gcs_planner.planning.phasing import SPEED_STEP_M_S, plan_speeds
from gcs_planner.planning.wind import calm, ground_speed, vehicle_wind
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.planning.transition import build_tree, tree_decision
from gcs_planner.planning.camera import judge_visible, point_cameras
from gcs_planner.sim.metrics import SeparationMeasure, separation_measure
from gcs_planner.planning.gimbal import (
    GimbalCommand, attitude_boresight, command_from_boresight, initial_attitude, slew, vectors_from_pitch_yaw,
)
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.gmti import Detection, ScanEnd, dwell_from_records, parse_line, split_lines
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.autopilot import MODES
from sitl.dynamics import G_M_S2
from sitl.gmti import GmtiSensor, dwell_records, encode_records
from sitl.radar import GmtiRadar
from sitl.mission import item_from_message
from sitl.sim import GroundTruth, Simulation
from sitl.world import World

from .metrics import visible_fraction
from .settings import MonteCarloSettings

Clock = Callable[[], float]

STAGES = ("setup", "aircraft", "targets", "gmti", "planning", "camera", "judge", "export")
"""Stages timed per map (seconds of wall time in :attr:`MapResult.timing_s`)."""

_DOWN = np.array([0.0, 0.0, -1.0])
_MOUNT_STEP_S = 0.1  # the mounts turn in steps of 0.1 s (the heading changes by under a degree in one)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapResult:
    """What one map returns (picklable; files are written by the caller).

    Attributes
    ----------
    index : int
    t_s : (T,) float, s
    fraction : (T,) float
        Visible targets inside the area / targets inside the area (NaN when none is inside).
    n_inside : (T,) int
    mean : float
        Mean of ``fraction`` over the seconds.
    built_fraction : float
        Footprint area / operational area.
    n_targets : int
        Population size.
    timing_s : dict of str to float
        Wall time per stage (:data:`STAGES`).
    plan_timing_ms : dict of str to float
        ``build_plan``'s own stage times, summed over the map's plans.
    plans : int
    plan_failures : int
    npz : bytes
        ``maps/map-NNN.npz`` (compressed).
    meta : dict
        ``maps/map-NNN.json``.
    snapshot : dict or None
        Data for the ``maps/map-NNN.png`` snapshot (the first maps only).
    separation : SeparationMeasure or None
        How close the aircraft came to each other (seconds from 10 s on).
    """

    index: int
    t_s: np.ndarray
    fraction: np.ndarray
    n_inside: np.ndarray
    mean: float
    built_fraction: float
    n_targets: int
    timing_s: dict[str, float]
    plan_timing_ms: dict[str, float]
    plans: int
    plan_failures: int
    npz: bytes
    meta: dict[str, Any]
    snapshot: dict[str, Any] | None
    separation: SeparationMeasure | None = None


class StageClock:
    """Accumulates wall time per stage (mutable; the clock is passed in)."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self.totals = {s: 0.0 for s in STAGES}
        self._stage: str | None = None
        self._t0 = 0.0

    def start(self, stage: str) -> None:
        now = self._clock()
        if self._stage is not None:
            self.totals[self._stage] += now - self._t0
        self._stage, self._t0 = stage, now

    def stop(self) -> None:
        self.start(self._stage or "setup")
        self._stage = None


def map_seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of map ``index`` (independent of the number of workers)."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


# --------------------------------------------------------------------------- set-up


def _built_fraction(buildings: tuple[Building, ...], area: Area) -> float:
    if not buildings:
        return 0.0
    union = shapely.union_all([Polygon(b.footprint_m) for b in buildings])
    box = shapely.box(area.x_min_m, area.y_min_m, area.x_max_m, area.y_max_m)
    return float(union.intersection(box).area / box.area)


def _population(settings: MonteCarloSettings) -> int:
    """Population size: ``targets_inside / inside_share``."""
    return max(1, int(round(settings.targets_inside / settings.inside_share)))


def _vehicles(base: Scenario, rng: np.random.Generator, random_headings: bool) -> tuple[VehicleState, ...]:
    """The configured aircraft as the map starts them; each keeps its own ``airframe`` (a mixed fleet)."""
    vs = base.vehicles
    if random_headings:
        courses = rng.uniform(-math.pi, math.pi, len(vs))
        vs = tuple(replace(v, course_rad=float(c), flavour="ardupilot") for v, c in zip(vs, courses, strict=True))
    return tuple(replace(v, flavour="ardupilot") for v in vs)


# --------------------------------------------------------------------------- GMTI ingest


def _dwell(records: list[dict[str, Any]], origin: Any) -> Dwell:
    """One scan's records through the feed's wire format into a dwell (the planner's ingest)."""
    parsed = [parse_line(line) for chunk in encode_records(records) for line in split_lines(chunk)]
    dets = [d for d in parsed if isinstance(d, Detection)]
    [end] = [d for d in parsed if isinstance(d, ScanEnd)]
    return dwell_from_records(dets, end, origin)


# --------------------------------------------------------------------------- plan -> aircraft


def _stored_items(items: tuple[MissionItem, ...]) -> tuple[Any, ...]:
    """Mission items as the SITL stores them (item 0, home, is discarded as ArduPlane does)."""
    out = []
    for it in items:
        if it.seq == 0:
            continue
        msg = _m.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type,
        )
        stored, result = item_from_message(msg)
        if stored is None:
            raise GcsPlannerError(f"mission item {it.seq} (command {it.command}) refused by the autopilot: result {result}")
        out.append(stored)
    return tuple(out)


def _upload(
    sim: Simulation, plan: Plan, index_of: dict[int, int], flown: dict[int, LoiterKey], tolerance_m: float
) -> None:
    """Install each changed mission, as the daemon does (:func:`~gcs_planner.planning.missions.loiter_changed`):
    an aircraft whose circle did not change keeps its mission.  ``flown`` (vehicle id to key) is updated."""
    if plan.assignment is None:
        return
    circles = {c.group: c for c in plan.circles}
    by_vehicle = plan.assignment.by_vehicle()
    for vid, items in plan.missions.items():
        c = circles[by_vehicle[vid].group_id]
        key = loiter_key(replace(c, altitude_m=plan.altitudes_m.get(vid, c.altitude_m)))
        if not loiter_changed(flown.get(vid), key, tolerance_m):
            continue
        flown[vid] = key
        ap = sim.autopilots[index_of[vid]]
        ap.replace_mission(_stored_items(items))
        ap.set_current(1)
        ap.set_mode(MODES["AUTO"])


def _planning_speed(truth: GroundTruth, i: int, a: Airframe, wind: np.ndarray) -> float:
    """The speed a VehicleState carries (the ground speed, clipped as the daemon clips it, to the aircraft's own
    envelope ``a``); the airspeed in calm air."""
    v = float(truth.airspeed_m_s[i])
    if not calm(wind):
        v = float(ground_speed(np.array(truth.course_rad[i]), v, wind))
    return float(min(max(v, a.speed_min_m_s), a.speed_max_m_s))


def _keep_phases(
    sim: Simulation, plan: Plan, scenario: Scenario, xyz: np.ndarray, course_rad: np.ndarray, vids: list[int],
    index_of: dict[int, int], commanded: dict[int, float],
) -> None:
    """Phase keeping on shared circles, as the daemon does it: the demands of
    :func:`~gcs_planner.planning.phasing.plan_speeds` that differ from the last one
    commanded by at least :data:`SPEED_STEP_M_S` are set as a DO_CHANGE_SPEED sets them."""
    positions = {vid: (float(xyz[i, 0]), float(xyz[i, 1])) for i, vid in enumerate(vids)}
    courses = {vid: float(course_rad[i]) for i, vid in enumerate(vids)}
    vehicles = {v.id: v for v in scenario.vehicles}
    winds = {vid: vehicle_wind(vehicles[vid], scenario.planner) if vid in vehicles else scenario.planner.wind_m_s for vid in vids}
    airframes = {vid: vehicles[vid].airframe if vid in vehicles else None for vid in vids}
    for vid, v in plan_speeds(plan, positions, courses, airframe=scenario.airframe, settings=scenario.planner.loiter,
                              airframes=airframes, winds_m_s=winds).items():
        if abs(commanded.get(vid, math.inf) - v) >= SPEED_STEP_M_S:
            commanded[vid] = v
            sim.autopilots[index_of[vid]].speed_m_s = v


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Task:
    """One vehicle's current task from the latest plan."""

    center_m: np.ndarray
    radius_m: float
    ccw: bool
    members: np.ndarray  # track ids of its group
    aim_m: np.ndarray  # the plan's centroid of its group


def _tasks(plan: Plan) -> dict[int, _Task]:
    if plan.assignment is None:
        return {}
    circles = {c.group: c for c in plan.circles}
    groups = {g.id: g for g in plan.grouping.groups}
    out = {}
    for a in plan.assignment.assignments:
        c = circles[a.group_id]
        g = groups.get(a.group_id)
        out[a.vehicle_id] = _Task(
            center_m=np.asarray(c.center_m, float),
            radius_m=float(c.radius_m),
            ccw=c.direction == "ccw",
            members=np.array(g.target_ids if g is not None else (), np.int64),
            aim_m=np.asarray(g.centroid_m if g is not None else c.aim_m, float),
        )
    return out


def _point_cameras(
    scenario: Scenario, ctx: PlanningContext, uav: np.ndarray, vids: list[int], tasks: dict[int, _Task],
    det_ids: np.ndarray, det_xy: np.ndarray,
) -> np.ndarray:
    """Boresights (a, 3) from the latest GMTI picture and each vehicle's group (:func:`point_cameras`)."""
    aims = np.full((len(vids), 2), np.nan)
    groups = []
    for i, vid in enumerate(vids):
        task = tasks.get(vid)
        if task is not None:
            aims[i] = task.aim_m
        members = task.members if task is not None else ()
        groups.append(det_xy[np.isin(det_ids, members)] if len(members) else np.zeros((0, 2)))
    return point_cameras(
        uav, scenario.camera, los=ctx.los, area=scenario.area, picture_xy=det_xy, aims_xy=aims, groups_xy=groups,
        search_xy=ctx.search_xy,
    )


class _Mounts:
    """The aircraft's gimbals in the Monte Carlo (mutable): the held commands and the attitudes reached."""

    def __init__(self, gimbal: Gimbal, count: int) -> None:
        self.gimbal = gimbal
        self.attitude = initial_attitude(count, gimbal)
        self.held: GimbalCommand | None = None
        self._period_s = 1.0 / gimbal.command_rate_hz
        self._next = 0  # index of the next command instant on the grid k / command_rate_hz

    def due(self, t_s: float) -> bool:
        """Whether a command instant has come (``t_s`` at or past it)."""
        return t_s >= self._next * self._period_s - 1e-9

    def command(self, boresight: np.ndarray, heading_deg: np.ndarray, t_s: float) -> None:
        """Send the pointing's choice as the new held command (instants skipped are not sent twice)."""
        self.held = command_from_boresight(boresight, self.attitude, heading_deg)
        self._next = int(math.floor(t_s / self._period_s + 1e-9)) + 1

    def advance(self, dt_s: float, heading_deg: np.ndarray) -> None:
        if self.held is not None:
            self.attitude = slew(self.attitude, self.held, heading_deg=heading_deg, gimbal=self.gimbal, dt_s=dt_s)

    def boresight(self, heading_deg: np.ndarray) -> np.ndarray:
        """The reached boresights (a, 3), ENU unit vectors."""
        return attitude_boresight(self.attitude, heading_deg)

    def commanded(self, fallback: np.ndarray) -> np.ndarray:
        """The held commands' boresights (a, 3) (``fallback`` before the first)."""
        if self.held is None:
            return fallback
        return vectors_from_pitch_yaw(self.held.pitch_deg, self.held.yaw_deg)


def _heading_deg(sim: Simulation) -> np.ndarray:
    """The aircraft's headings (nose, clockwise from north), deg."""
    return course_rad_to_heading_deg(sim.state.psi_rad)


def _tree_rolls(sim: Simulation, scenario: Scenario, vids: list[int], tasks: dict[int, _Task], speed_m_s: np.ndarray) -> np.ndarray:
    """Bank demands of the paper's tree law towards each vehicle's circle (NaN: no task)."""
    tr = scenario.planner.transition
    st = sim.state
    rolls = np.full(len(vids), np.nan)
    for i, vid in enumerate(vids):
        task = tasks.get(vid)
        if task is None:
            continue
        af = sim.vehicles[i].airframe or scenario.airframe  # a mixed fleet: each aircraft's own envelope
        v = float(min(max(speed_m_s[i], af.speed_min_m_s), af.speed_max_m_s))
        tree = build_tree(tr.tree_branches, tr.tree_step_s, tr.tree_horizon, v, af.turn_radius_min_m)
        pose = np.array([st.x_m[i], st.y_m[i], st.psi_rad[i]])
        b = tree_decision(tree, pose, task.center_m, task.radius_m, task.ccw, tr.tree_alpha, tr.tree_cost)
        kappa = float(tree.curvatures_1_m[b])
        va = max(float(st.airspeed_m_s[i]), 1.0)
        rolls[i] = -math.atan(va * va * kappa / G_M_S2)
    return rolls


# --------------------------------------------------------------------------- one map


def run_map(base: Scenario, settings: MonteCarloSettings, index: int, *, clock: Clock) -> MapResult:
    """Simulate map ``index`` of a run.

    Parameters
    ----------
    base : Scenario
        Area, airframe, camera, vehicles, planner and ``sitl`` settings; its
        buildings and targets are replaced by the map's.
    settings : MonteCarloSettings
    index : int
        Map number (0-based).
    clock : callable returning seconds
        Times the stages only.

    Returns
    -------
    MapResult
    """
    stages = StageClock(clock)
    stages.start("setup")
    seq = map_seed_sequence(settings.seed, index)
    rng_city, rng_pop, rng_start, rng_world, rng_gmti, rng_plan = (np.random.default_rng(s) for s in seq.spawn(6))
    area = base.area
    spec = settings.city
    buildings = random_buildings(
        area, count=spec.count, height_m=spec.height_m, size_m=spec.size_m, street_m=spec.street_m, rng=rng_city
    )
    built = _built_fraction(buildings, area)
    world_area = area.grown(settings.population_margin_m)
    n_pop = _population(settings)
    pop_xy = sample_free_ground(buildings, world_area, n_pop, rng=rng_pop)
    population = Tracks(ids=np.arange(1, n_pop + 1, dtype=np.int64), positions_m=pop_xy, velocities_m_s=np.zeros((n_pop, 2)))
    vehicles = _vehicles(base, rng_start, settings.random_headings)
    scenario = replace(base, buildings=buildings, targets=Tracks.empty(), vehicles=vehicles, city_mesh=None, warnings=())
    ctx = PlanningContext.from_scenario(scenario)
    camera = scenario.camera
    # the paper's idealised loiters: flown at the planned radius (ArduPlane flies them wider with altitude)
    sim = Simulation(scenario, replace(settings.sitl, loiter_radius_scaling=False), world=False, limit_turn_radius=True)
    vids = [v.id for v in sim.vehicles]
    index_of = {vid: i for i, vid in enumerate(vids)}
    n_air = len(vids)
    boresight = [np.tile(_DOWN, (n_air, 1))]
    slewed = camera.gimbal.model == "slew"
    mounts = _Mounts(camera.gimbal, n_air)

    target_settings = replace(settings.sitl.targets, evasion_trigger=settings.evasion_trigger)
    world = World(
        buildings=buildings, area=world_area, camera=camera, tracks=population, settings=target_settings,
        los=ctx.los.blocked, rng=rng_world, camera_los=ctx.los,
    )
    g = settings.sitl.gmti
    radar = GmtiRadar(settings=g, area=area, los=ctx.los.blocked) if g.model == "radar" else None
    gmti = GmtiSensor(g, area, scenario.origin) if radar is None else None
    tracker = MultiTargetTracker(settings.tracker)
    next_scan_s, scan_no = 0.0, 0

    n_sec = settings.seconds
    n_t = n_sec + 1
    sub = max(1, int(round(settings.targets_update_hz)))
    t_s = np.arange(n_t, dtype=float)
    xy_out = np.zeros((n_t, n_pop, 2), np.float32)
    uav_out = np.zeros((n_t, n_air, 3), np.float32)
    bore_out = np.zeros((n_t, n_air, 3), np.float32)
    vis_out = np.zeros((n_t, n_pop), bool)
    inside_out = np.zeros((n_t, n_pop), bool)
    regroup = max(1, int(round(scenario.planner.regroup_period_s)))
    tree_every = max(1, int(round(scenario.planner.transition.tree_step_s)))
    plan: Plan | None = None
    flown: dict[int, LoiterKey] = {}
    commanded: dict[int, float] = {}
    tasks: dict[int, _Task] = {}
    plans = failures = 0
    plan_ms: dict[str, float] = {}
    uav_trail: list[np.ndarray] = []
    cmd_out = np.zeros((n_t, n_air, 3), np.float32)
    steps_per_sub = max(0, round(1.0 / sub / sim.dt_s))
    mount_every = max(1, round(_MOUNT_STEP_S / sim.dt_s))  # dynamics steps per mount step
    n_steps = mounted = 0  # dynamics steps so far (the mounts' clock: n_steps * dt_s), and up to the mounts' last step
    det_ids, det_xy = np.zeros(0, np.int64), np.zeros((0, 2))

    for k in range(n_t):
        now = float(k)
        if k > 0:
            for _ in range(sub):
                stages.start("aircraft")
                if not slewed:
                    sim.advance(1.0 / sub)
                else:  # the same dynamics steps as sim.advance, the mounts slewing every _MOUNT_STEP_S
                    for j in range(steps_per_sub):
                        sim.step()
                        n_steps += 1
                        if n_steps % mount_every and j < steps_per_sub - 1:  # and always before the targets move
                            continue
                        heading = _heading_deg(sim)
                        mounts.advance((n_steps - mounted) * sim.dt_s, heading)
                        mounted = n_steps
                        t_step = n_steps * sim.dt_s
                        if t_step < now - 1e-9 and mounts.due(t_step):  # the instant ``now`` is the camera stage's
                            stages.start("camera")
                            st = sim.state
                            uav_now = np.column_stack([st.x_m, st.y_m, st.alt_m])
                            mounts.command(_point_cameras(scenario, ctx, uav_now, vids, tasks, det_ids, det_xy), heading, t_step)
                            stages.start("aircraft")
                    boresight[0] = mounts.boresight(_heading_deg(sim))
                stages.start("targets")
                st = sim.state
                world.step(np.column_stack([st.x_m, st.y_m, st.alt_m]), sim.now_s, 1.0 / sub, boresight=boresight[0])
        stages.start("gmti")
        tgt = world.targets
        if now + 1e-9 >= next_scan_s:
            next_scan_s += g.scan_period_s
            if radar is not None:
                records = dwell_records(radar.dwell(now, tgt.positions_m, tgt.velocities_m_s, rng_gmti), scan_no, scenario.origin)
                scan_no += 1
            else:
                assert gmti is not None
                records = gmti.scan(now, tgt.ids, tgt.positions_m, tgt.velocities_m_s, rng_gmti)
            tracker.update(_dwell(records, scenario.origin))
        # the picture the cameras are pointed from and the planner plans from: the tracker's, predicted to now
        picture = tracker.tracks(now)
        det_ids, det_xy = picture.ids, picture.positions_m
        truth = sim.truth()
        if k % regroup == 0:
            tracks = picture
            wind = sim.wind_m_s
            states = tuple(
                replace(
                    v,
                    position_m=(float(truth.aircraft_xyz_m[i, 0]), float(truth.aircraft_xyz_m[i, 1])),
                    course_rad=float(truth.course_rad[i]),
                    speed_m_s=_planning_speed(truth, i, v.airframe or scenario.airframe, wind),
                    alt_m=float(truth.aircraft_xyz_m[i, 2]),
                    wind_m_s=None if calm(wind) else (float(wind[0]), float(wind[1])),  # the aircraft's estimate: the truth
                )
                for i, v in enumerate(sim.vehicles)
            )
            stages.start("planning")
            try:
                plan = build_plan(tracks, states, scenario, rng=rng_plan, clock=clock, context=ctx, previous=plan,
                                  flavours={v: "ardupilot" for v in vids})
            except GcsPlannerError:
                failures += 1
            else:
                plans += 1
                for key, val in plan.timing_ms.items():
                    plan_ms[key] = plan_ms.get(key, 0.0) + val
                tasks = _tasks(plan)
                if settings.guidance == "mission":
                    _upload(sim, plan, index_of, flown, settings.circle_tolerance_m)
        if settings.guidance == "mission" and plan is not None:
            stages.start("planning")
            _keep_phases(sim, plan, scenario, truth.aircraft_xyz_m, truth.course_rad, vids, index_of, commanded)
        if settings.guidance == "tree" and k % tree_every == 0 and tasks:
            stages.start("planning")
            sim.command_roll(_tree_rolls(sim, scenario, vids, tasks, truth.airspeed_m_s))
        stages.start("camera")
        uav = truth.aircraft_xyz_m
        if not slewed:
            bore = _point_cameras(scenario, ctx, uav, vids, tasks, det_ids, det_xy)
            cmd = bore
        else:  # judged with the attitude reached; a command sent now has not moved the mounts yet
            heading = _heading_deg(sim)
            if mounts.due(now):
                mounts.command(_point_cameras(scenario, ctx, uav, vids, tasks, det_ids, det_xy), heading, now)
            bore = mounts.boresight(heading)
            cmd = mounts.commanded(bore)
        boresight[0] = bore
        stages.start("judge")
        xy32 = tgt.positions_m.astype(np.float32)
        uav32 = uav.astype(np.float32)
        bore32 = bore.astype(np.float32)
        vis = judge_visible(ctx.los, uav32, bore32, xy32, camera)
        xy_out[k], uav_out[k], bore_out[k], vis_out[k] = xy32, uav32, bore32, vis
        cmd_out[k] = cmd
        inside_out[k] = area.contains(xy32.astype(np.float64))
        if k >= n_t - 61:
            uav_trail.append(uav32[:, :2].copy())

    stages.start("export")
    n_in = inside_out.sum(axis=1)
    fraction = visible_fraction(vis_out, inside_out)
    mean = float(np.nanmean(fraction)) if np.isfinite(fraction).any() else float("nan")
    buf = io.BytesIO()
    np.savez_compressed(
        buf, t_s=t_s, targets_xy_m=xy_out, in_area=inside_out, uav_xyz_m=uav_out, camera_boresight=bore_out,
        camera_command=cmd_out, visible=vis_out,
    )
    meta = _meta(scenario, settings, index, buildings, built, n_pop, mean, ctx)
    minima = scenario.planner.separation
    separation = separation_measure(t_s, uav_out, horizontal_m=minima.horizontal_m, vertical_m=minima.vertical_m,
                                    altitude_tolerance_m=minima.altitude_tolerance_m)
    meta["min_separation_m"] = separation.min_separation_m
    meta["min_separation_at_s"] = separation.min_separation_at_s
    meta["separation_losses"] = separation.separation_losses
    snapshot = None
    if index < settings.snapshots:
        snapshot = _snapshot(scenario, plan, xy_out[-1], inside_out[-1], vis_out[-1], np.stack(uav_trail, axis=0), uav_out[-1], bore_out[-1])
    stages.stop()
    return MapResult(
        index=index, t_s=t_s, fraction=fraction, n_inside=n_in, mean=mean, built_fraction=built, n_targets=n_pop,
        timing_s=dict(stages.totals), plan_timing_ms=plan_ms, plans=plans, plan_failures=failures,
        npz=buf.getvalue(), meta=meta, snapshot=snapshot, separation=separation,
    )


def _meta(
    scenario: Scenario, settings: MonteCarloSettings, index: int, buildings: tuple[Building, ...], built: float,
    n_pop: int, mean: float, ctx: PlanningContext,
) -> dict[str, Any]:
    a, af, cam = scenario.area, scenario.airframe, scenario.camera
    return {
        "map": index,
        "seed": settings.seed,
        "guidance": settings.guidance,
        "buildings": [{"footprint_m": np.asarray(b.footprint_m, float).tolist(), "height_m": float(b.height_m)} for b in buildings],
        "area": {"x_m": [a.x_min_m, a.x_max_m], "y_m": [a.y_min_m, a.y_max_m]},
        "camera": {"fov_deg": cam.fov_deg, "range_max_m": cam.range_max_m, "boresight": cam.boresight,
                   "gimbal": dataclasses.asdict(cam.gimbal)},
        "airframe": {
            "speed_min_m_s": af.speed_min_m_s,
            "speed_max_m_s": af.speed_max_m_s,
            "turn_radius_min_m": af.turn_radius_min_m,
            "altitude_m": af.altitude_m,
        },
        **({"vehicle_airframes": {str(v.id): dataclasses.asdict(v.airframe) for v in scenario.vehicles if v.airframe}}
           if any(v.airframe for v in scenario.vehicles) else {}),  # a mixed fleet: the aircraft with their own
        "targets_speed_max_m_s": settings.sitl.targets.speed_max_m_s,
        "targets": n_pop,
        "built_fraction": built,
        "line_of_sight": ctx.los.backend,
        "mean": mean,
        "metric": "per second: |visible & in_area| / |in_area|; visible = some UAV camera sees the target "
        "(unblocked line of sight, slant range <= range_max_m, angle to boresight <= fov_deg/2), targets at z = 0; "
        "camera_boresight is the boresight reached (camera.gimbal.model slew) or chosen (ideal), camera_command "
        "the one commanded",
    }


def _snapshot(
    scenario: Scenario, plan: Plan | None, xy: np.ndarray, inside: np.ndarray, vis: np.ndarray, trail: np.ndarray,
    uav: np.ndarray, bore: np.ndarray,
) -> dict[str, Any]:
    circles = [] if plan is None else [(c.center_m, c.radius_m, c.group) for c in plan.circles]
    centroids = [] if plan is None else [g.centroid_m for g in plan.grouping.groups]
    return {
        "buildings": [(np.asarray(b.footprint_m, float), float(b.height_m)) for b in scenario.buildings],
        "area": scenario.area,
        "targets_xy_m": xy.astype(float),
        "in_area": inside,
        "visible": vis,
        "trail_xy_m": trail.astype(float),
        "uav_xyz_m": uav.astype(float),
        "boresight": bore.astype(float),
        "circles": circles,
        "centroids": centroids,
    }
