"""The scene as GeoJSON, for QGIS, geojson.io and the config's ``city.geojson``.

An edge module.  A FeatureCollection in WGS84 ``[lon, lat]`` through the
scenario's origin; every feature has a ``kind`` property: ``building``,
``target``, ``centroid``, ``circle`` (polygon), ``circle_center``,
``transition`` (line string).  Buildings carry ``height`` and ``height_m``
(the same metres), so the file reads back as the config's ``city.geojson``,
which skips every feature whose kind is not ``building``.
"""

from __future__ import annotations

__all__ = ["circle_groups", "circle_ring", "scene_geojson", "write_geojson"]

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..geo import enu_to_geodetic
from ..model import Grouping, Origin, Tracks
from ..scenario import Scenario
from ..planning.transition import CircleLike, Transition

_CIRCLE_VERTICES = 72



def _lonlat(origin: Origin, xy_m: np.ndarray) -> list[list[float]]:
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    lat, lon, _ = enu_to_geodetic(
        xy[:, 0], xy[:, 1], np.zeros(len(xy)), lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m
    )
    return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat, strict=True)]


def circle_ring(circle: CircleLike) -> np.ndarray:
    """A circle as a closed ring of 73 points, shape (73, 2) float, ENU m."""
    a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_VERTICES + 1)
    c = np.asarray(circle.center_m, dtype=float).reshape(2)
    return c + float(circle.radius_m) * np.column_stack([np.cos(a), np.sin(a)])


def _feature(kind: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}


def circle_groups(grouping: Grouping, circles: Sequence[CircleLike]) -> list[tuple[int, CircleLike]]:
    """Each circle with its group id: the circle's own ``group`` when it has one
    (a LoiterCircle; ``-2`` the shared circle, ``-1`` the circle of a plan without
    targets), else the group in the same position of ``grouping.groups``."""
    out = []
    for n, c in enumerate(circles):
        gid = getattr(c, "group", None)
        if gid is None:
            gid = grouping.groups[n].id if n < len(grouping.groups) else -1
        out.append((int(gid), c))
    return out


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
        h = float(b.height_m)
        feats.append(_feature("building", {"type": "Polygon", "coordinates": [ring]}, height=h, height_m=h, name=b.name))
    labels = grouping.labels(len(tracks))
    pts = _lonlat(o, tracks.positions_m) if len(tracks) else []
    for tid, grp, p in zip(tracks.ids.tolist(), labels.tolist(), pts, strict=True):
        feats.append(_feature("target", {"type": "Point", "coordinates": p}, target_id=tid, group=grp))
    for g in grouping.groups:
        feats.append(
            _feature("centroid", {"type": "Point", "coordinates": _lonlat(o, g.centroid_m)[0]}, group=g.id, size=len(g.target_ids))
        )
    for gid, c in circle_groups(grouping, circles):
        props = dict(group=gid, radius_m=float(c.radius_m), altitude_m=float(c.altitude_m), direction=c.direction)
        feats.append(_feature("circle", {"type": "Polygon", "coordinates": [_lonlat(o, circle_ring(c))]}, **props))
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
