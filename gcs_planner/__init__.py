"""gcs-planner: a MAVLink ground-control mission planner for fixed-wing UAVs
watching moving ground targets in a city (Kim & Crassidis, FUSION 2010)."""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"
