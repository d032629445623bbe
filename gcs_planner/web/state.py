"""The live web map's state document, built on the daemon's loop, and the hub that hands it to the server.

The daemon's state is only ever read on its I/O loop.  :class:`StatePublisher`
is called there (``Daemon.run``'s ``on_step``, or the demo's step hook) on
every pass: it samples each aircraft's position for its trail once a second of
the daemon's clock, and at most :data:`PUBLISH_PERIOD_S` of wall time apart
builds the whole document (:func:`build_state`), serialises it
(``allow_nan=False``: every non-finite number becomes ``null``) and hands the
bytes to the :class:`StateHub`, the one thing the server thread reads.

The document's keys are a contract (README, "Live web map"); add keys, never
rename them.  Positions are local ENU metres about the config's origin
(``[east, north]``); the static part (buildings, area, origin) is
:func:`scene_document`, served once (``GET /api/scene``).

The daemon is read through the attributes listed in :class:`DaemonView`, so
that this package does not import the application that runs it.
"""

from __future__ import annotations

__all__ = [
    "PUBLISH_PERIOD_S",
    "DaemonView",
    "StateHub",
    "StatePublisher",
    "build_state",
    "camera_footprint",
    "predicted_visible",
    "scene_document",
    "track_ellipses",
]

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from ..exports.plan_json import plan_to_json
from ..geo import geodetic_to_enu
from ..model import Camera, Origin, Plan
from ..scenario import Scenario

STATE_FORMAT_VERSION = 1
PUBLISH_PERIOD_S = 0.5
"""At most two documents a wall second (the page's updates)."""

_TRAIL_SAMPLE_S = 1.0  # a trail point per daemon second ...
_TRAIL_KEEP_S = 120.0  # ... for the last two minutes of the daemon's clock
_HISTORY_MAX = 1800  # visible-fraction points kept (half an hour at one a second)
_TRANSITION_POINTS_MAX = 200  # a transition path is thinned to at most this many points
_FOOTPRINT_RAYS = 32


class DaemonView(Protocol):
    """What :func:`build_state` reads of the daemon (:class:`gcs_planner.app.daemon.Daemon`)."""

    scenario: Scenario
    plan: Plan | None
    plans: int
    paused: bool
    excluded_tracks: set[int]
    fleet: Any  # .vehicles: sysid -> VehicleRecord (circle, telemetry)
    tracker: Any  # .estimates(now_s) -> TrackEstimates
    cameras: Mapping[int, Any]  # sysid -> CameraControl (.reached, .reached_earth_yaw_deg())
    clock: Callable[[], float]

    def status(self) -> Sequence[Any]: ...  # VehicleStatus rows

    def current_warnings(self) -> list[str]: ...

    def separation_warnings(self) -> list[str]: ...


def _f(x: Any, nd: int = 2) -> float | None:
    """A finite float rounded to ``nd`` decimals, else None (the document is strict JSON)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return round(v, nd) if math.isfinite(v) else None


def _pts(xy: Iterable[Iterable[float]], nd: int = 1) -> list[list[float | None]]:
    return [[_f(p[0], nd), _f(p[1], nd)] for p in xy]  # type: ignore[index]


def scene_document(scenario: Scenario, *, tile_url: str | None = None) -> dict[str, Any]:
    """The static part of the map: origin, area, buildings (footprints, ENU m; heights, m), camera.

    Returns
    -------
    dict
        ``name``, ``origin`` (``lat_deg``, ``lon_deg``, ``alt_m``), ``area``
        (``x_min_m`` ...), ``buildings`` (``footprint_m``: ``[[e, n], ...]``,
        ``height_m``, ``name``), ``max_height_m``, ``camera`` (``fov_deg``,
        ``range_max_m``), ``tile_url`` (``web.tile_url`` or None).
    """
    o, a = scenario.origin, scenario.area
    heights = [float(b.height_m) for b in scenario.buildings]
    return {
        "format_version": STATE_FORMAT_VERSION,
        "name": scenario.name,
        "origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m},
        "area": {"x_min_m": a.x_min_m, "x_max_m": a.x_max_m, "y_min_m": a.y_min_m, "y_max_m": a.y_max_m},
        "buildings": [{"footprint_m": _pts(np.asarray(b.footprint_m, float)), "height_m": _f(b.height_m), "name": b.name}
                      for b in scenario.buildings],
        "max_height_m": max(heights, default=0.0),
        "camera": {"fov_deg": scenario.camera.fov_deg, "range_max_m": scenario.camera.range_max_m},
        "tile_url": tile_url,
    }


def track_ellipses(covariances: np.ndarray) -> np.ndarray:
    """1-sigma position ellipses of tracks.

    Parameters
    ----------
    covariances : (n, 4, 4) float
        State covariances (``x, y, vx, vy``; the position block in m^2).

    Returns
    -------
    (n, 3) float
        Semi-major and semi-minor axes (m) and the major axis's angle (rad,
        counter-clockwise from east).
    """
    p = np.asarray(covariances, float).reshape(-1, 4, 4)[:, :2, :2]
    p = 0.5 * (p + np.swapaxes(p, 1, 2))
    w, v = np.linalg.eigh(p) if len(p) else (np.zeros((0, 2)), np.zeros((0, 2, 2)))
    w = np.sqrt(np.clip(w, 0.0, None))
    angle = np.arctan2(v[:, 1, 1], v[:, 0, 1]) if len(p) else np.zeros(0)
    return np.column_stack([w[:, 1], w[:, 0], angle]) if len(p) else np.zeros((0, 3))


def camera_footprint(position_m: Sequence[float], camera: Camera, *, pitch_deg: float = -90.0,
                     yaw_deg: float = 0.0, rays: int = _FOOTPRINT_RAYS) -> np.ndarray | None:
    """The camera's cone on flat ground: a polygon, ENU m.

    Parameters
    ----------
    position_m : (3,) float, ENU m
        The camera (the aircraft), height above the ground plane of the origin.
    camera : Camera
        ``fov_deg`` (the full cone angle) and ``range_max_m`` (slant range).
    pitch_deg, yaw_deg : float, deg
        The boresight: pitch up from the horizon (-90 straight down), yaw
        clockwise from north (earth frame).
    rays : int

    Returns
    -------
    (rays, 2) float or None
        Where each edge ray of the cone meets the ground, or its point at
        ``range_max_m`` (projected down) when it meets the ground farther away
        or never; None when the camera is not above the ground.
    """
    x, y, z = (float(v) for v in position_m)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 0.0:
        return None
    p, yw = math.radians(pitch_deg), math.radians(yaw_deg)
    b = np.array([math.cos(p) * math.sin(yw), math.cos(p) * math.cos(yw), math.sin(p)])
    helper = np.array([0.0, 0.0, 1.0]) if abs(b[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(b, helper)
    u /= np.linalg.norm(u)
    w = np.cross(b, u)
    half = math.radians(camera.fov_deg) / 2.0
    phi = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)
    d = (math.cos(half) * b[None, :]
         + math.sin(half) * (np.cos(phi)[:, None] * u[None, :] + np.sin(phi)[:, None] * w[None, :]))
    down = -d[:, 2]
    t = np.where(down > 1e-9, z / np.where(down > 1e-9, down, 1.0), math.inf)
    t = np.minimum(t, float(camera.range_max_m))
    return np.column_stack([x + t * d[:, 0], y + t * d[:, 1]])


def predicted_visible(plan: Plan) -> float | None:
    """The plan's predicted visible fraction F: the assigned circles' visibility, weighted by their targets.

    The shared layout's one circle carries the fleet's F; with a circle per
    group, the targets of each group with an aircraft count at their circle's
    visibility, the others (and groups without an aircraft) at zero.  None
    without targets.
    """
    circles = [c for c in plan.circles if c.n_targets > 0]
    total = sum(c.n_targets for c in circles)
    if total == 0:
        return None
    flown = {a.group_id for a in plan.assignment.assignments} if plan.assignment is not None else set()
    seen = sum(c.visibility * c.n_targets for c in circles if c.group in flown)
    return float(seen) / float(total)


def _thin(points: np.ndarray, n_max: int) -> np.ndarray:
    if len(points) <= n_max:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, n_max).round().astype(int))
    return points[idx]


class _PlanParts:
    """What the state takes from one plan (the plan JSON's circles, groups and transitions), made once per plan."""

    def __init__(self, plan: Plan, scenario: Scenario) -> None:
        doc = plan_to_json(plan, scenario)
        self.plan = plan
        colour = {g["id"]: i for i, g in enumerate(doc["groups"])}
        by_group: dict[int, list[int]] = {}
        for a in doc["assignments"]:
            by_group.setdefault(a["group"], []).append(a["vehicle"])
        self.groups = [{"id": g["id"], "colour": colour[g["id"]], "track_ids": g["target_ids"],
                        "centroid_m": g["centroid_m"], "size": g["size"]} for g in doc["groups"]]
        self.circles = [{"group": c["group"], "colour": colour.get(c["group"], -1), "center_m": c["center_m"],
                         "radius_m": c["radius_m"], "direction": c["direction"], "altitude_m": c["altitude_m"],
                         "visibility": c["visibility"], "targets": c["targets"],
                         "vehicles": sorted(by_group.get(c["group"], []))} for c in doc["circles"]]
        self.layout = doc["layout"]
        self.track_group = {tid: g["id"] for g in doc["groups"] for tid in g["target_ids"]}
        self.vehicle_group = {a["vehicle"]: a["group"] for a in doc["assignments"]}
        self.transitions = {t.vehicle_id: _pts(_thin(np.asarray(t.states, float)[:, 1:3], _TRANSITION_POINTS_MAX))
                            for t in plan.transitions if len(t.states)}
        self.circle_of = {c["group"]: c for c in self.circles}
        self.visible = predicted_visible(plan)


class StateHub:
    """The newest state document, as JSON bytes: written by the loop, read by the server (thread-safe).

    ``version`` counts the documents published (0: none yet).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: bytes | None = None
        self._scene: bytes | None = None
        self._version = 0

    def set_scene(self, doc: Mapping[str, Any]) -> None:
        data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
        with self._lock:
            self._scene = data

    def publish(self, doc: Mapping[str, Any]) -> int:
        """Serialise ``doc`` (strict JSON) and make it the newest; returns its version."""
        data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
        with self._lock:
            self._version += 1
            self._state = data
            return self._version

    def latest(self) -> tuple[int, bytes | None]:
        """``(version, document)``; ``(0, None)`` before the first."""
        with self._lock:
            return self._version, self._state

    def scene(self) -> bytes | None:
        with self._lock:
            return self._scene


class StatePublisher:
    """Called on the daemon's loop on every pass: trails, the visible-fraction history, the document (module docstring).

    Parameters
    ----------
    daemon : DaemonView
    hub : StateHub
    source : {"daemon", "demo"}
        ``demo``: the visible fraction is the ground truth handed to
        :meth:`add_visible`; ``daemon``: the plan's predicted F
        (:func:`predicted_visible`), one point a daemon second.
    wall : callable returning seconds
        The wall clock that paces publishing (``time.monotonic``).
    tile_url : str or None
        ``web.tile_url``, passed on in the scene.
    """

    def __init__(self, daemon: DaemonView, hub: StateHub, *, source: str = "daemon",
                 wall: Callable[[], float] = time.monotonic, tile_url: str | None = None) -> None:
        self.daemon = daemon
        self.hub = hub
        self.source = source
        self.wall = wall
        self._next_publish_s = -math.inf
        self._trail_at: dict[int, float] = {}
        self.trails: dict[int, deque[tuple[float, float, float]]] = {}
        self.visible: deque[tuple[float, float | None]] = deque(maxlen=_HISTORY_MAX)
        self._parts: _PlanParts | None = None
        self.published = 0
        hub.set_scene(scene_document(daemon.scenario, tile_url=tile_url))

    def add_visible(self, t_s: float, fraction: float | None) -> None:
        """One point of the visible-fraction history (the demo's ground truth; None: no target in the area)."""
        self.visible.append((float(t_s), None if fraction is None else float(fraction)))

    def __call__(self) -> None:
        """One pass of the loop: sample the trails; publish when :data:`PUBLISH_PERIOD_S` has passed."""
        now = self.daemon.clock()
        self._sample_trails(now)
        if self.source != "demo":
            self._sample_predicted(now)
        w = self.wall()
        if w >= self._next_publish_s:
            self._next_publish_s = w + PUBLISH_PERIOD_S
            self.publish()

    def publish(self) -> None:
        """Build the document now and hand it to the hub."""
        self.published += 1
        self.hub.publish(build_state(self.daemon, self._plan_parts(), trails=self.trails, visible=self.visible,
                                     source=self.source, seq=self.published))

    def _plan_parts(self) -> _PlanParts | None:
        plan = self.daemon.plan
        if plan is None:
            return None
        if self._parts is None or self._parts.plan is not plan:
            self._parts = _PlanParts(plan, self.daemon.scenario)
        return self._parts

    def _sample_trails(self, now: float) -> None:
        o = self.daemon.scenario.origin
        for sysid, rec in self.daemon.fleet.vehicles.items():
            if now < self._trail_at.get(sysid, -math.inf) + _TRAIL_SAMPLE_S:
                continue
            snap = rec.telemetry.snapshot()
            if not snap.position_valid:
                continue
            self._trail_at[sysid] = now
            e, n = _enu(o, snap.lat_deg, snap.lon_deg)
            trail = self.trails.setdefault(sysid, deque())
            trail.append((now, e, n))
            while trail and trail[0][0] < now - _TRAIL_KEEP_S:
                trail.popleft()

    def _sample_predicted(self, now: float) -> None:
        parts = self._plan_parts()
        if parts is None or (self.visible and now < self.visible[-1][0] + _TRAIL_SAMPLE_S):
            return
        self.visible.append((now, parts.visible))


def _enu(o: Origin, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    e, n, _ = geodetic_to_enu(lat_deg, lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
    return float(e), float(n)


def build_state(daemon: DaemonView, parts: _PlanParts | None = None, *,
                trails: Mapping[int, Iterable[tuple[float, float, float]]] | None = None,
                visible: Iterable[tuple[float, float | None]] = (), source: str = "daemon", seq: int = 0) -> dict[str, Any]:
    """The state document (README, "Live web map"): call on the daemon's loop.

    Parameters
    ----------
    daemon : DaemonView
    parts : _PlanParts, optional
        The current plan's parts (made from ``daemon.plan`` when not given).
    trails : mapping of sysid to ``(t_s, e_m, n_m)`` samples, optional
    visible : iterable of ``(t_s, fraction or None)``
        The visible-fraction history.
    source : str
    seq : int
        The document's number.

    Returns
    -------
    dict
        Strict-JSON-ready (no NaN, no infinities).
    """
    if parts is None and daemon.plan is not None:
        parts = _PlanParts(daemon.plan, daemon.scenario)
    now = daemon.clock()
    scenario = daemon.scenario
    trails = trails or {}
    vehicles = []
    for row in daemon.status():
        rec = daemon.fleet.vehicles.get(row.sysid)
        snap = rec.telemetry.snapshot() if rec is not None else None
        pos = row.position_m
        circle = None
        if rec is not None and rec.circle is not None:  # the mission it flies (uploaded and verified)
            c = rec.circle
            circle = {"center_m": [_f(c[0], 1), _f(c[1], 1)], "radius_m": _f(c[2], 1), "direction": c[3],
                      "altitude_m": _f(c[4], 1) if len(c) > 4 else None}
        footprint = None
        if pos is not None and snap is not None and snap.position_valid:
            cc = daemon.cameras.get(row.sysid)
            pitch, yaw = -90.0, 0.0
            if cc is not None and cc.reached is not None:
                earth = cc.reached_earth_yaw_deg()
                if earth is not None:
                    pitch, yaw = float(cc.reached.pitch_deg), float(earth)
            fp = camera_footprint(pos, scenario.camera, pitch_deg=pitch, yaw_deg=yaw)
            footprint = None if fp is None else _pts(fp)
        course = snap.course_rad if snap is not None else None
        vehicles.append({
            "sysid": row.sysid,
            "flavour": row.flavour,
            "mode": row.mode,
            "armed": row.armed,
            "lost": row.lost,
            "position_m": None if pos is None else [_f(pos[0], 1), _f(pos[1], 1)],
            "alt_m": None if pos is None else _f(pos[2], 1),
            "lat_deg": _f(snap.lat_deg, 7) if snap is not None and snap.position_valid else None,
            "lon_deg": _f(snap.lon_deg, 7) if snap is not None and snap.position_valid else None,
            "course_rad": _f(course, 4),
            "heading_deg": None if course is None else _f((90.0 - math.degrees(course)) % 360.0, 1),
            "speed_m_s": _f(snap.ground_speed_m_s, 1) if snap is not None else None,
            "trail_m": [[_f(e, 1), _f(n, 1)] for _, e, n in trails.get(row.sysid, ())],
            "group": row.group,
            "circle": circle,
            "planned_circle": parts.circle_of.get(parts.vehicle_group.get(row.sysid, -99)) if parts else None,
            "transition_m": parts.transitions.get(row.sysid) if parts else None,
            "last_upload": row.last_upload,
            "control": row.control,
            "control_note": row.control_note,
            "camera_footprint_m": footprint,
            "position_note": row.position_note,
        })
    est = daemon.tracker.estimates(now)
    ell = track_ellipses(est.covariances)
    excluded = set(daemon.excluded_tracks)
    tracks = []
    for i, tid in enumerate(est.ids.tolist()):
        p, v = est.positions_m[i], est.velocities_m_s[i]
        tracks.append({
            "id": int(tid),
            "position_m": [_f(p[0], 1), _f(p[1], 1)],
            "velocity_m_s": [_f(v[0], 2), _f(v[1], 2)],
            "state": "coasting" if bool(est.coasting[i]) else "confirmed",
            "sigma_m": _f(ell[i, 0], 1),
            "ellipse_m": [_f(ell[i, 0], 1), _f(ell[i, 1], 1), _f(ell[i, 2], 3)],
            "group": parts.track_group.get(int(tid)) if parts else None,
            "excluded": int(tid) in excluded,
        })
    hist = list(visible)
    return {
        "format_version": STATE_FORMAT_VERSION,
        "seq": seq,
        "source": source,
        "time_s": _f(now, 2),
        "plan": daemon.plans,
        "paused": bool(daemon.paused),
        "layout": parts.layout if parts else None,
        "vehicles": vehicles,
        "tracks": tracks,
        "excluded_tracks": sorted(excluded),
        "groups": parts.groups if parts else [],
        "circles": parts.circles if parts else [],
        "warnings": list(daemon.current_warnings()),
        "separation_warnings": list(daemon.separation_warnings()),
        "visible": {
            "kind": "ground_truth" if source == "demo" else "predicted",
            "now": _f(hist[-1][1], 4) if hist else None,
            "history": [[_f(t, 1), _f(f, 4)] for t, f in hist],
        },
    }
