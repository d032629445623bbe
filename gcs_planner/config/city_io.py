"""Reading city meshes from files (the I/O edge of :mod:`gcs_planner.planning.city`).

Any format trimesh loads (OBJ, STL, PLY, OFF, GLB/glTF, ...) is accepted; a
scene of several meshes is merged into one.  The mesh must already be in the
scenario's local ENU metres (x east, y north, z up, ground at z = 0).
"""

from __future__ import annotations

__all__ = ["load_mesh_file"]

from pathlib import Path

import numpy as np
import trimesh

from ..errors import InputError


def load_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Load a city mesh.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    trimesh.Trimesh
        In the file's coordinates, taken as local ENU metres.  Oddities that do
        not stop line of sight (an open mesh) are reported by
        :func:`gcs_planner.planning.city.mesh_problems`, not here.

    Raises
    ------
    InputError
        The file is missing, unreadable, of an unknown format, holds no
        triangles, or has non-finite vertices.  The message names the file.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such mesh file")
    if not p.is_file():
        raise InputError(f"{p}: is not a file")
    try:
        loaded = trimesh.load(p, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds (ValueError, KeyError, NotImplementedError, ...)
        raise InputError(f"{p}: not a readable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{p}: holds no triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) == 0:
        raise InputError(f"{p}: the mesh has no faces")
    if not np.isfinite(loaded.vertices).all():
        raise InputError(f"{p}: the mesh has non-finite (NaN or infinite) vertex coordinates")
    return loaded
