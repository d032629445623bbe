"""Monte Carlo files: per-map npz + json, summary.json, and their independent check.

``DIR/maps/map-NNN.npz``: ``t_s (T,)``, ``targets_xy_m (T, n, 2)`` float32,
``in_area (T, n)`` bool, ``uav_xyz_m (T, a, 3)`` float32,
``camera_boresight (T, a, 3)`` float32 (unit vectors the cameras looked along:
reached by the gimbals, or chosen with ``camera.gimbal.model: ideal``),
``camera_command (T, a, 3)`` float32 (the boresights last commanded),
``visible (T, n)`` bool as the simulator judged it.  ``DIR/maps/map-NNN.json``: ``buildings``
(``footprint_m``, ``height_m``), ``area``, ``camera``, ``airframe``,
``targets_speed_max_m_s`` and a few more facts (``line_of_sight``, ``mean``).
:func:`recompute_map` redoes the judgement from these two files alone.
"""

from __future__ import annotations

__all__ = ["load_map", "map_paths", "recompute_map", "summary_document", "versions", "write_map", "write_summary"]

import json
import math
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.model import Building, Camera
from gcs_planner.planning.camera import judge_visible
from gcs_planner.planning.line_of_sight import LineOfSight

from .metrics import Summary, visible_fraction
from .montecarlo import MapResult


def map_paths(out_dir: Path, index: int) -> tuple[Path, Path, Path]:
    """``maps/map-NNN.npz``, ``.json`` and ``.png`` of map ``index``."""
    base = Path(out_dir) / "maps" / f"map-{index:03d}"
    return base.with_suffix(".npz"), base.with_suffix(".json"), base.with_suffix(".png")


def write_map(out_dir: Path, result: MapResult) -> None:
    """Write one map's npz and json."""
    npz, js, _ = map_paths(out_dir, result.index)
    npz.parent.mkdir(parents=True, exist_ok=True)
    npz.write_bytes(result.npz)
    js.write_text(json.dumps(result.meta, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def load_map(npz_path: Path, json_path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the facts of one exported map."""
    with np.load(npz_path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(Path(json_path).read_text(encoding="utf-8"))
    return arrays, meta


def recompute_map(arrays: dict[str, np.ndarray], meta: dict[str, Any], *, backend: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Judge visibility again from the exports alone.

    Parameters
    ----------
    arrays, meta : as :func:`load_map` returns
    backend : str, optional
        Line-of-sight backend; default the one the simulator used.

    Returns
    -------
    visible : (T, n) bool
    fraction : (T,) float
        ``|visible & in_area| / |in_area|`` per second, ``in_area`` recomputed
        from the positions and the area.
    """
    buildings = [Building(footprint_m=np.asarray(b["footprint_m"], float), height_m=float(b["height_m"])) for b in meta["buildings"]]
    los = LineOfSight.from_buildings(buildings, backend=backend or meta.get("line_of_sight", "auto"))
    cam = meta["camera"]
    camera = Camera(fov_deg=float(cam["fov_deg"]), range_max_m=float(cam["range_max_m"]))
    xy = arrays["targets_xy_m"].astype(np.float64)
    uav = arrays["uav_xyz_m"].astype(np.float64)
    bore = arrays["camera_boresight"].astype(np.float64)
    n_t, n = xy.shape[:2]
    visible = np.zeros((n_t, n), bool)
    for t in range(n_t):
        visible[t] = judge_visible(los, uav[t], bore[t], xy[t], camera)  # the simulator's judge
    a = meta["area"]
    in_area = (xy[..., 0] >= a["x_m"][0]) & (xy[..., 0] <= a["x_m"][1]) & (xy[..., 1] >= a["y_m"][0]) & (xy[..., 1] <= a["y_m"][1])
    return visible, visible_fraction(visible, in_area)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def versions() -> dict[str, str | None]:
    """The versions of Python and the packages a run depends on (``summary.json``, ``sweep.json``)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for d in ("gcs-planner", "numpy", "scipy", "shapely", "trimesh", "embreex", "pymavlink", "dask", "distributed"):
        out[d] = _version(d)
    return out


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _list(a: np.ndarray) -> list[float | None]:
    return [_finite(float(v)) for v in a]


def summary_document(
    summary: Summary, results: list[MapResult], *, config: dict[str, Any], wall_s: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The ``summary.json`` document (NaN written as null)."""
    built = np.array([r.built_fraction for r in results])
    inside = np.array([float(np.mean(r.n_inside)) for r in results])
    stages: dict[str, float] = {}
    plan_ms: dict[str, float] = {}
    for r in results:
        for k, v in r.timing_s.items():
            stages[k] = stages.get(k, 0.0) + v
        for k, v in r.plan_timing_ms.items():
            plan_ms[k] = plan_ms.get(k, 0.0) + v
    doc = {
        "mean": _finite(summary.mean),
        "std": _finite(summary.std),
        "lower_3sigma": _finite(summary.lower_3sigma),
        "per_second": {
            "t_s": summary.t_s.tolist(),
            "mean": _list(summary.per_second_mean),
            "std": _list(summary.per_second_std),
            "lower_3sigma": _list(summary.per_second_lower_3sigma),
        },
        "per_map_mean": _list(summary.per_map_mean),
        "built_fraction": {"mean": _finite(float(built.mean())), "min": _finite(float(built.min())), "max": _finite(float(built.max())),
                           "per_map": built.tolist()},
        "targets_inside": {"mean": _finite(float(inside.mean())), "per_map": inside.tolist()},
        "targets_population": [r.n_targets for r in results],
        **_separation(results),
        "plans": sum(r.plans for r in results),
        "plan_failures": sum(r.plan_failures for r in results),
        "paper": {"mean": 0.80, "lower_3sigma": 0.50},
        "config": config,
        "versions": versions(),
        "wall_s": wall_s,
        "maps_per_minute": 60.0 * len(results) / wall_s if wall_s > 0 else None,
        "stage_s": stages,
        "planner_stage_ms": plan_ms,
    }
    if extra:
        doc.update(extra)
    return doc


def _separation(results: list[MapResult]) -> dict[str, Any]:
    """``min_separation_m`` and ``separation_losses``, overall and per map (seconds from 10 s on)."""
    per_min = [r.separation.min_separation_m if r.separation else None for r in results]
    per_loss = [r.separation.separation_losses if r.separation else 0 for r in results]
    known = [m for m in per_min if m is not None]
    return {
        "min_separation_m": {"min": min(known) if known else None, "per_map": per_min},
        "separation_losses": {"total": int(sum(per_loss)), "maps_with_losses": int(sum(1 for x in per_loss if x)),
                              "per_map": per_loss},
    }


def write_summary(out_dir: Path, document: dict[str, Any]) -> Path:
    """Write ``DIR/summary.json``."""
    path = Path(out_dir) / "summary.json"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc}") from exc
    return path
