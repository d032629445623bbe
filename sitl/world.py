"""The simulated city's ground targets (pure step function plus a small holder).

Motion, per target, on free ground inside the area (never inside a building):

* wander - head for a seeded random goal on free ground whose straight path
  is clear of buildings, at the target's cruise speed (its configured speed,
  or a seeded draw in [0.25, 0.75] of the maximum when it was configured
  still); at the goal pick another;
* hide (policy ``hide``, the paper's evasive targets) - a target that a UAV's
  camera sees (the ``visible`` camera model the holder is given; the SITL's is
  :func:`gcs_planner.planning.camera.camera_visible` with the boresight straight
  down) heads at the maximum speed for the nearest hidden spot: a point on
  free ground within ``hide_search_m`` whose line of sight to the nearest UAV
  is blocked by a building and whose path is clear; it then waits there for
  ``hide_hold_s`` before wandering again.  With no hidden spot in reach it
  runs directly away from the UAV.  Policy ``none``: targets only wander.

A step that would put a target inside a building is refused (the target
stays and picks a new goal).  Randomness enters only through the Generator.
"""

from __future__ import annotations

__all__ = ["LosFn", "TargetState", "World", "initial_targets", "step_targets"]

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from gcs_planner.model import Area, Building, Camera, Tracks
from gcs_planner.planning.camera import LosFn
from gcs_planner.planning.city import FreeGround, uniform_points
from sitl.settings import TargetSettings

_WANDER, _FLEE, _HOLD = 0, 1, 2
_CANDIDATES = 12


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TargetState:
    """Ground truth of m targets.

    Attributes
    ----------
    ids : (m,) int
    positions_m : (m, 2) float, ENU m
    velocities_m_s : (m, 2) float, ENU m/s
    cruise_m_s : (m,) float
    goals_m : (m, 2) float
    phase : (m,) int, 0 wander, 1 flee to a hiding spot, 2 hold there
    hold_until_s : (m,) float
    """

    ids: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray
    cruise_m_s: np.ndarray
    goals_m: np.ndarray
    phase: np.ndarray
    hold_until_s: np.ndarray


class _Ground(FreeGround):
    """Free ground of the city (:class:`~gcs_planner.planning.city.FreeGround`) inside the world's area."""

    __slots__ = ("area",)

    def __init__(self, buildings: Sequence[Building], area: Area) -> None:
        super().__init__(buildings)
        self.area = area

    def free(self, p: np.ndarray, *, in_area: bool = True) -> np.ndarray:
        p = np.asarray(p, float).reshape(-1, 2)
        ok = self.area.contains(p) if in_area else np.ones(len(p), bool)
        return ok & self.outside(p)


def initial_targets(tracks: Tracks, settings: TargetSettings, rng: np.random.Generator) -> TargetState:
    """Targets at the scenario's positions; cruise speeds as described in the module."""
    m = len(tracks)
    speed = np.hypot(tracks.velocities_m_s[:, 0], tracks.velocities_m_s[:, 1]) if m else np.zeros(0)
    draw = rng.uniform(0.25, 0.75, m) * settings.speed_max_m_s
    cruise = np.minimum(np.where(speed > 0, speed, draw), settings.speed_max_m_s)
    heading = np.arctan2(tracks.velocities_m_s[:, 1], tracks.velocities_m_s[:, 0]) if m else np.zeros(0)
    goals = tracks.positions_m + 50.0 * np.stack([np.cos(heading), np.sin(heading)], axis=1) if m else np.zeros((0, 2))
    return TargetState(
        ids=np.array(tracks.ids, np.int64),
        positions_m=np.array(tracks.positions_m, float).reshape(-1, 2),
        velocities_m_s=np.zeros((m, 2)),
        cruise_m_s=cruise,
        goals_m=goals.reshape(-1, 2),
        phase=np.zeros(m, np.int64),
        hold_until_s=np.zeros(m),
    )


def _pick_goals(ground: _Ground, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A free goal with a clear straight path for every start point (else a free one)."""
    n = len(start)
    out = start.copy()
    todo = np.arange(n)
    for _ in range(6):
        if len(todo) == 0:
            break
        cand = uniform_points(ground.area, len(todo), rng)
        ok = ground.free(cand) & ground.clear_path(start[todo], cand)
        out[todo[ok]] = cand[ok]
        todo = todo[~ok]
    return out


def _hide_spots(
    ground: _Ground, los: LosFn, pos: np.ndarray, uav_xyz: np.ndarray, search_m: float, rng: np.random.Generator
) -> np.ndarray:
    """For each target position (s, 2): the nearest hidden, reachable spot, or a point away from the UAV."""
    s = len(pos)
    d_uav = np.linalg.norm(pos[:, None, :] - uav_xyz[None, :, :2], axis=2)
    nearest = uav_xyz[np.argmin(d_uav, axis=1)]
    r = search_m * np.sqrt(rng.uniform(0.05, 1.0, (s, _CANDIDATES)))
    a = rng.uniform(-np.pi, np.pi, (s, _CANDIDATES))
    cand = pos[:, None, :] + np.stack([r * np.cos(a), r * np.sin(a)], axis=2)
    flat = cand.reshape(-1, 2)
    start = np.repeat(pos, _CANDIDATES, axis=0)
    free = ground.free(flat)
    eye = np.repeat(nearest, _CANDIDATES, axis=0)
    ground_pts = np.column_stack([flat, np.full(len(flat), 1.0)])
    hidden = np.zeros(len(flat), bool)
    if free.any():
        hidden[free] = los(eye[free], ground_pts[free])
    # the path test (the costly one) only for free, hidden candidates: same result
    good = free & hidden
    if good.any():
        good[good] = ground.clear_path(start[good], flat[good])
    good = good.reshape(s, _CANDIDATES)
    dist = np.where(good, r, np.inf)
    best = np.argmin(dist, axis=1)
    has = np.isfinite(dist[np.arange(s), best])
    away = pos - nearest[:, :2]
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    flee = pos + away * search_m
    flee_ok = ground.free(flee) & ground.clear_path(pos, flee)
    fallback = np.where(flee_ok[:, None], flee, pos)
    return np.where(has[:, None], cand[np.arange(s), best], fallback)


def step_targets(
    state: TargetState,
    *,
    ground: _Ground,
    seen: np.ndarray,
    uav_xyz: np.ndarray,
    los: LosFn,
    settings: TargetSettings,
    now_s: float,
    dt_s: float,
    rng: np.random.Generator,
) -> TargetState:
    """Advance the targets by ``dt_s``.

    Parameters
    ----------
    state : TargetState
    ground : free-ground helper of the city
    seen : (m,) bool, targets a UAV's camera sees now
    uav_xyz : (a, 3) float, ENU m
    los : LosFn
    settings : TargetSettings
    now_s, dt_s : float, s
    rng : numpy.random.Generator

    Returns
    -------
    TargetState
    """
    if len(state.ids) == 0:
        return state
    pos = state.positions_m
    goals = state.goals_m.copy()
    phase = state.phase.copy()
    hold = state.hold_until_s.copy()
    if settings.evasion == "hide" and len(uav_xyz):
        start_flee = seen & (phase != _FLEE)
        idx = np.flatnonzero(start_flee)
        if len(idx):
            goals[idx] = _hide_spots(ground, los, pos[idx], uav_xyz, settings.hide_search_m, rng)
            phase[idx] = _FLEE
    done_hold = (phase == _HOLD) & (now_s >= hold)
    phase[done_hold] = _WANDER
    speed = np.where(phase == _FLEE, settings.speed_max_m_s, np.where(phase == _HOLD, 0.0, state.cruise_m_s))
    delta = goals - pos
    dist = np.linalg.norm(delta, axis=1)
    stepped = np.minimum(speed * dt_s, dist)
    unit = delta / np.maximum(dist, 1e-9)[:, None]
    new = pos + unit * stepped[:, None]
    blocked = ~ground.free(new, in_area=False)
    new[blocked] = pos[blocked]
    arrived = (dist <= speed * dt_s + 1e-9) | blocked
    fled = arrived & (phase == _FLEE)
    phase[fled] = _HOLD
    hold[fled] = now_s + settings.hide_hold_s
    rewander = arrived & (phase == _WANDER)
    rewander |= done_hold
    if rewander.any():
        goals[rewander] = _pick_goals(ground, new[rewander], rng)
    vel = (new - pos) / dt_s
    return replace(state, positions_m=new, velocities_m_s=vel, goals_m=goals, phase=phase, hold_until_s=hold)


class World:
    """Holder of the targets' state and the city (mutable).

    Parameters
    ----------
    buildings, area, camera : the scenario's
    tracks : Tracks
        Initial targets (the scenario's ground truth).
    settings : TargetSettings
    los : LosFn
        Line-of-sight function (``LineOfSight.blocked``).
    visible : callable(uav_xyz (a,3), targets_xyz (n,3)) -> (a, n) bool
        The camera model.
    rng : numpy.random.Generator
    """

    def __init__(
        self,
        *,
        buildings: Sequence[Building],
        area: Area,
        camera: Camera,
        tracks: Tracks,
        settings: TargetSettings,
        los: LosFn,
        visible: Callable[[np.ndarray, np.ndarray], np.ndarray],
        rng: np.random.Generator,
    ) -> None:
        self.settings = settings
        self.camera = camera
        self._ground = _Ground(buildings, area)
        self._los = los
        self._visible = visible
        self._rng = rng
        self.targets = initial_targets(tracks, settings, rng)
        self.seen = np.zeros(len(self.targets.ids), bool)

    def step(self, uav_xyz: np.ndarray, now_s: float, dt_s: float) -> None:
        """Advance the targets by ``dt_s`` given the UAVs' positions."""
        t = self.targets
        if len(t.ids) and len(uav_xyz):
            xyz = np.column_stack([t.positions_m, np.zeros(len(t.ids))])
            self.seen = self._visible(uav_xyz, xyz).any(axis=0)
        else:
            self.seen = np.zeros(len(t.ids), bool)
        self.targets = step_targets(
            t,
            ground=self._ground,
            seen=self.seen,
            uav_xyz=uav_xyz,
            los=self._los,
            settings=self.settings,
            now_s=now_s,
            dt_s=dt_s,
            rng=self._rng,
        )

    def free(self, points_m: np.ndarray) -> np.ndarray:
        """(n,) bool: which points are free ground inside the area."""
        return self._ground.free(points_m)
