"""Named MAVLink constants for the modules that must not import pymavlink.

The pure planning modules build mission items but never import pymavlink
(see DESIGN.md, "Direction of imports"); they take the numbers from here.
``tests/test_mav_enums.py`` checks every value against
``pymavlink.mavutil.mavlink``, so a name here always means what the MAVLink
common dialect says.

:data:`GLOBAL_FRAME_PAIRS` is the one table of the global frames and their
``_INT`` twins (the same frame, x/y in degrees in MISSION_ITEM or degE7 in
MISSION_ITEM_INT); the ground station's mission protocol, the exports and the
SITL's mission server all read it (data only: the SITL shares no protocol
code with the ground station).
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = [
    "FLOAT_FRAME_OF",
    "GLOBAL_FRAME_PAIRS",
    "INT_FRAME_OF",
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_AUTOPILOT_PX4",
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_DO_LAND_START",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_LOITER_TO_ALT",
    "MAV_CMD_NAV_LOITER_TURNS",
    "MAV_CMD_NAV_LOITER_UNLIM",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_INT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT",
    "MAV_FRAME_MISSION",
    "MAV_MISSION_TYPE_MISSION",
    "MAV_TYPE_FIXED_WING",
]

# MAV_CMD
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LOITER_TO_ALT = 31
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_LAND_START = 189

# MAV_FRAME
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2  # a command with no position: x/y/z are plain parameters 5-7
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11

GLOBAL_FRAME_PAIRS: tuple[tuple[int, int], ...] = (
    (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT),
    (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
    (MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
)
"""(float frame, its ``_INT`` twin) for every global frame."""

INT_FRAME_OF = MappingProxyType(dict(GLOBAL_FRAME_PAIRS))
"""Float global frame -> its ``_INT`` twin."""

FLOAT_FRAME_OF = MappingProxyType({i: f for f, i in GLOBAL_FRAME_PAIRS})
"""``_INT`` global frame -> its float twin."""

# MAV_MISSION_TYPE
MAV_MISSION_TYPE_MISSION = 0

# MAV_AUTOPILOT (also QGroundControl's .plan "firmwareType")
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

# MAV_TYPE (also QGroundControl's .plan "vehicleType")
MAV_TYPE_FIXED_WING = 1
