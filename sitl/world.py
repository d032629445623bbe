"""The simulated city's ground targets (pure step function plus a small holder).

Motion, per target, on free ground inside the area (never inside a building):

* wander - head for a seeded random goal on free ground whose straight path
  is clear of buildings, at the target's cruise speed (its configured speed,
  or a seeded draw in [0.25, 0.75] of the maximum when it was configured
  still); at the goal pick another;
* hide (policy ``hide``, the paper's evasive targets, which "try to avoid the
  camera field of view of the aircraft by changing their velocities and/or
  hiding behind buildings"):

  - trigger: a target flees when it is inside some aircraft's camera field of
    view (:func:`gcs_planner.planning.camera.camera_visible`: slant range at
    most ``camera.range_max_m``, angle to the boresight at most half the
    field of view, line of sight not blocked).  ``evasion_trigger: camera``
    (default) takes the boresights the cameras really have (the gimbals'
    reached attitudes); ``nadir`` takes every camera as looking straight
    down (the model before issue 16);
  - hiding place: the target knows where the aircraft are, not where their
    cameras point.  Its watchers are the aircraft it can see (line of sight
    from its eye, ``EYE_HEIGHT_M`` above the ground, to the aircraft, at any
    range) and those whose camera sees it.  It draws ``hide_candidates``
    random places within ``hide_search_m`` (uniform over the disc) and keeps
    those on free ground with a straight path clear of buildings; the
    nearest one out of the line of sight of every watcher is its hiding
    place (``hide_from: visible``, default; ``nearest``: out of the line of
    sight of the nearest aircraft only, the model before issue 16);
  - fallback, with no such place in reach: the nearest of the places hidden
    from the most watchers (at least one); with none hidden from any, it runs
    directly away from the nearest aircraft whose camera sees it (straight
    under it, towards its farthest free candidate), ``hide_search_m``
    far if that point is free and the path clear, else it stays;
  - it runs there at the maximum speed, holds there ``hide_hold_s``, then
    wanders again.  Seen again while holding, it flees anew.

  Policy ``none``: targets only wander (the cameras' view is still computed).

A step that would put a target inside a building is refused (the target
stays and picks a new goal).  Randomness enters only through the Generator.
Written by hand: no library models evasive ground targets; the geometry is
shapely's (:class:`gcs_planner.planning.city.FreeGround`) and the line of
sight the planner's (:mod:`gcs_planner.planning.line_of_sight`), batched over
targets x candidates x aircraft.
"""

from __future__ import annotations

__all__ = [
    "EYE_HEIGHT_M",
    "HIDDEN_ALL",
    "HIDDEN_SOME",
    "RUN_AWAY",
    "STAY",
    "Ground",
    "LosFn",
    "Refuges",
    "TargetState",
    "World",
    "hiding_places",
    "initial_targets",
    "step_targets",
]

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from gcs_planner.model import Area, Building, Camera, Tracks
from gcs_planner.planning.camera import LosFn, camera_visible
from gcs_planner.planning.line_of_sight import LineOfSight
from gcs_planner.planning.city import FreeGround, uniform_points
from sitl.settings import TargetSettings

_WANDER, _FLEE, _HOLD = 0, 1, 2

EYE_HEIGHT_M = 1.0
"""Height above the ground of a target's eye (and of a hiding place's test point), m."""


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


class Ground(FreeGround):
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


def _pick_goals(ground: Ground, start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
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


def _hide_spots_nearest(
    ground: Ground, los: LosFn, pos: np.ndarray, uav_xyz: np.ndarray, search_m: float, candidates: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``hide_from: nearest``: for each target position (s, 2) the nearest reachable spot hidden from the nearest UAV, or a point away from it."""
    s = len(pos)
    d_uav = np.linalg.norm(pos[:, None, :] - uav_xyz[None, :, :2], axis=2)
    nearest = uav_xyz[np.argmin(d_uav, axis=1)]
    r = search_m * np.sqrt(rng.uniform(0.05, 1.0, (s, candidates)))
    a = rng.uniform(-np.pi, np.pi, (s, candidates))
    cand = pos[:, None, :] + np.stack([r * np.cos(a), r * np.sin(a)], axis=2)
    flat = cand.reshape(-1, 2)
    start = np.repeat(pos, candidates, axis=0)
    free = ground.free(flat)
    eye = np.repeat(nearest, candidates, axis=0)
    ground_pts = np.column_stack([flat, np.full(len(flat), EYE_HEIGHT_M)])
    hidden = np.zeros(len(flat), bool)
    if free.any():
        hidden[free] = los(eye[free], ground_pts[free])
    # the path test (the costly one) only for free, hidden candidates: same result
    good = free & hidden
    if good.any():
        good[good] = ground.clear_path(start[good], flat[good])
    good = good.reshape(s, candidates)
    dist = np.where(good, r, np.inf)
    best = np.argmin(dist, axis=1)
    has = np.isfinite(dist[np.arange(s), best])
    away = pos - nearest[:, :2]
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    flee = pos + away * search_m
    flee_ok = ground.free(flee) & ground.clear_path(pos, flee)
    fallback = np.where(flee_ok[:, None], flee, pos)
    return np.where(has[:, None], cand[np.arange(s), best], fallback)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Refuges:
    """Where s fleeing targets go (:func:`hiding_places`).

    Attributes
    ----------
    goals_m : (s, 2) float, ENU m
        The hiding place, the point to run away to, or the start (stay).
    watchers : (s, a) bool
        The aircraft each target hides from: those it can see (line of sight
        from its eye to the aircraft) and those whose camera sees it.
    hidden : (s, a) bool
        Which aircraft the goal is out of the line of sight of (at ``EYE_HEIGHT_M``).
    kind : (s,) int
        0 hidden from every watcher, 1 hidden from some (the most the
        candidates allow), 2 running away, 3 staying (the point to run to is
        not free ground or not reachable in a straight line).
    """

    goals_m: np.ndarray
    watchers: np.ndarray
    hidden: np.ndarray
    kind: np.ndarray


HIDDEN_ALL, HIDDEN_SOME, RUN_AWAY, STAY = 0, 1, 2, 3


def _eye(points_m: np.ndarray) -> np.ndarray:
    return np.column_stack([points_m, np.full(len(points_m), EYE_HEIGHT_M)])


def _blocked(los: LosFn, uav_xyz: np.ndarray, points_m: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(n, a) bool: line of sight from every aircraft to every point's eye blocked, asked only where ``mask`` (else False)."""
    out = np.zeros(mask.shape, bool)
    pi, ai = np.nonzero(mask)
    if len(pi):
        out[pi, ai] = los(uav_xyz[ai], _eye(points_m[pi]))
    return out


def hiding_places(
    ground: Ground,
    los: LosFn,
    positions_m: np.ndarray,
    uav_xyz: np.ndarray,
    seen_by: np.ndarray,
    *,
    search_m: float,
    candidates: int,
    rng: np.random.Generator,
) -> Refuges:
    """The hiding places of fleeing targets (the module's rule, ``hide_from: visible``).

    Parameters
    ----------
    ground : Ground
        Free ground of the city.
    los : LosFn
        ``blocked(origins (M, 3), targets (M, 3)) -> (M,) bool``, asked in one
        batch over targets x candidates x watchers.
    positions_m : (s, 2) float, ENU m
        The fleeing targets.
    uav_xyz : (a, 3) float, ENU m
        Every aircraft.
    seen_by : (s, a) bool
        Which aircraft's camera sees each target now (the trigger).
    search_m : float, m
        Candidates are drawn uniformly over the disc of this radius (at least
        5% of it away, as the model before issue 16).
    candidates : int
        Candidates per target.
    rng : numpy.random.Generator

    Returns
    -------
    Refuges
    """
    pos = np.asarray(positions_m, float).reshape(-1, 2)
    uav = np.asarray(uav_xyz, float).reshape(-1, 3)
    s, a, c = len(pos), len(uav), candidates
    watchers = np.asarray(seen_by, bool).reshape(s, a) | ~_blocked(los, uav, pos, np.ones((s, a), bool))
    r = search_m * np.sqrt(rng.uniform(0.05, 1.0, (s, c)))
    ang = rng.uniform(-np.pi, np.pi, (s, c))
    cand = pos[:, None, :] + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=2)  # (s, c, 2)
    flat = cand.reshape(-1, 2)
    free = ground.free(flat).reshape(s, c)
    ask = free[:, :, None] & watchers[:, None, :]  # (s, c, a)
    hid = _blocked(los, uav, flat, ask.reshape(s * c, a)).reshape(s, c, a)
    n_hid = hid.sum(axis=2)
    n_watch = watchers.sum(axis=1)
    # rank: hidden from more watchers, then nearer; only free places hidden from some watcher (from all
    # when there is none) can be chosen; a place hidden from none is never a hiding place
    can = free & ((n_hid > 0) | (n_watch == 0)[:, None])
    score = np.where(can, n_hid - r / (2.0 * search_m), -np.inf)
    order = np.argsort(-score, axis=1, kind="stable")
    rows = np.arange(s)
    chosen = np.full(s, -1)
    pending = rows[can.any(axis=1)]
    for j in range(c):  # the path test (the costly one) per round for each target's best untried place only
        col = order[pending, j]
        live = np.isfinite(score[pending, col])
        pending, col = pending[live], col[live]
        if len(pending) == 0:
            break
        clear = ground.clear_path(pos[pending], cand[pending, col])
        chosen[pending[clear]] = col[clear]
        pending = pending[~clear]
    best_ok = chosen >= 0
    best = np.where(best_ok, chosen, 0)
    best_n = n_hid[rows, best]
    kind = np.where(best_ok & (best_n == n_watch), HIDDEN_ALL, np.where(best_ok & (best_n > 0), HIDDEN_SOME, RUN_AWAY))
    goals = cand[rows, best].copy()
    hidden = hid[rows, best] & best_ok[:, None]
    run = kind == RUN_AWAY
    if run.any():
        d = np.linalg.norm(pos[run][:, None, :] - uav[None, :, :2], axis=2)  # (k, a)
        cams = np.asarray(seen_by, bool).reshape(s, a)[run]
        d_from = np.where(cams.any(axis=1, keepdims=True), np.where(cams, d, np.inf), d)  # the nearest camera that sees it
        fro = uav[np.argmin(d_from, axis=1), :2]
        away = pos[run] - fro
        norm = np.linalg.norm(away, axis=1)
        under = norm < 1.0  # straight under it: towards the farthest free candidate (else any)
        if under.any():
            far = np.argmax(np.where(free[run][under], r[run][under], 0.0), axis=1)
            away[under] = cand[run][under, far] - pos[run][under]
            norm[under] = np.linalg.norm(away[under], axis=1)
        away /= np.maximum(norm, 1e-9)[:, None]
        flee = pos[run] + away * search_m
        flee_ok = ground.free(flee) & ground.clear_path(pos[run], flee)
        goals[run] = np.where(flee_ok[:, None], flee, pos[run])
        hidden[run] = _blocked(los, uav, goals[run], watchers[run])
        kind[np.flatnonzero(run)[~flee_ok]] = STAY
    return Refuges(goals_m=goals, watchers=watchers, hidden=hidden, kind=kind)


def step_targets(
    state: TargetState,
    *,
    ground: Ground,
    seen_by: np.ndarray,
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
    ground : Ground
        Free ground of the city.
    seen_by : (a, m) bool
        Which aircraft's camera sees each target now (the evasion's trigger).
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
        seen = np.asarray(seen_by, bool).reshape(len(uav_xyz), len(pos)).any(axis=0)
        idx = np.flatnonzero(seen & (phase != _FLEE))
        if len(idx):
            if settings.hide_from == "nearest":
                goals[idx] = _hide_spots_nearest(ground, los, pos[idx], uav_xyz, settings.hide_search_m,
                                                 settings.hide_candidates, rng)
            else:
                goals[idx] = hiding_places(ground, los, pos[idx], uav_xyz, np.asarray(seen_by, bool)[:, idx].T,
                                           search_m=settings.hide_search_m, candidates=settings.hide_candidates,
                                           rng=rng).goals_m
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
        Line-of-sight function (``LineOfSight.blocked``): the hiding places,
        and the ``nadir`` trigger.
    rng : numpy.random.Generator
    camera_los : LineOfSight or LosFn, optional
        The line of sight of the ``camera`` trigger (default ``los``); a
        :class:`LineOfSight` answers the camera's pairs in one batch.

    Attributes
    ----------
    targets : TargetState
    seen : (m,) bool
        Targets some camera saw at the last step (by the trigger's camera model).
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
        rng: np.random.Generator,
        camera_los: LineOfSight | LosFn | None = None,
    ) -> None:
        self.settings = settings
        self.camera = camera
        self._ground = Ground(buildings, area)
        self._los = los
        self._camera_los = los if camera_los is None else camera_los
        self._rng = rng
        self.targets = initial_targets(tracks, settings, rng)
        self.seen = np.zeros(len(self.targets.ids), bool)

    def seen_by(self, uav_xyz: np.ndarray, boresight: np.ndarray | None = None) -> np.ndarray:
        """(a, m) bool: which aircraft's camera sees each target now, by the trigger's camera model.

        Parameters
        ----------
        uav_xyz : (a, 3) float, ENU m
        boresight : (a, 3) float, optional
            Unit boresights the cameras have (``evasion_trigger: camera``);
            None, or the ``nadir`` trigger: straight down.
        """
        t = self.targets
        uav = np.asarray(uav_xyz, float).reshape(-1, 3)
        if len(t.ids) == 0 or len(uav) == 0:
            return np.zeros((len(uav), len(t.ids)), bool)
        xyz = np.column_stack([t.positions_m, np.zeros(len(t.ids))])
        if self.settings.evasion_trigger == "nadir" or boresight is None:
            return camera_visible(self._los, uav, None, xyz, self.camera)
        return camera_visible(self._camera_los, uav, boresight, xyz, self.camera)

    def step(self, uav_xyz: np.ndarray, now_s: float, dt_s: float, *, boresight: np.ndarray | None = None) -> None:
        """Advance the targets by ``dt_s`` given the aircraft's positions and their cameras' boresights.

        Parameters
        ----------
        uav_xyz : (a, 3) float, ENU m
        now_s, dt_s : float, s
        boresight : (a, 3) float, optional
            See :meth:`seen_by`.
        """
        uav = np.asarray(uav_xyz, float).reshape(-1, 3)
        seen_by = self.seen_by(uav, boresight)
        self.seen = seen_by.any(axis=0) if len(uav) else np.zeros(len(self.targets.ids), bool)
        self.targets = step_targets(
            self.targets,
            ground=self._ground,
            seen_by=seen_by,
            uav_xyz=uav,
            los=self._los,
            settings=self.settings,
            now_s=now_s,
            dt_s=dt_s,
            rng=self._rng,
        )

    def free(self, points_m: np.ndarray) -> np.ndarray:
        """(n,) bool: which points are free ground inside the area."""
        return self._ground.free(points_m)
