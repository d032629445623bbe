"""The plan model: frozen dataclasses that flow one way through the pipeline.

tracks -> groups -> circles -> assignments -> transitions -> mission items.

All positions are local ENU metres about the scenario's origin; courses are
radians counter-clockwise from east (see :mod:`gcs_planner.geo`).  Classes that
hold numpy arrays compare by identity (``eq=False``); their arrays are made
read-only on construction so the frozen promise holds for the contents too.
"""

from __future__ import annotations

__all__ = [
    "Airframe",
    "Area",
    "Building",
    "Camera",
    "Group",
    "Grouping",
    "Origin",
    "Plan",
    "Scenario",
    "Tracks",
    "VehicleState",
]

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from .settings import DaemonSettings, LinkSettings, PlannerSettings, TrackSettings
from .sitl_settings import SitlSettings

if TYPE_CHECKING:  # the plan's later stages are defined by the modules that compute them
    import trimesh

    from .planning.assign import AssignmentResult
    from .planning.geofence import Geofence
    from .planning.loiter import CircleOverlap, LoiterCircle
    from .planning.missions import MissionItem
    from .planning.transition import Transition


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
    """Fixed-wing flight envelope shared by every vehicle."""

    speed_min_m_s: float
    speed_max_m_s: float
    turn_radius_min_m: float
    altitude_m: float


@dataclass(frozen=True, slots=True, kw_only=True)
class Camera:
    """Gimballed camera: a cone of full angle ``fov_deg`` and a maximum slant range.

    ``boresight`` is the pointing policy: ``max_coverage`` (the project's
    default: the cameras are aimed, jointly, so that their cones hold as many
    of the known targets as possible) or ``centroid`` (the paper's reading:
    each camera stares at its group's centroid on the ground).
    """

    fov_deg: float
    range_max_m: float
    boresight: Literal["centroid", "max_coverage"] = "max_coverage"


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleState:
    """An aircraft's pose as the planner sees it."""

    id: int
    sysid: int
    position_m: tuple[float, float]
    course_rad: float
    speed_m_s: float
    alt_m: float
    flavour: Literal["ardupilot", "px4"] = "ardupilot"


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


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Scenario:
    """Everything a planning run needs, validated and in local ENU metres."""

    name: str
    origin: Origin
    area: Area
    buildings: tuple[Building, ...]
    airframe: Airframe
    camera: Camera
    vehicles: tuple[VehicleState, ...]
    targets: Tracks
    planner: PlannerSettings
    warnings: tuple[str, ...] = ()
    city_mesh: trimesh.Trimesh | None = None
    line_of_sight_backend: str = "auto"
    sitl: SitlSettings = field(default_factory=SitlSettings)
    geofence: Geofence | None = None
    link: LinkSettings = field(default_factory=LinkSettings)
    tracks: TrackSettings = field(default_factory=TrackSettings)
    daemon: DaemonSettings = field(default_factory=DaemonSettings)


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
