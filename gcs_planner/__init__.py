"""gcs-planner: a MAVLink ground-control mission planner for fixed-wing UAVs
watching moving ground targets in a city (Kim & Crassidis, FUSION 2010).

The public API is what ``__all__`` lists: the config loader, the planning
problem and the plan model, :func:`build_plan`, the plan JSON, the ``Link``
interface with its pymavlink implementation and in-memory double, and the
exception tree.  Each name is imported from its module on first use, so
``import gcs_planner`` is cheap and loads neither pymavlink nor matplotlib.

>>> from gcs_planner import load_scenario, build_plan    # doctest: +SKIP
>>> scenario = load_scenario("configs/paper.yaml")        # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_MODEL = (
    "Airframe", "Area", "Assignment", "AssignmentResult", "Building", "Camera", "CircleOverlap", "Geofence",
    "Group", "Grouping", "LoiterCircle", "MissionItem", "Origin", "Plan", "Tracks", "Transition", "VehicleState",
)
_ERRORS = ("ConfigError", "GcsPlannerError", "InputError", "LinkError", "PlanningError", "SigningKeyError", "SitlError")

_WHERE: dict[str, str] = {
    **{name: "gcs_planner.model" for name in _MODEL},
    **{name: "gcs_planner.errors" for name in _ERRORS},
    "Scenario": "gcs_planner.scenario",
    "Config": "gcs_planner.config",
    "RuntimeConfig": "gcs_planner.config",
    "load_config": "gcs_planner.config",
    "load_scenario": "gcs_planner.config",
    "PlanningContext": "gcs_planner.planning.pipeline",
    "build_plan": "gcs_planner.planning.pipeline",
    "plan_to_json": "gcs_planner.exports.plan_json",
    "Link": "gcs_planner.mavlink.link",
    "MemoryLink": "gcs_planner.mavlink.link",
    "PymavlinkLink": "gcs_planner.mavlink.link",
    "open_link": "gcs_planner.mavlink.link",
}

__all__ = ["__version__", *sorted(_WHERE)]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
