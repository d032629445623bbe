"""The plan model: frozen dataclasses that flow one way through the pipeline.

tracks -> groups -> circles -> layout -> assignments -> transitions -> mission
items -> geofence check -> plan.

Every value passed between the planning stages is defined here; the stage
modules (:mod:`gcs_planner.planning`) import the model, never the other way
round.  This module imports the standard library and numpy only: nothing else
of the package (not the settings, not the errors), no shapely, no trimesh.
Checks that need more (a geofence polygon's validity, with shapely) belong to
the stage that uses the value (:func:`gcs_planner.planning.geofence.fence_shape`).
The planning problem that holds these values with the planner's settings is
:class:`gcs_planner.scenario.Scenario`.

All positions are local ENU metres about the scenario's origin; courses are
radians counter-clockwise from east (see :mod:`gcs_planner.geo`).  Classes that
hold numpy arrays compare by identity (``eq=False``); their arrays are made
read-only on construction so the frozen promise holds for the contents too.
"""

from __future__ import annotations

__all__ = [
    "NO_TARGETS_GROUP",
    "SHARED_GROUP",
    "Airframe",
    "Area",
    "Assignment",
    "AssignmentResult",
    "Building",
    "Camera",
    "CircleLike",
    "CircleOverlap",
    "CircleSpec",
    "ClipResult",
    "FenceProblem",
    "FleetLayout",
    "Geofence",
    "Gimbal",
    "Group",
    "Grouping",
    "LoiterCircle",
    "LoiterPlan",
    "MissionItem",
    "Origin",
    "PairSeparation",
    "Plan",
    "ProblemKind",
    "SeparationReport",
    "StartSituation",
    "Tracks",
    "Transition",
    "VehicleState",
    "circle_name",
    "group_label",
]

from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

Direction = Literal["cw", "ccw"]
TransitionMethod = Literal["dubins", "tree"]
#: How a start pose lies against its circle (:mod:`gcs_planner.planning.transition`).
StartSituation = Literal["on_circle", "wrong_way", "inside", "outside"]
#: What a :class:`FenceProblem` is about.
ProblemKind = Literal["circle", "circle_altitude", "transition", "item", "item_altitude"]
_MAV_MISSION_TYPE_MISSION = 0  # MAV_MISSION_TYPE_MISSION (gcs_planner.mav_enums; tests/test_architecture.py checks)


def _frozen_array(value: object, dtype: type, shape_tail: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.size == 0:
        arr = arr.reshape((0, *shape_tail))
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class Origin:
    """Origin of the local ENU frame (WGS84)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Area:
    """Axis-aligned operational area X of the paper's eq. (6), ENU m."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    @property
    def center_m(self) -> tuple[float, float]:
        return (0.5 * (self.x_min_m + self.x_max_m), 0.5 * (self.y_min_m + self.y_max_m))

    def contains(self, points_m: np.ndarray) -> np.ndarray:
        """Which points lie inside the area (boundary included).

        Parameters
        ----------
        points_m : (n, 2) float, ENU m

        Returns
        -------
        (n,) bool
        """
        p = np.asarray(points_m, dtype=float).reshape(-1, 2)
        return (
            (p[:, 0] >= self.x_min_m)
            & (p[:, 0] <= self.x_max_m)
            & (p[:, 1] >= self.y_min_m)
            & (p[:, 1] <= self.y_max_m)
        )

    def grown(self, margin_m: float) -> Area:
        """The area grown by ``margin_m`` on every side."""
        return Area(
            x_min_m=self.x_min_m - margin_m,
            x_max_m=self.x_max_m + margin_m,
            y_min_m=self.y_min_m - margin_m,
            y_max_m=self.y_max_m + margin_m,
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Building:
    """One building: a simple polygon footprint extruded from the ground.

    Attributes
    ----------
    footprint_m : (k, 2) float, ENU m
        Vertices of the footprint, k >= 3, not closed (first != last).
    height_m : float
        Roof height above the ground.
    name : str
        Where it came from, for messages (``city.buildings[3]``, ``random[12]``).
    """

    footprint_m: np.ndarray
    height_m: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "footprint_m", _frozen_array(self.footprint_m, float, (2,)))


@dataclass(frozen=True, slots=True, kw_only=True)
class Airframe:
    """A fixed-wing flight envelope: the scenario's (every vehicle's by default) or one vehicle's own.

    Attributes
    ----------
    speed_min_m_s, speed_max_m_s : float, m/s
        The airspeed envelope.
    turn_radius_min_m : float, m
        The tightest turn (at ``speed_max_m_s``): every planned path's curvature
        is at most ``1 / turn_radius_min_m``, every loiter circle's radius at least it.
    altitude_m : float, m above the origin
        The planned altitude: the top of the altitude envelope.
    altitude_min_m : float, m above the origin
        The bottom of the altitude envelope (``<= altitude_m``).
    """

    speed_min_m_s: float
    speed_max_m_s: float
    turn_radius_min_m: float
    altitude_m: float
    altitude_min_m: float = 60.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Gimbal:
    """The camera's two-axis gimbal (the config's ``camera.gimbal``), see :mod:`gcs_planner.planning.gimbal`.

    Attributes
    ----------
    model : "slew" or "ideal"
        How the Monte Carlo and the demo judge visibility: ``slew``, with the
        boresight the commanded gimbal reaches (commands every
        ``1 / command_rate_hz`` s, held in between, slewed at most
        ``slew_rate_deg_s`` per axis inside the limits); ``ideal``, with the
        pointing's choice at once, no limits (the behaviour before issue 14).
    pitch_min_deg, pitch_max_deg : float, deg
        Pitch range: 0 is the horizon, -90 straight down (within [-90, 90]).
    yaw_min_deg, yaw_max_deg : float or None, deg
        Yaw range relative to the aircraft's nose, positive to the right
        (within [-180, 180]); both None: unlimited (continuous yaw).
    slew_rate_deg_s : float, deg/s
        The fastest each axis turns.
    command_rate_hz : float, Hz
        How often the ground station sends a pointing command.
    """

    model: Literal["slew", "ideal"] = "slew"
    pitch_min_deg: float = -90.0
    pitch_max_deg: float = 0.0
    yaw_min_deg: float | None = None
    yaw_max_deg: float | None = None
    slew_rate_deg_s: float = 90.0
    command_rate_hz: float = 2.0

    @property
    def yaw_limited(self) -> bool:
        """Whether the yaw axis has end stops."""
        return self.yaw_min_deg is not None and self.yaw_max_deg is not None


@dataclass(frozen=True, slots=True, kw_only=True)
class Camera:
    """Gimballed camera: a cone of full angle ``fov_deg`` and a maximum slant range.

    ``boresight`` is the pointing policy: ``max_coverage`` (the project's
    default: the cameras are aimed, jointly, so that their cones hold as many
    of the known targets as possible) or ``centroid`` (the paper's reading:
    each camera stares at its group's centroid on the ground).  ``gimbal`` is
    the mount that carries out the pointing (:class:`Gimbal`).
    ``search_weight`` (``max_coverage`` only): each point of a grid over the
    area's free ground, ``search_spacing_m`` apart, counts this much of a
    target when the cones are placed, so that among aims holding about as
    many tracked targets the one looking over more ground wins (targets a
    GMTI radar has lost, stopped or hidden, are still there); 0 turns it off.
    The default, 0.02, was chosen on the design seed 777 (README, "Figure 8").
    ``aim_candidates`` (``max_coverage`` only): the most targets whose
    directions are tried as a camera's axis; with more targets than this,
    that many of those the camera can see, evenly spread through the list, are
    tried (issue 17: the cost is candidates x points per camera, not targets
    squared).
    """

    fov_deg: float
    range_max_m: float
    boresight: Literal["centroid", "max_coverage"] = "max_coverage"
    gimbal: Gimbal = Gimbal()
    search_weight: float = 0.02
    search_spacing_m: float = 25.0
    aim_candidates: int = 256


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleState:
    """An aircraft's pose as the planner sees it.

    Attributes
    ----------
    id, sysid : int
    position_m : (float, float), ENU m
    course_rad : float, rad CCW from east
    speed_m_s : float, m/s
    alt_m : float, m above the origin
    flavour : "ardupilot" or "px4"
    airframe : Airframe or None
        The aircraft's own envelope (a mixed fleet, the config's
        ``vehicles[].airframe``); None: the scenario's.  Every stage reads
        ``vehicle.airframe or scenario.airframe``.
    altitude_request_m : float or None, m above the origin
        The altitude asked for in the config (``vehicles[].alt_m``), honoured
        by the altitude layers (:mod:`gcs_planner.planning.separation`) as a
        request; None: none.
    """

    id: int
    sysid: int
    position_m: tuple[float, float]
    course_rad: float
    speed_m_s: float
    alt_m: float
    flavour: Literal["ardupilot", "px4"] = "ardupilot"
    airframe: Airframe | None = None
    altitude_request_m: float | None = None
    wind_m_s: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Tracks:
    """Ground target tracks at one instant.

    Attributes
    ----------
    ids : (n,) int
    positions_m : (n, 2) float, ENU m
    velocities_m_s : (n, 2) float, ENU m/s
    """

    ids: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", _frozen_array(self.ids, np.int64, ()))
        object.__setattr__(self, "positions_m", _frozen_array(self.positions_m, float, (2,)))
        object.__setattr__(self, "velocities_m_s", _frozen_array(self.velocities_m_s, float, (2,)))
        n = len(self.ids)
        if self.positions_m.shape != (n, 2) or self.velocities_m_s.shape != (n, 2):
            raise ValueError(
                f"Tracks: ids {self.ids.shape}, positions_m {self.positions_m.shape} and "
                f"velocities_m_s {self.velocities_m_s.shape} disagree"
            )

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, mask: np.ndarray) -> Tracks:
        """The tracks selected by a boolean mask or an index array."""
        return Tracks(
            ids=self.ids[mask],
            positions_m=self.positions_m[mask],
            velocities_m_s=self.velocities_m_s[mask],
        )

    @staticmethod
    def empty() -> Tracks:
        return Tracks(ids=np.zeros(0, np.int64), positions_m=np.zeros((0, 2)), velocities_m_s=np.zeros((0, 2)))


@dataclass(frozen=True, slots=True, kw_only=True)
class Group:
    """One target subgroup.

    Attributes
    ----------
    id : int
        0-based group number within its grouping.
    target_ids : tuple of int
        Track ids in the group, ascending.
    members : tuple of int
        Row indices of those tracks in the grouped :class:`Tracks`.
    centroid_m : (float, float), ENU m
    """

    id: int
    target_ids: tuple[int, ...]
    members: tuple[int, ...]
    centroid_m: tuple[float, float]


StopReason = Literal[
    "reached_groups",
    "no_positive_split",
    "fewer_targets_than_groups",
    "no_targets",
]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Grouping:
    """Result of grouping the targets.

    Attributes
    ----------
    groups : tuple of Group
    modularity : float
        Newman's Q of the partition on the graph below.
    edges : (m, 2) int
        Undirected edges of the target graph, as row indices into the tracks,
        ``edges[:, 0] < edges[:, 1]``.
    graph : str
        How the graph was built: ``delaunay``, ``delaunay+duplicates``,
        ``path`` (collinear or coincident points) or ``empty``.
    stop_reason : str
        Why splitting stopped: ``reached_groups``, ``no_positive_split`` (the
        paper's criterion: no split raises Q), ``fewer_targets_than_groups`` or
        ``no_targets``.
    n_requested : int
    refined : bool
    """

    groups: tuple[Group, ...]
    modularity: float
    edges: np.ndarray
    graph: str
    stop_reason: StopReason
    n_requested: int
    refined: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "edges", _frozen_array(self.edges, np.int64, (2,)))

    def labels(self, n_targets: int) -> np.ndarray:
        """Group id of every target row, shape (n_targets,) int."""
        out = np.full(n_targets, -1, dtype=np.int64)
        for g in self.groups:
            out[list(g.members)] = g.id
        return out


# --------------------------------------------------------------------------- stage results


# group ids that are not a group of targets (LoiterCircle.group, Assignment.group_id)

SHARED_GROUP = -2
"""Group id of the shared circle (every vehicle flies it; no single group owns it)."""

NO_TARGETS_GROUP = -1
"""Group id of the circle over the area's centre planned when there are no targets ("idle")."""


def group_label(group: int) -> str:
    """A group as an operator reads it: its id, ``shared`` (:data:`SHARED_GROUP`) or ``idle`` (:data:`NO_TARGETS_GROUP`)."""
    if group == SHARED_GROUP:
        return "shared"
    if group == NO_TARGETS_GROUP:
        return "idle"
    return str(int(group))


def circle_name(group: int) -> str:
    """The loiter circle of a group in a sentence: ``loiter circle of group 3``, ``shared loiter circle``."""
    if group in (SHARED_GROUP, NO_TARGETS_GROUP):
        return f"{group_label(group)} loiter circle"
    return f"loiter circle of group {int(group)}"


class CircleLike(Protocol):
    """What the transition, assignment and mission code need of a loiter circle."""

    @property
    def center_m(self) -> tuple[float, float] | np.ndarray: ...  # (2,) ENU m

    @property
    def radius_m(self) -> float: ...

    @property
    def altitude_m(self) -> float: ...  # above the origin / home

    @property
    def direction(self) -> str: ...  # "cw" or "ccw"


@dataclass(frozen=True, slots=True, kw_only=True)
class CircleSpec:
    """A plain loiter circle (any object with these attributes will do).

    Attributes
    ----------
    center_m : (float, float), ENU m
    radius_m : float, m
    altitude_m : float, m above home
    direction : "cw" or "ccw"
    """

    center_m: tuple[float, float]
    radius_m: float
    altitude_m: float
    direction: Direction = "ccw"


@dataclass(frozen=True, slots=True, kw_only=True)
class LoiterCircle:
    """The loiter circle chosen for one group.

    Attributes
    ----------
    group : int
        The group's id.
    center_m : (float, float), ENU m
    radius_m : float, m
        ``airframe.turn_radius_min_m`` (the scenario's); grown after the
        assignment to the largest minimum turn radius of the aircraft assigned
        to it when that is wider (a mixed fleet).
    altitude_m : float, m
    direction : {"ccw", "cw"}
    visibility : float
        V at the chosen centre, in [0, 1].
    visibility_centroid : float
        V of the circle centred on the group's centroid.
    visibility_paper : float or None
        V at the paper method's centre (None when it was not run).
    center_paper_m : (float, float) or None, ENU m
        The paper method's centre.
    mean_slant_range_m : float, m
        Mean UAV-target distance (3-D, UAV at ``altitude_m``, targets on the
        ground) over the K circle points and the targets in the objective
        (:func:`~gcs_planner.planning.loiter.mean_slant_range`); at least ``altitude_m``.  NaN when the
        objective has no targets.
    aim_m : (float, float), ENU m
        Where the camera is aimed (the centroid of the targets in the objective).
    n_targets : int
        Targets in the objective (the group's targets on free ground).
    evaluations : int
        Centres whose V (full or screening) was computed.
    """

    group: int
    center_m: tuple[float, float]
    radius_m: float
    altitude_m: float
    direction: Literal["ccw", "cw"]
    visibility: float
    visibility_centroid: float
    visibility_paper: float | None
    center_paper_m: tuple[float, float] | None
    mean_slant_range_m: float
    aim_m: tuple[float, float]
    n_targets: int
    evaluations: int


@dataclass(frozen=True, slots=True, kw_only=True)
class CircleOverlap:
    """Two circles closer than the sum of their radii.

    Attributes
    ----------
    groups : (int, int)
        The two groups' ids, ascending.
    distance_m : float, m
        Distance between the centres.
    """

    groups: tuple[int, int]
    distance_m: float


@dataclass(frozen=True, slots=True, kw_only=True)
class LoiterPlan:
    """Circles for all groups.

    Attributes
    ----------
    circles : tuple of LoiterCircle
        In the order of the groups given.
    overlaps : tuple of CircleOverlap
    warnings : tuple of str
    """

    circles: tuple[LoiterCircle, ...]
    overlaps: tuple[CircleOverlap, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class FleetLayout:
    """The layout chosen for the fleet.

    Attributes
    ----------
    kind : {"groups", "shared"}
    circles : tuple of LoiterCircle
        The per-group circles, or the one shared circle (group :data:`~gcs_planner.planning.layout.SHARED_GROUP`,
        its ``visibility`` the fleet's ``F``).
    visibility_groups : float or None
        ``F`` of the per-group circles (None when not scored).
    visibility_shared : float or None
        ``F`` of the shared circle flown or proposed (None when not scored).
    kept : bool
        The previous plan's shared circle was kept (hysteresis).
    """

    kind: Literal["groups", "shared"]
    circles: tuple[LoiterCircle, ...]
    visibility_groups: float | None
    visibility_shared: float | None
    kept: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class Assignment:
    """One vehicle's group.

    Attributes
    ----------
    vehicle_id : int
    group_id : int
    slot : int
        Position among the vehicles sharing the group's circle (0 leads).
    n_sharing : int
        How many vehicles share the circle.
    join_angle_rad : float or None
        Join point to plan the transition to (polar angle about the centre,
        ``[0, 2 pi)``); ``None`` for the optimal join (slot 0).
    phase_rad : float
        Loiter phase ``psi`` (module docstring) of the planned join, ``[0, 2 pi)``.
    transition_time_s : float, s
        Time of the planned (Dubins) transition.
    phase_error_rad : float, rad
        How far the planned join's phase misses the even spacing (0 for slot 0).
    continued : bool
        The group continues the vehicle's previous group (by target overlap).
    """

    vehicle_id: int
    group_id: int
    slot: int
    n_sharing: int
    join_angle_rad: float | None
    phase_rad: float
    transition_time_s: float
    phase_error_rad: float
    continued: bool


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AssignmentResult:
    """The assignment of one planning cycle.

    Attributes
    ----------
    assignments : tuple of Assignment
        One per vehicle, in the order of the vehicles given.
    unplanned_groups : tuple of int
        Groups no vehicle was assigned (more groups than vehicles).
    times_s : (n_vehicles, n_groups) float, s
        Optimal transition time of every vehicle to every group's circle.
    total_time_s : float, s
        Sum of the planned transition times.
    warnings : tuple of str
    """

    assignments: tuple[Assignment, ...]
    unplanned_groups: tuple[int, ...]
    times_s: np.ndarray
    total_time_s: float
    warnings: tuple[str, ...] = ()

    def by_vehicle(self) -> dict[int, Assignment]:
        return {a.vehicle_id: a for a in self.assignments}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Transition:
    """One vehicle's path onto its circle.

    Attributes
    ----------
    vehicle_id : int
    method : "dubins" or "tree"
    join_time_s : float, s
        Time from now to the join (the last state).
    states : (T, 5) float
        Columns ``t_s, x_m, y_m, course_rad, speed_m_s``: every
        ``sample_period_s`` from 0, then the join instant; course unwrapped
        along the path.
    pieces : (K, 2) float
        The path as constant-curvature pieces, columns ``length_m,
        curvature_1_m`` (+ turns left), from the first state.
    join_angle_rad : float
        Polar angle of the last state about the circle's centre, ``[0, 2 pi)``.
    start : str
        The start situation (:data:`StartSituation`; :mod:`gcs_planner.planning.transition`).
    converged : bool
        Whether the path ends on the circle in the loiter direction.
    word : str
        The Dubins word (``"RSL"``), ``""`` for a tree path or an instant join.
    wind_m_s : (east, north) float, ENU m/s
        The steady wind the path was planned in (zero: calm air, air == ground).
        In wind ``pieces`` are the AIR-frame path from the first state's
        position, flown at ``airspeed_m_s``; the ground track (``states``) is
        the air path plus ``wind_m_s * t``.
    airspeed_m_s : float or None, m/s
        The constant airspeed flown in wind; None in calm air (``speed_m_s``).
    """

    vehicle_id: int
    method: TransitionMethod
    join_time_s: float
    states: np.ndarray
    pieces: np.ndarray
    join_angle_rad: float
    start: StartSituation
    converged: bool
    word: str = ""
    wind_m_s: tuple[float, float] = (0.0, 0.0)
    airspeed_m_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("states", "pieces"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def speed_m_s(self) -> float:
        return float(self.states[0, 4])


@dataclass(frozen=True, slots=True, kw_only=True)
class MissionItem:
    """One mission item with the fields of MAVLink's MISSION_ITEM_INT.

    Attributes
    ----------
    seq : int
    frame : int
        ``MAV_FRAME``.
    command : int
        ``MAV_CMD``.
    current, autocontinue : int (0 or 1)
    param1, param2, param3, param4 : float
    x, y : int
        Latitude and longitude, degrees x 1e7 (0 where unused).
    z : float
        Altitude, m, in the frame's sense: above mean sea level in ``MAV_FRAME_GLOBAL(_INT)``
        (the planner's transition and loiter: ``origin.alt_m`` plus the planned altitude),
        above home in ``MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)`` (PX4's landing sequence).
    mission_type : int
        ``MAV_MISSION_TYPE``.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = _MAV_MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    def to_json(self) -> dict[str, Any]:
        """The item as a JSON-ready dict (the plan JSON's ``missions[].items[]``)."""
        return asdict(self)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Geofence:
    """A horizontal polygon and an altitude band, local ENU metres.

    The value only: the geometry (is the polygon simple, how far is a point
    from the boundary, does a circle fit) is
    :mod:`gcs_planner.planning.geofence`'s, which checks the fence before it
    measures anything (:func:`~gcs_planner.planning.geofence.fence_shape`) and
    raises :class:`~gcs_planner.errors.InputError` for a bad one.

    Attributes
    ----------
    polygon_m : (k, 2) float, ENU m
        A simple polygon (either orientation, not closed: the last vertex is
        joined to the first), at least 3 vertices, non-zero area.
    alt_min_m, alt_max_m : float, m above the origin
    margin_m : float, m
        Keep this far inside the polygon.
    """

    polygon_m: np.ndarray
    alt_min_m: float
    alt_max_m: float
    margin_m: float = 0.0

    def __post_init__(self) -> None:
        poly = np.array(self.polygon_m, dtype=float, copy=True)
        poly.setflags(write=False)
        object.__setattr__(self, "polygon_m", poly)

    @classmethod
    def box(
        cls, x_m: tuple[float, float], y_m: tuple[float, float], *, alt_min_m: float, alt_max_m: float, margin_m: float = 0.0
    ) -> Geofence:
        """An axis-aligned box ``[x_min, x_max] x [y_min, y_max]``."""
        (x0, x1), (y0, y1) = x_m, y_m
        return cls(polygon_m=np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), alt_min_m=alt_min_m, alt_max_m=alt_max_m, margin_m=margin_m)

    @classmethod
    def from_area(cls, area: Area, *, grow_m: float, alt_min_m: float, alt_max_m: float, margin_m: float = 0.0) -> Geofence:
        """The operational area grown by ``grow_m`` on every side (the default fence)."""
        g = area.grown(grow_m)
        return cls.box((g.x_min_m, g.x_max_m), (g.y_min_m, g.y_max_m), alt_min_m=alt_min_m, alt_max_m=alt_max_m, margin_m=margin_m)

    def altitude_ok(self, alt_m: float | np.ndarray) -> np.ndarray:
        """Whether altitudes (m above the origin) are inside the band, to 1e-9 m; same shape as ``alt_m``, bool."""
        a = np.asarray(alt_m, dtype=float)
        return (a >= self.alt_min_m - 1e-9) & (a <= self.alt_max_m + 1e-9)


@dataclass(frozen=True, slots=True, kw_only=True)
class FenceProblem:
    """One way a plan breaks the fence.

    Attributes
    ----------
    kind : "circle", "circle_altitude", "transition", "item" or "item_altitude"
    vehicle_id : int or None
        None for a circle no vehicle is assigned to yet.
    group : int or None
        The circle's group, for circle problems.
    seq : int or None
        The mission item, for item problems; the state index for transitions.
    position_m : (float, float) or None, ENU m
    excess_m : float, m
        How far it is out (horizontally: beyond boundary - margin, including a
        loiter radius; vertically: beyond the band).
    message : str
        One line for the log.
    """

    kind: ProblemKind
    vehicle_id: int | None
    group: int | None
    seq: int | None
    position_m: tuple[float, float] | None
    excess_m: float
    message: str


@dataclass(frozen=True, slots=True, kw_only=True)
class ClipResult:
    """The outcome of :func:`clip_circle`.

    Attributes
    ----------
    circle : LoiterCircle or None
        The circle inside the fence (the input when it already was); None when
        no position fits it.
    moved_m : float, m
        How far the centre moved.
    altitude_changed : bool
    message : str
        One line for the log (empty when nothing changed).
    """

    circle: LoiterCircle | None
    moved_m: float
    altitude_changed: bool
    message: str


@dataclass(frozen=True, slots=True, kw_only=True)
class PairSeparation:
    """The predicted separation of one pair of aircraft.

    Attributes
    ----------
    vehicles : (int, int)
    min_horizontal_m, min_horizontal_at_s : float
        The closest horizontal distance and when (s from now).
    min_vertical_m, min_vertical_at_s : float
        The closest vertical distance and when.
    closest_m, closest_at_s : float
        The closest 3-D distance and when.
    loss_s : float, s
        Time inside both minima, all of it.
    initial_loss_s : float, s
        The part of it already under way at the start (they start closer
        than the minima and separate as they reach their layers).
    conflict_at_s : float or None
        When a loss other than the initial one begins (None: none).
    """

    vehicles: tuple[int, int]
    min_horizontal_m: float
    min_horizontal_at_s: float
    min_vertical_m: float
    min_vertical_at_s: float
    closest_m: float
    closest_at_s: float
    loss_s: float
    initial_loss_s: float
    conflict_at_s: float | None

    @property
    def conflict(self) -> bool:
        return self.conflict_at_s is not None


@dataclass(frozen=True, slots=True, kw_only=True)
class SeparationReport:
    """The predicted separation of every pair of a plan.

    Attributes
    ----------
    horizontal_m, vertical_m : float, m
        The minima checked.
    horizon_s : float, s
        How far ahead the paths were predicted.
    pairs : tuple of PairSeparation
    """

    horizontal_m: float
    vertical_m: float
    horizon_s: float
    pairs: tuple[PairSeparation, ...] = ()

    @property
    def conflicts(self) -> tuple[PairSeparation, ...]:
        return tuple(p for p in self.pairs if p.conflict)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Plan:
    """One planning cycle's output.

    Attributes
    ----------
    grouping : Grouping
        Groups of the targets inside the area.
    tracks : Tracks
        The tracks that were grouped (inside the area), rows as in ``grouping``.
    outside_ids : tuple of int
        Track ids outside the operational area, not planned for.
    circles : tuple of LoiterCircle
        One per group, in group order (one over the area's centre, group -1,
        when there are no targets; one shared by every vehicle, group -2,
        when ``layout`` is ``shared``).
    overlaps : tuple of CircleOverlap
    assignment : AssignmentResult or None
        None when there are no vehicles.
    transitions : tuple of Transition
        One per assigned vehicle.
    missions : dict of vehicle id to tuple of MissionItem
    timing_ms : dict of str to float
        Wall time of each stage, measured with the caller's clock.
    warnings : tuple of str
    layout : {"groups", "shared"}
        The fleet layout (:mod:`gcs_planner.planning.layout`).
    altitudes_m : dict of vehicle id to float, m above the origin
        The altitude layer each assigned vehicle flies
        (:mod:`gcs_planner.planning.separation`).
    separation : SeparationReport or None
        The predicted separation of every pair (None without vehicles).
    """

    grouping: Grouping
    tracks: Tracks
    outside_ids: tuple[int, ...]
    timing_ms: dict[str, float]
    circles: tuple[LoiterCircle, ...] = ()
    overlaps: tuple[CircleOverlap, ...] = ()
    assignment: AssignmentResult | None = None
    transitions: tuple[Transition, ...] = ()
    missions: dict[int, tuple[MissionItem, ...]] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    layout: str = "groups"
    altitudes_m: dict[int, float] = field(default_factory=dict)
    separation: SeparationReport | None = None
