"""Line of sight and the camera model, under their former single name.

The code lives in :mod:`.line_of_sight` (the :class:`LineOfSight` engine and
its embree / numpy / trimesh backends) and :mod:`.camera` (the camera model,
pointing and the visibility judge), as ``trimesh.ray`` splits its
intersectors; this module re-exports their public names so that
``from gcs_planner.planning.visibility import ...`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "BACKENDS",
    "END_CLEARANCE_M",
    "LineOfSight",
    "LosFn",
    "boresight_max_coverage",
    "boresight_towards",
    "camera_visible",
    "embree_available",
    "in_camera_cone",
    "judge_visible",
    "point_cameras",
]

from .camera import (
    LosFn,
    boresight_max_coverage,
    boresight_towards,
    camera_visible,
    in_camera_cone,
    judge_visible,
    point_cameras,
)
from .line_of_sight import BACKENDS, END_CLEARANCE_M, LineOfSight, embree_available
