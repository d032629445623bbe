"""Flight modes, arming and the mission executor of one simulated ArduPlane.

Modes carry ArduPlane's custom_mode numbers (:data:`MODES`).  Without RC
input the manual-style modes (MANUAL, STABILIZE, FBWA, FBWB, CRUISE) hold the
wings level, the altitude and the cruise airspeed.  LOITER and CIRCLE circle
the point where the mode was entered with ``WP_LOITER_RAD`` (negative: counter
clockwise); RTL circles home at ``RTL_RADIUS`` (0: ``WP_LOITER_RAD``) and
``RTL_ALTITUDE``; GUIDED circles its target (MAV_CMD_DO_REPOSITION or
SET_POSITION_TARGET_GLOBAL_INT; on entry, where it is); TAKEOFF climbs
straight ahead to ``TKOFF_ALT`` and then loiters there.

AUTO flies the mission: NAV_WAYPOINT (reached within ``WP_RADIUS``, or its
param2 when larger, or once past the line through the waypoint square to the
track; a leg that starts already past that line starts where the aircraft is,
and a leg of no length is passed at once, both as ArduPlane), NAV_LOITER_UNLIM (for ever), NAV_LOITER_TURNS, NAV_LOITER_TIME,
NAV_LOITER_TO_ALT, NAV_TAKEOFF (from the ground once armed: ground roll, lift
off at AIRSPEED_MIN, climb), NAV_LAND (descend to the point, touch down,
disarm), NAV_RETURN_TO_LAUNCH (RTL); DO_JUMP, DO_CHANGE_SPEED (as the command:
:meth:`Autopilot.change_speed`; a demand lasts until the next mode change or disarm), DO_SET_HOME;
other DO/CONDITION items are passed over.  At the end of the mission it
switches to RTL, as ArduPlane does.  The item being flown is held in memory
as ArduPlane's AP_Mission holds its nav command: a mission written over it
(:meth:`Autopilot.write_items`, an upload) changes what is flown only once
that item ends or is restarted (MISSION_SET_CURRENT, MAV_CMD_MISSION_START,
entering AUTO from another mode; setting AUTO again while in AUTO does not).

Loiter radii are flown as ArduPlane's AP_L1_Control::loiter_radius scales
them (``loiter_scaling``): times EAS2TAS squared, the ISA density ratio at the
aircraft's altitude above mean sea level, so wider the higher it flies (about
+7 % at 700 m), or with ``NAVL1_LIM_BANK`` set, at least the radius of a turn
at that bank at the target airspeed.

Heights: ``alt_m`` everywhere here is metres above home, where the simulated ground
is (flat, at ``origin.alt_m + home_above_origin_m`` above mean sea level).  Mission
items and commands are read as ArduPilot reads them (:meth:`Autopilot.height_m`):
frames 0 and 5 (and 2 for a located command) are above mean sea level, 3 and 6
above home, 10 and 11 above the terrain, which is the flat ground at home.

The autopilot is a small mutable state object; :meth:`Autopilot.navigate` is
called at the navigation rate with the aircraft's kinematics and returns a
:class:`NavDemand` for the vectorised guidance.  What it has to tell the
ground station (item reached, current item, text) is queued in ``events``.
"""

from __future__ import annotations

__all__ = ["MODES", "MODE_NAMES", "Autopilot", "Event", "Kinematics", "NavDemand", "demands_to_arrays"]

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from gcs_planner.geo import enu_to_geodetic, geodetic_to_enu
from gcs_planner.mavlink.link import mavlink2 as _m
from gcs_planner.model import Origin

from .mission import StoredItem, home_item
from .params import ParamStore

MODES: dict[str, int] = {
    "MANUAL": 0,
    "CIRCLE": 1,
    "STABILIZE": 2,
    "FBWA": 5,
    "FBWB": 6,
    "CRUISE": 7,
    "AUTO": 10,
    "RTL": 11,
    "LOITER": 12,
    "TAKEOFF": 13,
    "GUIDED": 15,
    "INITIALISING": 16,
}
MODE_NAMES: dict[int, str] = {v: k for k, v in MODES.items()}
_SETTABLE = frozenset(MODES.values()) - {MODES["INITIALISING"]}
_LEVEL_MODES = frozenset({0, 2, 5, 6, 7})

_log = logging.getLogger(__name__)

NavKind = Literal["ground", "straight", "waypoint", "loiter"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Kinematics:
    """What the autopilot knows of its aircraft at a navigation tick (ENU)."""

    x_m: float
    y_m: float
    alt_m: float  # above home (the ground)
    vx_m_s: float
    vy_m_s: float
    psi_rad: float
    on_ground: bool


@dataclass(frozen=True, slots=True, kw_only=True)
class NavDemand:
    """A guidance demand.

    Attributes
    ----------
    kind : "ground", "straight", "waypoint" or "loiter"
    a_m, b_m : (float, float)
        Waypoint: the track from ``a_m`` to ``b_m``; loiter: ``b_m`` is the centre.
    radius_m : float
    direction : int
        +1 clockwise, -1 counter-clockwise.
    alt_m : float
        Target height above home (the ground), m.
    speed_m_s : float
        Target airspeed.
    heading_rad : float
        Straight flight: the course to hold (rad CCW from east).
    throttle : bool
        Ground roll (take-off).
    touchdown : bool
        The aircraft has landed: the simulator puts it on the ground.
    """

    kind: NavKind
    alt_m: float
    speed_m_s: float
    a_m: tuple[float, float] = (0.0, 0.0)
    b_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 1.0
    direction: int = 1
    heading_rad: float = 0.0
    throttle: bool = False
    touchdown: bool = False


@dataclass(slots=True)
class _Loiter:
    center_m: tuple[float, float]
    radius_m: float
    direction: int
    alt_m: float


@dataclass(slots=True)
class _ItemState:
    seq: int = -1
    start_m: tuple[float, float] = (0.0, 0.0)
    target_m: tuple[float, float] = (0.0, 0.0)
    alt_m: float = 0.0
    on_circle_s: float | None = None
    angle_rad: float | None = None
    turned_rad: float = 0.0
    item: StoredItem | None = None  # the item being flown, as read when it started


@dataclass(slots=True)
class Event:
    """Something the server must tell the ground station."""

    kind: Literal["reached", "current", "text", "mode"]
    value: int = 0
    text: str = ""
    severity: int = _m.MAV_SEVERITY_INFO


class Autopilot:
    """Modes, arming and mission execution of one aircraft (mutable).

    Parameters
    ----------
    params : ParamStore
    origin : Origin
        The ENU origin (mission items arrive as latitude/longitude).
    home_m : (float, float)
        Home, ENU m, on the ground.
    home_above_origin_m : float
        Height of home, and of the flat ground, above the origin (``origin.alt_m``), m.
    mode : int
        Initial custom mode.
    armed : bool
    gps_fix : callable() -> bool
        Whether the simulated GPS has a fix (arming checks, home).
    loiter_scaling : bool
        Scale loiter radii with altitude as ArduPlane does (see the module).
    """

    def __init__(
        self,
        *,
        params: ParamStore,
        origin: Origin,
        home_m: tuple[float, float],
        home_above_origin_m: float = 0.0,
        mode: int,
        armed: bool,
        gps_fix: Callable[[], bool],
        loiter_scaling: bool = True,
    ) -> None:
        self.params = params
        self.loiter_scaling = loiter_scaling
        self.origin = origin
        self.home_m = home_m
        self.home_above_origin_m = float(home_above_origin_m)
        self.mode = mode
        self.armed = armed
        self._gps_fix = gps_fix
        self.items: tuple[StoredItem, ...] = ()
        self.current = 1
        self.events: list[Event] = []
        self.speed_m_s: float | None = None
        self._kin: Kinematics | None = None
        self._loiter: _Loiter | None = None
        self._guided: _Loiter | None = None
        self._item = _ItemState()
        self._jumps: dict[int, int] = {}
        self._hold_alt_m: float | None = None
        self._hold_psi: float = 0.0
        self._takeoff_alt_m: float | None = None
        self._landed = False
        self._nav: dict[int, Callable[[Kinematics, float], NavDemand]] = {
            0: self._level,
            1: self._loiter_here,
            2: self._level,
            5: self._level,
            6: self._level,
            7: self._level,
            10: self._auto,
            11: self._rtl,
            12: self._loiter_here,
            13: self._takeoff_mode,
            15: self._guided_nav,
            16: self._level,
        }

    # ------------------------------------------------------------------ helpers

    def _text(self, text: str, severity: int = _m.MAV_SEVERITY_INFO) -> None:
        self.events.append(Event(kind="text", text=text, severity=severity))

    @property
    def home_lat_lon_e7(self) -> tuple[int, int, float]:
        if not self._gps_fix():
            return 0, 0, 0.0
        lat, lon, _ = enu_to_geodetic(
            self.home_m[0], self.home_m[1], 0.0, lat0_deg=self.origin.lat_deg, lon0_deg=self.origin.lon_deg, alt0_m=self.origin.alt_m
        )
        return round(float(lat) * 1e7), round(float(lon) * 1e7), self.home_amsl_m

    @property
    def home_amsl_m(self) -> float:
        """Home's altitude above mean sea level, m (flat earth, as ArduPilot's altitudes)."""
        return float(self.origin.alt_m) + self.home_above_origin_m

    def height_m(self, alt_m: float, frame: int) -> float:
        """An altitude given in ``frame`` as a height above home (the ground), m.

        As ArduPilot's AP_Mission reads a location: MAV_FRAME_GLOBAL (0),
        MAV_FRAME_GLOBAL_INT (5) and MAV_FRAME_MISSION (2) are absolute, metres above
        mean sea level, so home's altitude is taken off; the relative frames (3, 6)
        are above home already, and the above-terrain frames (10, 11) are above the
        simulated terrain, the flat ground at home.
        """
        if frame in (_m.MAV_FRAME_GLOBAL, _m.MAV_FRAME_GLOBAL_INT, _m.MAV_FRAME_MISSION):
            return float(alt_m) - self.home_amsl_m
        return float(alt_m)

    def stored_mission(self) -> tuple[StoredItem, ...]:
        """The mission with home at index 0 (as a download returns it)."""
        lat, lon, alt = self.home_lat_lon_e7
        return (home_item(lat, lon, alt), *self.items)

    def _cruise(self) -> float:
        return self.speed_m_s if self.speed_m_s is not None else self.params["AIRSPEED_CRUISE"]

    def _loiter_radius(self, radius_m: float = 0.0) -> tuple[float, int]:
        wp = self.params["WP_LOITER_RAD"]
        if radius_m == 0.0:
            return max(abs(wp), 1.0), (-1 if wp < 0 else 1)
        return max(abs(radius_m), 1.0), (-1 if radius_m < 0 else 1)

    def item_enu(self, item: StoredItem) -> tuple[float, float, float]:
        """ENU position (x, y) and height above home (:meth:`height_m`) of a located item."""
        e, n, _ = geodetic_to_enu(
            item.lat_e7 * 1e-7, item.lon_e7 * 1e-7, 0.0, lat0_deg=self.origin.lat_deg, lon0_deg=self.origin.lon_deg, alt0_m=self.origin.alt_m
        )
        return float(e), float(n), self.height_m(item.alt_m, item.frame)

    # ------------------------------------------------------------------ commands

    def set_mode(self, mode: int) -> bool:
        """Switch mode (allowed armed or not); False for an unknown mode."""
        if mode not in _SETTABLE:
            return False
        previous = self.mode
        self.mode = mode
        kin = self._kin
        self._loiter = None
        if kin is not None:
            self._hold_alt_m = kin.alt_m if not kin.on_ground else None
            self._hold_psi = kin.psi_rad
        if mode == MODES["GUIDED"] and (previous != mode or self._guided is None) and kin is not None:
            r, d = self._loiter_radius()
            self._guided = _Loiter(center_m=(kin.x_m, kin.y_m), radius_m=r, direction=d, alt_m=kin.alt_m)
        if mode == MODES["AUTO"] and previous != mode:  # ArduPlane: setting the mode it is in changes nothing
            self._item = _ItemState()
        if mode == MODES["TAKEOFF"]:
            self._takeoff_alt_m = None
        if previous != mode:
            self.speed_m_s = None  # ArduPlane's Mode::enter forgets a DO_CHANGE_SPEED demand (new_airspeed_cm = -1)
            self.events.append(Event(kind="mode", value=mode))
        return True

    def change_speed(self, speed_type: int, speed_m_s: float, throttle_pct: float) -> bool:
        """DO_CHANGE_SPEED (command or mission item) as ArduPlane's ``Plane::do_change_speed``; False: refused.

        Type 0 (airspeed): -2 returns to ``AIRSPEED_CRUISE``; a speed within
        ``AIRSPEED_MIN`` .. ``AIRSPEED_MAX`` becomes the demand of AUTO and GUIDED
        until the next mode change, disarm or reboot.  Type 1 (groundspeed) and a
        throttle in (0, 100] are accepted as ArduPlane does but change nothing here
        (no minimum-groundspeed or cruise-throttle model; README, known differences).
        """
        if speed_type == 0:
            if speed_m_s == -2.0:
                self.speed_m_s = None
                return True
            if self.params["AIRSPEED_MIN"] <= speed_m_s <= self.params["AIRSPEED_MAX"]:
                self.speed_m_s = float(speed_m_s)
                self._text(f"Set airspeed {int(speed_m_s)} m/s")
                return True
        elif speed_type == 1:
            self._text(f"Set groundspeed {int(speed_m_s)}")
            return True
        if 0.0 < throttle_pct <= 100.0:
            self._text(f"Set throttle {int(throttle_pct)}")
            return True
        return False

    def arm(self) -> int:
        """MAV_RESULT of an arming request (a GPS fix is needed unless ARMING_SKIPCHK is set)."""
        if self.armed:
            return _m.MAV_RESULT_ACCEPTED
        if not self._gps_fix() and int(self.params["ARMING_SKIPCHK"]) == 0:
            self._text("PreArm: GPS 1: Bad fix", _m.MAV_SEVERITY_CRITICAL)
            return _m.MAV_RESULT_FAILED
        self.armed = True
        self._landed = False
        self._text("Throttle armed")
        if self.mode == MODES["AUTO"]:
            self._item = _ItemState()
        return _m.MAV_RESULT_ACCEPTED

    def disarm(self, *, force: bool) -> int:
        """MAV_RESULT of a disarm request: refused in flight unless forced."""
        if not self.armed:
            return _m.MAV_RESULT_ACCEPTED
        if self._kin is not None and not self._kin.on_ground and not force:
            self._text("Disarm refused: in flight", _m.MAV_SEVERITY_WARNING)
            return _m.MAV_RESULT_FAILED
        self.armed = False
        self.speed_m_s = None  # ArduPlane forgets a DO_CHANGE_SPEED demand on disarming
        self._text("Throttle disarmed")
        return _m.MAV_RESULT_ACCEPTED

    def write_items(self, items: tuple[StoredItem, ...]) -> None:
        """Store a mission (items after home) as an upload writes it, item by item.

        The item being flown in AUTO goes on as it was read when it started, as
        ArduPlane's does: the stored mission is read again when it ends or is restarted.
        """
        self.items = items
        flying = self.mode == MODES["AUTO"] and self._item.item is not None and self._item.seq == self.current
        if self.current > len(items) and not flying:
            self.current = 1

    def replace_mission(self, items: tuple[StoredItem, ...]) -> None:
        """Install a mission (items after home) whose upload completed (or a clear).

        As :meth:`write_items`: the item being flown is not restarted.
        """
        self.write_items(items)
        self._jumps = {}
        self.events.append(Event(kind="current", value=self.current))

    def set_current(self, seq: int) -> bool:
        """Jump to mission item ``seq`` (0 means 1, as ArduPilot); False if out of range."""
        seq = max(seq, 1)
        if seq > len(self.items):
            return False
        self.current = seq
        self._item = _ItemState()
        self.events.append(Event(kind="current", value=seq))
        return True

    def reposition(self, x_m: float, y_m: float, alt_m: float, radius_m: float, direction: int) -> None:
        """Set the GUIDED target (the caller decides on the mode change)."""
        r, d = self._loiter_radius(radius_m)
        self._guided = _Loiter(center_m=(x_m, y_m), radius_m=r, direction=direction if radius_m != 0 or direction < 0 else d, alt_m=alt_m)

    # ------------------------------------------------------------------ navigation

    def navigate(self, kin: Kinematics, now_s: float) -> NavDemand:
        """The guidance demand for this navigation tick."""
        self._kin = kin
        if kin.on_ground and (not self.armed or self._landed):
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if not self.armed:
            return NavDemand(kind="straight", alt_m=0.0, speed_m_s=self._cruise(), heading_rad=kin.psi_rad)
        demand = self._nav[self.mode](kin, now_s)
        if demand.kind == "loiter" and self.loiter_scaling:
            demand = replace(demand, radius_m=self.flown_radius_m(demand.radius_m, kin.alt_m))
        return demand

    def flown_radius_m(self, radius_m: float, alt_m: float) -> float:
        """The loiter radius ArduPlane flies for ``radius_m`` at height ``alt_m`` (above home, see :attr:`home_amsl_m`).

        AP_L1_Control::loiter_radius: ``radius * EAS2TAS**2`` (EAS2TAS**2 is the
        ISA sea-level density over the density at the altitude above mean sea
        level); with ``NAVL1_LIM_BANK`` > 0, at least the radius of a turn at that
        bank at the target airspeed, so scaled, unless that is above ``radius_m``.
        """
        scale = eas2tas_squared(self.home_amsl_m + alt_m)
        bank_deg = min(max(self.params["NAVL1_LIM_BANK"], 0.0), 89.0)
        if bank_deg <= 0.0:
            return radius_m * scale
        sea_level_radius = self._cruise() ** 2 / (math.tan(math.radians(bank_deg)) * 9.80665)
        if sea_level_radius > radius_m:
            return radius_m * scale
        return max(sea_level_radius * scale, radius_m)

    def _level(self, kin: Kinematics, now_s: float) -> NavDemand:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if self._hold_alt_m is None:
            self._hold_alt_m = kin.alt_m
            self._hold_psi = kin.psi_rad
        return NavDemand(kind="straight", alt_m=self._hold_alt_m, speed_m_s=self._cruise(), heading_rad=self._hold_psi)

    def _circle(self, loiter: _Loiter) -> NavDemand:
        return NavDemand(
            kind="loiter", alt_m=loiter.alt_m, speed_m_s=self._cruise(), b_m=loiter.center_m, radius_m=loiter.radius_m, direction=loiter.direction
        )

    def _loiter_here(self, kin: Kinematics, now_s: float) -> NavDemand:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if self._loiter is None:
            r, d = self._loiter_radius()
            self._loiter = _Loiter(center_m=(kin.x_m, kin.y_m), radius_m=r, direction=d, alt_m=kin.alt_m)
        return self._circle(self._loiter)

    def _rtl(self, kin: Kinematics, now_s: float) -> NavDemand:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if self._loiter is None:
            r, d = self._loiter_radius(self.params["RTL_RADIUS"])
            alt = self.params["RTL_ALTITUDE"]
            self._loiter = _Loiter(center_m=self.home_m, radius_m=r, direction=d, alt_m=alt if alt >= 0 else kin.alt_m)
        return self._circle(self._loiter)

    def _guided_nav(self, kin: Kinematics, now_s: float) -> NavDemand:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if self._guided is None:
            r, d = self._loiter_radius()
            self._guided = _Loiter(center_m=(kin.x_m, kin.y_m), radius_m=r, direction=d, alt_m=kin.alt_m)
        return self._circle(self._guided)

    def _climb_out(self, kin: Kinematics, alt_m: float) -> NavDemand:
        """Ground roll, lift-off and a straight climb on the current heading."""
        if self._hold_alt_m is None or kin.on_ground:
            self._hold_psi = kin.psi_rad
            self._hold_alt_m = 0.0
        return NavDemand(kind="straight", alt_m=alt_m, speed_m_s=self._cruise(), heading_rad=self._hold_psi, throttle=True)

    def _takeoff_mode(self, kin: Kinematics, now_s: float) -> NavDemand:
        if self._takeoff_alt_m is None:
            self._takeoff_alt_m = self.params["TKOFF_ALT"]
        target = self._takeoff_alt_m
        if not kin.on_ground and kin.alt_m >= target - 2.0:
            self._text("Takeoff complete")
            self.set_mode(MODES["LOITER"])
            return self._loiter_here(kin, now_s)
        return self._climb_out(kin, target)

    # ------------------------------------------------------------------ AUTO

    def _auto(self, kin: Kinematics, now_s: float) -> NavDemand:
        for _ in range(len(self.items) + 8):
            seq = self.current
            if self._item.seq == seq and self._item.item is not None:
                item = self._item.item  # held since it started, whatever was stored over it since
            else:
                if seq > len(self.items):
                    self._text("Mission complete, changing mode to RTL")
                    self.set_mode(MODES["RTL"])
                    return self._rtl(kin, now_s)
                item = self.items[seq - 1]
                self._start_item(seq, item, kin, now_s)
            handler = self._auto_items.get(item.command)
            if handler is None:  # DO/CONDITION items we only pass over
                self._advance(reached=False)
                continue
            demand = handler(self, item, kin, now_s)
            if demand is not None:
                return demand
        return self._rtl(kin, now_s)

    def _start_item(self, seq: int, item: StoredItem, kin: Kinematics, now_s: float) -> None:
        prev = self._item
        start = prev.target_m if prev.seq > 0 and prev.seq == seq - 1 else (kin.x_m, kin.y_m)
        st = _ItemState(seq=seq, start_m=start, item=item)
        if item.has_location:
            x, y, alt = self.item_enu(item)
            if item.lat_e7 == 0 and item.lon_e7 == 0:
                x, y = kin.x_m, kin.y_m
            st.target_m = (x, y)
            st.alt_m = alt
            if item.command in (_m.MAV_CMD_NAV_WAYPOINT, _m.MAV_CMD_NAV_LAND) and _past_finish_line(kin, st.start_m, st.target_m):
                # already past it when the leg starts (a jump, or a waypoint flown past): the leg
                # starts here, as ArduPlane's set_next_WP resets prev_WP ("Resetting previous waypoint")
                st.start_m = (kin.x_m, kin.y_m)
        self._item = st
        self.events.append(Event(kind="current", value=seq))

    def _advance(self, *, reached: bool) -> None:
        if reached:
            self.events.append(Event(kind="reached", value=self.current))
        self.current += 1

    def _wp_reached(self, kin: Kinematics, item: StoredItem) -> bool:
        st = self._item
        radius = max(self.params["WP_RADIUS"], item.params[1])
        dx, dy = st.target_m[0] - kin.x_m, st.target_m[1] - kin.y_m
        if math.hypot(dx, dy) <= radius:
            return True
        return _past_finish_line(kin, st.start_m, st.target_m)

    def _do_waypoint(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        st = self._item
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        if self._wp_reached(kin, item):
            self._advance(reached=True)
            return None
        return NavDemand(kind="waypoint", alt_m=st.alt_m, speed_m_s=self._cruise(), a_m=st.start_m, b_m=st.target_m)

    def _loiter_item(self, item: StoredItem, kin: Kinematics, radius_param: float) -> tuple[NavDemand, bool]:
        st = self._item
        r, d = self._loiter_radius(radius_param)
        demand = NavDemand(kind="loiter", alt_m=st.alt_m, speed_m_s=self._cruise(), b_m=st.target_m, radius_m=r, direction=d)
        dist = math.hypot(kin.x_m - st.target_m[0], kin.y_m - st.target_m[1])
        return demand, abs(dist - r) <= max(0.1 * r, 10.0)

    def _do_loiter_unlim(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        demand, _ = self._loiter_item(item, kin, item.params[2])
        return demand

    def _do_loiter_time(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        demand, on_circle = self._loiter_item(item, kin, item.params[2])
        st = self._item
        if on_circle and st.on_circle_s is None:
            st.on_circle_s = now_s
        if st.on_circle_s is not None and now_s - st.on_circle_s >= item.params[0]:
            self._advance(reached=True)
            return None
        return demand

    def _do_loiter_turns(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        demand, on_circle = self._loiter_item(item, kin, item.params[2])
        st = self._item
        angle = math.atan2(kin.y_m - st.target_m[1], kin.x_m - st.target_m[0])
        if on_circle or st.angle_rad is not None:
            if st.angle_rad is not None:
                st.turned_rad += abs(math.remainder(angle - st.angle_rad, 2 * math.pi))
            st.angle_rad = angle
        if st.turned_rad >= 2 * math.pi * item.params[0]:
            self._advance(reached=True)
            return None
        return demand

    def _do_loiter_to_alt(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        if kin.on_ground:
            return NavDemand(kind="ground", alt_m=kin.alt_m, speed_m_s=0.0)
        demand, on_circle = self._loiter_item(item, kin, item.params[1])
        if on_circle and abs(kin.alt_m - self._item.alt_m) < 5.0:
            self._advance(reached=True)
            return None
        return demand

    def _do_takeoff(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        target = self._item.alt_m if self._item.alt_m > 0 else self.params["TKOFF_ALT"]
        if not kin.on_ground and kin.alt_m >= target - 2.0:
            self._advance(reached=True)
            self._hold_alt_m = None
            return None
        return self._climb_out(kin, target)

    def _do_land(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        st = self._item
        if kin.on_ground or (kin.alt_m <= 0.5 and not kin.on_ground):
            if not self._landed:
                self._landed = True
                self.armed = False
                self.speed_m_s = None
                self._advance(reached=True)
                self._text("Landed, throttle disarmed")
            return NavDemand(kind="ground", alt_m=0.0, speed_m_s=0.0, touchdown=True)
        dist = math.hypot(st.target_m[0] - kin.x_m, st.target_m[1] - kin.y_m)
        alt = 0.0 if dist < 4.0 * max(kin.alt_m, 10.0) else max(kin.alt_m, st.alt_m)
        return NavDemand(kind="waypoint", alt_m=alt, speed_m_s=self.params["AIRSPEED_MIN"], a_m=st.start_m, b_m=st.target_m)

    def _do_rtl(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        self._advance(reached=True)
        self.set_mode(MODES["RTL"])
        return self._rtl(kin, now_s)

    def _do_jump(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        seq = self.current
        target, repeat = int(item.params[0]), int(item.params[1])
        done = self._jumps.get(seq, 0)
        if 1 <= target <= len(self.items) and (repeat < 0 or done < repeat):
            self._jumps[seq] = done + 1
            self.current = target
            self._item = _ItemState()
        else:
            self._advance(reached=False)
        return None

    def _do_change_speed(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        self.change_speed(int(item.params[0]), item.params[1], item.params[2])
        self._advance(reached=False)
        return None

    def _do_set_home(self, item: StoredItem, kin: Kinematics, now_s: float) -> NavDemand | None:
        self.home_m = (kin.x_m, kin.y_m) if item.params[0] == 1 else self._item.target_m
        self._advance(reached=False)
        return None

    _auto_items: dict[int, Callable[..., NavDemand | None]] = {
        _m.MAV_CMD_NAV_WAYPOINT: _do_waypoint,
        _m.MAV_CMD_NAV_LOITER_UNLIM: _do_loiter_unlim,
        _m.MAV_CMD_NAV_LOITER_TIME: _do_loiter_time,
        _m.MAV_CMD_NAV_LOITER_TURNS: _do_loiter_turns,
        _m.MAV_CMD_NAV_LOITER_TO_ALT: _do_loiter_to_alt,
        _m.MAV_CMD_NAV_TAKEOFF: _do_takeoff,
        _m.MAV_CMD_NAV_LAND: _do_land,
        _m.MAV_CMD_NAV_RETURN_TO_LAUNCH: _do_rtl,
        _m.MAV_CMD_DO_JUMP: _do_jump,
        _m.MAV_CMD_DO_CHANGE_SPEED: _do_change_speed,
        _m.MAV_CMD_DO_SET_HOME: _do_set_home,
    }


def _past_finish_line(kin: Kinematics, start_m: tuple[float, float], target_m: tuple[float, float]) -> bool:
    """Past the line through the target square to the track from the start.

    A leg of (almost) no length counts as passed, as in ArduPilot's
    Location::line_path_proportion: a waypoint whose leg starts on it is
    complete at once instead of being chased round for ever.
    """
    ax, ay = target_m[0] - start_m[0], target_m[1] - start_m[1]
    d2 = ax * ax + ay * ay
    if d2 < 1e-3:
        return True
    return (ax * (kin.x_m - start_m[0]) + ay * (kin.y_m - start_m[1])) / d2 >= 1.0


def eas2tas_squared(alt_amsl_m: float) -> float:
    """Sea-level density over the density at ``alt_amsl_m`` in the ISA troposphere (EAS2TAS squared)."""
    return float((1.0 - 2.25577e-5 * min(alt_amsl_m, 11_000.0)) ** -4.25588)


def demands_to_arrays(demands: list[NavDemand]) -> dict[str, np.ndarray]:
    """Stack demands into the arrays the vectorised guidance takes."""
    return {
        "a": np.array([d.a_m for d in demands], float).reshape(-1, 2),
        "b": np.array([d.b_m for d in demands], float).reshape(-1, 2),
        "radius": np.array([d.radius_m for d in demands], float),
        "direction": np.array([d.direction for d in demands], float),
        "alt": np.array([d.alt_m for d in demands], float),
        "speed": np.array([d.speed_m_s for d in demands], float),
        "heading": np.array([d.heading_rad for d in demands], float),
        "throttle": np.array([d.throttle for d in demands], bool),
    }
