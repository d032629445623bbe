"""Mission files for other ground stations: QGroundControl ``.plan`` and ``QGC WPL 110``.

An edge module: it writes files.  Inputs are each vehicle's mission items
(:class:`~gcs_planner.model.MissionItem`) and the scenario's origin.

* ``.plan``: QGroundControl's JSON plan (``fileType: "Plan"``, mission
  ``version 2``), one per vehicle.  Items are ``SimpleItem`` with
  ``params = [p1, p2, p3, p4, lat_deg, lon_deg, alt_m]`` and the float frames
  (``MAV_FRAME_GLOBAL`` for ``MAV_FRAME_GLOBAL_INT``,
  ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` for its ``_INT`` twin, by
  :data:`~gcs_planner.mav_enums.FLOAT_FRAME_OF`); ``AltitudeMode`` says the
  same as the frame in QGroundControl's terms (2 absolute, above mean sea
  level; 1 relative to home; 4 above terrain) and ``Altitude`` is ``alt_m`` in
  that sense; ``globalPlanAltitudeMode`` 0 (mixed: each item has its own).  An
  ArduPilot home item becomes ``plannedHomePosition`` instead of an item.
* ``.waypoints``: ``QGC WPL 110``, tab-separated ``seq current frame command
  p1 p2 p3 p4 lat lon alt autocontinue``, what MAVProxy's ``wp load`` and
  Mission Planner read; items as built (ArduPilot's item 0 is home), the frame
  column the float frame (0: ``alt`` above mean sea level, 3: above home).
"""

from __future__ import annotations

__all__ = ["qgc_plan_document", "wpl_text", "write_qgc_plans", "write_wpl_files"]

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..mav_enums import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    FLOAT_FRAME_OF,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_TYPE_FIXED_WING,
)
from ..model import Origin
from ..planning.missions import Flavour, MissionItem



# QGroundControl's AltMode (QGroundControlQmlGlobal): 0 mixed, 1 relative, 2 absolute, 4 terrain frame
_QGC_ALT_MODE_MIXED = 0
_QGC_ALT_MODE = {MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}


def _float_frame(frame: int) -> int:
    return FLOAT_FRAME_OF.get(frame, frame)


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
                "AltitudeMode": _QGC_ALT_MODE.get(_float_frame(it.frame), 1),  # 1 (QGC's default) for MAV_FRAME_MISSION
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
            "globalPlanAltitudeMode": _QGC_ALT_MODE_MIXED,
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
