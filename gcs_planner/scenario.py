"""The planning problem: what :func:`~gcs_planner.planning.pipeline.build_plan` needs.

A :class:`Scenario` holds the plan model's inputs (origin, area, city,
airframe, camera, the configured vehicles and targets, the geofence) and the
planner's settings.  It carries nothing of the runtime (MAVLink links and the
signing key, the track feed, the daemon loop, the SITL): those are
:class:`gcs_planner.runtime_config.RuntimeConfig`, loaded beside it by
:func:`gcs_planner.config.load_config`.  The Monte Carlo ships a Scenario to
its workers.

Imports the model and the settings only (trimesh for an annotation).
"""

from __future__ import annotations

__all__ = ["Scenario"]

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .model import Airframe, Area, Building, Camera, Geofence, Origin, Tracks, VehicleState
from .settings import PlannerSettings

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Scenario:
    """A planning problem, validated and in local ENU metres.

    Attributes
    ----------
    name : str
    origin : Origin
    area : Area
    buildings : tuple of Building
    airframe : Airframe
    camera : Camera
    vehicles : tuple of VehicleState
        The configured start states (the daemon replaces them with telemetry).
    targets : Tracks
        The configured targets (the daemon replaces them with the track feed).
    planner : PlannerSettings
    warnings : tuple of str
        What loading found worth telling the operator (targets dropped, ...).
    city_mesh : trimesh.Trimesh or None
        The city as a triangle mesh, when the config gives one.
    line_of_sight_backend : str
        ``planner.line_of_sight``.
    geofence : Geofence or None
    """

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
    geofence: Geofence | None = None
