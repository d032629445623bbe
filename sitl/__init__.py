"""Built-in fixed-wing SITL that speaks MAVLink like ArduPlane (``gcs-sitl``).

Modules: :mod:`~sitl.dynamics` (point-mass fleet), :mod:`~sitl.guidance`
(L1 waypoint and loiter, altitude hold), :mod:`~sitl.autopilot` (modes,
arming, mission executor), :mod:`~sitl.mission` and
:mod:`~sitl.mission_server` (mission storage and protocol),
:mod:`~sitl.server` (one vehicle's MAVLink endpoint), :mod:`~sitl.params`, :mod:`~sitl.settings` (the ``sitl:`` config section),
:mod:`~sitl.world` (targets), :mod:`~sitl.gmti` (detections and the JSON-lines
feed), :mod:`~sitl.clock`, :mod:`~sitl.sim` (the whole simulation and ground
truth), :mod:`~sitl.endpoints` (sockets), :mod:`~sitl.cli` and
:mod:`~sitl.testing` (a lock-step ground station for tests).
"""

import importlib
from typing import Any

__all__ = ["GroundTruth", "Simulation", "run"]


def __getattr__(name: str) -> Any:
    """The names above, imported from :mod:`sitl.sim` on first use (so that
    ``sitl.settings``, which the planner's config reads, loads on its own)."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module("sitl.sim"), name)
