"""Mission items as the simulated autopilot stores them (pure).

Incoming MISSION_ITEM_INT / MISSION_ITEM messages are validated and turned
into :class:`StoredItem` values the way ArduPlane 4.x stores them; downloads
encode them back.  What changes between upload and download (documented, and
what clients comparing missions must tolerate):

* Frames are stored without the INT flavour: 5 -> 0 (GLOBAL), 6 -> 3
  (GLOBAL_RELATIVE_ALT), 11 -> 10 (GLOBAL_TERRAIN_ALT); a located command in
  frame 2 (MISSION) is absolute, as AP_Mission reads it, and stored as 0.
  0 and 5 are metres above mean sea level, 3 and 6 above home (see
  :meth:`sitl.autopilot.Autopilot.height_m`).  Commands without a
  location (DO_JUMP, DO_CHANGE_SPEED, RTL, CONDITION_*) download with frame 2
  (MISSION) and x = y = z = 0.
* Latitude and longitude are kept as integer 1e-7 degrees; a legacy
  MISSION_ITEM's float degrees are rounded to that.  Altitude is rounded to
  0.01 m.
* Parameters are kept per command as listed in ``_PARAMS``: an integer kind
  truncates toward zero and clamps to its range (loiter radii are signed 16-bit
  integers, the sign giving the direction: negative is counter-clockwise);
  a parameter the command does not use downloads as 0.
* Item 0 is home: whatever is uploaded there is discarded, and a download
  returns home (0, 0, 0 before the GPS fix).
"""

from __future__ import annotations

__all__ = [
    "LOCATION_COMMANDS",
    "SUPPORTED_COMMANDS",
    "StoredItem",
    "home_item",
    "item_from_message",
    "item_to_message",
]

import math
from dataclasses import dataclass

from gcs_planner.mav_enums import FLOAT_FRAME_OF, INT_FRAME_OF
from gcs_planner.mavlink.link import mavlink2 as _m

# Parameter kinds: None = not stored (downloads as 0), "f" = float32 kept,
# or (lo, hi) = integer truncated toward zero and clamped to [lo, hi].
_U8, _I8, _U16, _I16 = (0, 255), (-128, 127), (0, 65535), (-32768, 32767)
_ParamKind = None | str | tuple[int, int]

_PARAMS: dict[int, tuple[_ParamKind, _ParamKind, _ParamKind, _ParamKind]] = {
    _m.MAV_CMD_NAV_WAYPOINT: (_U16, _U8, _I8, None),
    _m.MAV_CMD_NAV_LOITER_UNLIM: (None, None, _I16, None),
    _m.MAV_CMD_NAV_LOITER_TURNS: (_U16, None, _I16, _I8),
    _m.MAV_CMD_NAV_LOITER_TIME: (_U16, None, _I16, _I8),
    _m.MAV_CMD_NAV_RETURN_TO_LAUNCH: (None, None, None, None),
    _m.MAV_CMD_NAV_LAND: ("f", None, None, None),
    _m.MAV_CMD_NAV_TAKEOFF: (_U8, None, None, None),
    _m.MAV_CMD_NAV_LOITER_TO_ALT: (None, _I16, None, _I8),
    _m.MAV_CMD_DO_JUMP: (_U16, _I16, None, None),
    _m.MAV_CMD_DO_CHANGE_SPEED: (_U8, "f", "f", None),
    _m.MAV_CMD_DO_SET_HOME: (_U8, None, None, None),
    _m.MAV_CMD_DO_LAND_START: (None, None, None, None),
    _m.MAV_CMD_CONDITION_DELAY: ("f", None, None, None),
    _m.MAV_CMD_CONDITION_DISTANCE: ("f", None, None, None),
}

SUPPORTED_COMMANDS = frozenset(_PARAMS)
LOCATION_COMMANDS = frozenset(
    {
        _m.MAV_CMD_NAV_WAYPOINT,
        _m.MAV_CMD_NAV_LOITER_UNLIM,
        _m.MAV_CMD_NAV_LOITER_TURNS,
        _m.MAV_CMD_NAV_LOITER_TIME,
        _m.MAV_CMD_NAV_LAND,
        _m.MAV_CMD_NAV_TAKEOFF,
        _m.MAV_CMD_NAV_LOITER_TO_ALT,
        _m.MAV_CMD_DO_SET_HOME,
        _m.MAV_CMD_DO_LAND_START,
    }
)

# a global frame is stored as its float twin (MISSION_ITEM_INT's _INT frames included), frame 2 as the
# absolute frame 0 (AP_Mission::mavlink_int_to_mission_cmd); others are refused
_STORED_FRAME = {**{f: f for f in INT_FRAME_OF}, **FLOAT_FRAME_OF, _m.MAV_FRAME_MISSION: _m.MAV_FRAME_GLOBAL}
_NAN_PARAM = (
    _m.MAV_MISSION_INVALID_PARAM1,
    _m.MAV_MISSION_INVALID_PARAM2,
    _m.MAV_MISSION_INVALID_PARAM3,
    _m.MAV_MISSION_INVALID_PARAM4,
)


@dataclass(frozen=True, slots=True, kw_only=True)
class StoredItem:
    """One mission item as stored (frames non-INT, parameters rounded).

    Attributes
    ----------
    command : int
        MAV_CMD.
    frame : int
        0, 3 or 10 for location commands; 2 for the others.
    params : (float, float, float, float)
    lat_e7, lon_e7 : int
        Degrees times 1e7 (0 for commands without a location).
    alt_m : float
        Altitude in the frame's sense, rounded to 0.01 m.
    autocontinue : int
    """

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_e7: int
    lon_e7: int
    alt_m: float
    autocontinue: int = 1

    @property
    def has_location(self) -> bool:
        return self.command in LOCATION_COMMANDS


def _store_param(value: float, kind: _ParamKind) -> float:
    if kind is None:
        return 0.0
    if kind == "f":
        return float(value)
    lo, hi = kind  # type: ignore[misc]
    return float(min(max(math.trunc(value), lo), hi))


def item_from_message(msg: _m.MAVLink_message) -> tuple[StoredItem | None, int]:
    """Validate an uploaded MISSION_ITEM_INT or MISSION_ITEM.

    Returns
    -------
    item : StoredItem or None
    result : int
        MAV_MISSION_RESULT: ACCEPTED with the item, else the reason and None
        (UNSUPPORTED command, UNSUPPORTED_FRAME, INVALID_PARAM1..4 for NaN
        parameters, INVALID_PARAM5_X / INVALID_PARAM6_Y for a latitude or
        longitude out of range, INVALID_PARAM7 for a non-finite altitude).
    """
    kinds = _PARAMS.get(msg.command)
    if kinds is None:
        return None, _m.MAV_MISSION_UNSUPPORTED
    params = (msg.param1, msg.param2, msg.param3, msg.param4)
    for i, (p, k) in enumerate(zip(params, kinds, strict=True)):
        if k is not None and not math.isfinite(p):
            return None, _NAN_PARAM[i]
    if msg.get_type() == "MISSION_ITEM_INT":
        lat_e7, lon_e7 = int(msg.x), int(msg.y)
    else:
        if not (math.isfinite(msg.x) and abs(msg.x) <= 90.0):
            return None, _m.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(msg.y) and abs(msg.y) <= 180.0):
            return None, _m.MAV_MISSION_INVALID_PARAM6_Y
        lat_e7, lon_e7 = round(msg.x * 1e7), round(msg.y * 1e7)
    stored = tuple(_store_param(p, k) for p, k in zip(params, kinds, strict=True))
    if msg.command not in LOCATION_COMMANDS:
        return (
            StoredItem(
                command=msg.command,
                frame=_m.MAV_FRAME_MISSION,
                params=stored,  # type: ignore[arg-type]
                lat_e7=0,
                lon_e7=0,
                alt_m=0.0,
                autocontinue=int(msg.autocontinue),
            ),
            _m.MAV_MISSION_ACCEPTED,
        )
    frame = _STORED_FRAME.get(msg.frame)
    if frame is None:
        return None, _m.MAV_MISSION_UNSUPPORTED_FRAME
    if abs(lat_e7) > 900_000_000:
        return None, _m.MAV_MISSION_INVALID_PARAM5_X
    if abs(lon_e7) > 1_800_000_000:
        return None, _m.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(msg.z):
        return None, _m.MAV_MISSION_INVALID_PARAM7
    return (
        StoredItem(
            command=msg.command,
            frame=frame,
            params=stored,  # type: ignore[arg-type]
            lat_e7=lat_e7,
            lon_e7=lon_e7,
            alt_m=round(float(msg.z), 2),
            autocontinue=int(msg.autocontinue),
        ),
        _m.MAV_MISSION_ACCEPTED,
    )


def home_item(lat_e7: int, lon_e7: int, alt_amsl_m: float) -> StoredItem:
    """Item 0: home, as a GLOBAL-frame NAV_WAYPOINT at its absolute altitude."""
    return StoredItem(
        command=_m.MAV_CMD_NAV_WAYPOINT,
        frame=_m.MAV_FRAME_GLOBAL,
        params=(0.0, 0.0, 0.0, 0.0),
        lat_e7=lat_e7,
        lon_e7=lon_e7,
        alt_m=round(alt_amsl_m, 2),
    )


def item_to_message(
    item: StoredItem, seq: int, *, as_int: bool, target_system: int, target_component: int, current: bool = False
) -> _m.MAVLink_message:
    """Encode a stored item for a download (MISSION_ITEM_INT or legacy MISSION_ITEM).

    The frame is the stored (non-INT) one in both cases, as ArduPlane sends.
    """
    p1, p2, p3, p4 = item.params
    if as_int:
        return _m.MAVLink_mission_item_int_message(
            target_system, target_component, seq, item.frame, item.command, int(current), item.autocontinue,
            p1, p2, p3, p4, item.lat_e7, item.lon_e7, item.alt_m, 0,
        )
    return _m.MAVLink_mission_item_message(
        target_system, target_component, seq, item.frame, item.command, int(current), item.autocontinue,
        p1, p2, p3, p4, item.lat_e7 * 1e-7, item.lon_e7 * 1e-7, item.alt_m, 0,
    )
