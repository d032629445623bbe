"""Exports of a plan for other tools: QGroundControl ``.plan``, ``QGC WPL 110``,
GeoJSON and a PNG of the scene.

An edge module: it writes files and draws with matplotlib (the Agg canvas,
no global backend switch).  Inputs are plain: the :class:`~gcs_planner.model.Scenario`,
the grouped :class:`~gcs_planner.model.Tracks` and :class:`~gcs_planner.model.Grouping`,
one circle per group (anything with ``center_m``, ``radius_m``, ``altitude_m``,
``direction``), the :class:`~gcs_planner.planning.transition.Transition` list
and each vehicle's mission items.

File formats:

* ``.plan``: QGroundControl's JSON plan (``fileType: "Plan"``, mission
  ``version 2``), one per vehicle.  Items are ``SimpleItem`` with
  ``params = [p1, p2, p3, p4, lat_deg, lon_deg, alt_m]`` and the float frames
  (``MAV_FRAME_GLOBAL_RELATIVE_ALT`` for the ``_INT`` one); an ArduPilot home
  item becomes ``plannedHomePosition`` instead of an item.
* ``.waypoints``: ``QGC WPL 110``, tab-separated ``seq current frame command
  p1 p2 p3 p4 lat lon alt autocontinue``, what MAVProxy's ``wp load`` and
  Mission Planner read; items as built (ArduPilot's item 0 is home).
* GeoJSON: a FeatureCollection in WGS84 ``[lon, lat]``; every feature has a
  ``kind`` property: ``building``, ``target``, ``centroid``, ``circle``
  (polygon), ``circle_center``, ``transition`` (line string).
"""

from __future__ import annotations

__all__ = [
    "plot_scene",
    "qgc_plan_document",
    "scene_geojson",
    "wpl_text",
    "write_geojson",
    "write_qgc_plans",
    "write_wpl_files",
]

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .geo import enu_to_geodetic
from .mav_enums import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_TYPE_FIXED_WING,
)
from .model import Grouping, Origin, Scenario, Tracks
from .planning.missions import Flavour, MissionItem
from .planning.transition import CircleLike, Transition

_FLOAT_FRAME = {MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT}
_CIRCLE_VERTICES = 72


def _float_frame(frame: int) -> int:
    return _FLOAT_FRAME.get(frame, frame)


def _has_home(items: Sequence[MissionItem], flavour: Flavour) -> bool:
    return flavour == "ardupilot" and len(items) > 0 and items[0].seq == 0 and items[0].frame == MAV_FRAME_GLOBAL


# --------------------------------------------------------------------------- QGC .plan


def qgc_plan_document(
    items: Sequence[MissionItem], flavour: Flavour, origin: Origin, *, cruise_speed_m_s: float = 25.0
) -> dict[str, Any]:
    """A QGroundControl ``.plan`` document for one vehicle's mission.

    Parameters
    ----------
    items : sequence of MissionItem
    flavour : "ardupilot" or "px4"
        Sets ``firmwareType``; an ArduPilot home item becomes ``plannedHomePosition``.
    origin : Origin
        Home when the items have none.
    cruise_speed_m_s : float

    Returns
    -------
    dict, JSON-ready
    """
    home = [origin.lat_deg, origin.lon_deg, origin.alt_m]
    body = list(items)
    if _has_home(body, flavour):
        home = [body[0].lat_deg, body[0].lon_deg, body[0].z]
        body = body[1:]
    out_items = []
    for n, it in enumerate(body, start=1):
        out_items.append(
            {
                "type": "SimpleItem",
                "command": it.command,
                "frame": _float_frame(it.frame),
                "params": [it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z],
                "autoContinue": bool(it.autocontinue),
                "doJumpId": n,
                "Altitude": it.z,
                "AltitudeMode": 1,
                "AMSLAltAboveTerrain": None,
            }
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "gcs-planner",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA if flavour == "ardupilot" else MAV_AUTOPILOT_PX4,
            "vehicleType": MAV_TYPE_FIXED_WING,
            "cruiseSpeed": float(cruise_speed_m_s),
            "hoverSpeed": 5.0,
            "plannedHomePosition": home,
            "items": out_items,
        },
    }


def write_qgc_plans(
    directory: str | Path,
    missions: Mapping[int, Sequence[MissionItem]],
    flavour: Flavour,
    origin: Origin,
    *,
    cruise_speed_m_s: float = 25.0,
    stem: str = "vehicle",
) -> list[Path]:
    """Write ``DIR/{stem}{id}.plan`` for every vehicle; returns the paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for vid, items in sorted(missions.items()):
        p = d / f"{stem}{vid}.plan"
        doc = qgc_plan_document(items, flavour, origin, cruise_speed_m_s=cruise_speed_m_s)
        p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- WPL


def wpl_text(items: Sequence[MissionItem]) -> str:
    """The ``QGC WPL 110`` text of one mission (float frames, degrees to 7 decimals)."""
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append(
            "\t".join(
                [
                    str(it.seq),
                    str(it.current),
                    str(_float_frame(it.frame)),
                    str(it.command),
                    *(f"{v:.8g}" for v in (it.param1, it.param2, it.param3, it.param4)),
                    f"{it.lat_deg:.7f}",
                    f"{it.lon_deg:.7f}",
                    f"{it.z:.3f}",
                    str(it.autocontinue),
                ]
            )
        )
    return "\n".join(lines) + "\n"


def write_wpl_files(
    directory: str | Path, missions: Mapping[int, Sequence[MissionItem]], *, stem: str = "vehicle"
) -> list[Path]:
    """Write ``DIR/{stem}{id}.waypoints`` (QGC WPL 110) for every vehicle; returns the paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for vid, items in sorted(missions.items()):
        p = d / f"{stem}{vid}.waypoints"
        p.write_text(wpl_text(items), encoding="utf-8")
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- GeoJSON


def _lonlat(origin: Origin, xy_m: np.ndarray) -> list[list[float]]:
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    lat, lon, _ = enu_to_geodetic(
        xy[:, 0], xy[:, 1], np.zeros(len(xy)), lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m
    )
    return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat, strict=True)]


def _circle_ring(circle: CircleLike) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_VERTICES + 1)
    c = np.asarray(circle.center_m, dtype=float).reshape(2)
    return c + float(circle.radius_m) * np.column_stack([np.cos(a), np.sin(a)])


def _feature(kind: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}


def scene_geojson(
    scenario: Scenario,
    tracks: Tracks,
    grouping: Grouping,
    circles: Sequence[CircleLike] = (),
    transitions: Sequence[Transition] = (),
) -> dict[str, Any]:
    """The scene as a GeoJSON FeatureCollection (``[lon, lat]`` through the origin).

    Parameters
    ----------
    scenario : Scenario
        Origin and buildings.
    tracks : Tracks
        The grouped tracks (rows as in ``grouping``).
    grouping : Grouping
    circles : sequence of CircleLike
        One per group of ``grouping.groups``, same order (may be empty).
    transitions : sequence of Transition

    Returns
    -------
    dict
    """
    o = scenario.origin
    feats: list[dict[str, Any]] = []
    for b in scenario.buildings:
        ring = _lonlat(o, np.vstack([b.footprint_m, b.footprint_m[:1]]))
        feats.append(_feature("building", {"type": "Polygon", "coordinates": [ring]}, height_m=b.height_m, name=b.name))
    labels = grouping.labels(len(tracks))
    pts = _lonlat(o, tracks.positions_m) if len(tracks) else []
    for tid, grp, p in zip(tracks.ids.tolist(), labels.tolist(), pts, strict=True):
        feats.append(_feature("target", {"type": "Point", "coordinates": p}, target_id=tid, group=grp))
    for g in grouping.groups:
        feats.append(
            _feature("centroid", {"type": "Point", "coordinates": _lonlat(o, g.centroid_m)[0]}, group=g.id, size=len(g.target_ids))
        )
    for g, c in zip(grouping.groups, circles, strict=False):
        props = dict(group=g.id, radius_m=float(c.radius_m), altitude_m=float(c.altitude_m), direction=c.direction)
        feats.append(_feature("circle", {"type": "Polygon", "coordinates": [_lonlat(o, _circle_ring(c))]}, **props))
        feats.append(_feature("circle_center", {"type": "Point", "coordinates": _lonlat(o, c.center_m)[0]}, **props))
    for t in transitions:
        line = _lonlat(o, t.states[:, 1:3])
        if len(line) == 1:
            line = line * 2
        feats.append(
            _feature(
                "transition", {"type": "LineString", "coordinates": line},
                vehicle=t.vehicle_id, method=t.method, join_time_s=t.join_time_s, converged=t.converged,
            )
        )
    return {"type": "FeatureCollection", "features": feats}


def write_geojson(path: str | Path, document: dict[str, Any]) -> Path:
    """Write a GeoJSON document (from :func:`scene_geojson`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(document) + "\n", encoding="utf-8")
    return p


# --------------------------------------------------------------------------- plot


def plot_scene(
    path: str | Path,
    scenario: Scenario,
    tracks: Tracks,
    grouping: Grouping,
    circles: Sequence[CircleLike] = (),
    transitions: Sequence[Transition] = (),
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw the scene like the paper's Figures 2, 3 and 5 and save it as PNG.

    Buildings (grey), targets coloured by group, group centroids (black
    crosses), loiter circles (with an arrow for the direction) and transition
    paths (vehicle start marked), in ENU metres.
    """
    fig = Figure(figsize=(7.0, 8.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    a = scenario.area
    ax.add_patch(
        Rectangle((a.x_min_m, a.y_min_m), a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m,
                  fill=False, edgecolor="k", linestyle=":", linewidth=1.0)
    )
    for b in scenario.buildings:
        ax.fill(b.footprint_m[:, 0], b.footprint_m[:, 1], color="0.6", edgecolor="0.3", linewidth=0.5, zorder=1)
    cmap = colormaps["tab10"]
    labels = grouping.labels(len(tracks))
    if len(tracks):
        colors = [cmap(int(lbl) % 10) if lbl >= 0 else (0.5, 0.5, 0.5, 1.0) for lbl in labels]
        ax.scatter(tracks.positions_m[:, 0], tracks.positions_m[:, 1], s=9, c=colors, zorder=3, label="targets")
    for g in grouping.groups:
        ax.plot(*g.centroid_m, marker="x", color="k", markersize=10, mew=2, zorder=5)
    for g, c in zip(grouping.groups, circles, strict=False):
        ring = _circle_ring(c)
        ax.plot(ring[:, 0], ring[:, 1], color=cmap(g.id % 10), linewidth=1.5, zorder=4)
        cx, cy = np.asarray(c.center_m, dtype=float).reshape(2)
        tip = np.pi / 2
        sgn = 1.0 if c.direction == "ccw" else -1.0
        x0, y0 = cx + c.radius_m * np.cos(tip), cy + c.radius_m * np.sin(tip)
        ax.annotate(
            "", xy=(x0 - sgn * 0.15 * c.radius_m, y0), xytext=(x0, y0),
            arrowprops=dict(arrowstyle="->", color=cmap(g.id % 10), lw=1.5), zorder=4,
        )
    for t in transitions:
        xy = t.states[:, 1:3]
        ax.plot(xy[:, 0], xy[:, 1], "k--", linewidth=1.0, zorder=6)
        ax.plot(xy[0, 0], xy[0, 1], marker="^", color="k", zorder=6)
        ax.annotate(f"UAV {t.vehicle_id}", xy[0], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_title(title if title is not None else scenario.name)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    return p

