"""Exports of a plan for people and other tools (edge modules: they write files).

:mod:`~gcs_planner.exports.plan_json` (the plan JSON document),
:mod:`~gcs_planner.exports.missions` (QGroundControl ``.plan``, ``QGC WPL 110``),
:mod:`~gcs_planner.exports.geojson` (the scene as GeoJSON) and
:mod:`~gcs_planner.exports.plots` (the scene as a PNG).  The names below are
imported from their modules on first use, so reading a plan's JSON never loads
matplotlib.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "plan_to_json": "plan_json",
    "qgc_plan_document": "missions",
    "wpl_text": "missions",
    "write_qgc_plans": "missions",
    "write_wpl_files": "missions",
    "circle_groups": "geojson",
    "circle_ring": "geojson",
    "scene_geojson": "geojson",
    "write_geojson": "geojson",
    "plot_scene": "plots",
    "scene_figure": "plots",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
