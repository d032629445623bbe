"""A vehicle as the ground station sees it: telemetry state and commands.

:class:`VehicleState` (mutable, one per sysid) is updated from the vehicle's
messages through a dispatch table keyed by message type; :meth:`snapshot`
gives a frozen :class:`Telemetry`.  :class:`CommandMachine` sends one
COMMAND_LONG or COMMAND_INT and waits for its COMMAND_ACK, with retries (the
``confirmation`` field counts them), as a clock-driven state machine like the
mission ones.

Autopilot flavours differ in mode encoding: ArduPlane puts its mode number in
``custom_mode`` (AUTO = 10); PX4 packs ``main_mode << 16 | sub_mode << 24``
(AUTO.MISSION = main 4, sub 4).  :func:`mode_name` and :func:`set_mode_command`
hide that.
"""

from __future__ import annotations

__all__ = [
    "ARDUPLANE_MODES",
    "CommandMachine",
    "CommandResult",
    "PositionCheck",
    "Telemetry",
    "VehicleState",
    "flavour_of",
    "mode_name",
    "position_check",
    "set_mode_command",
]

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from .link import MavMessage, mavlink2
from .mission_protocol import RetryPolicy, RttEstimator

M = mavlink2

ARDUPLANE_MODES: dict[int, str] = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB", 7: "CRUISE",
    8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 14: "AVOID_ADSB", 15: "GUIDED",
    16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND", 21: "QRTL",
    22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL", 25: "LOITER_ALT_QLAND",
}
"""ArduPlane custom_mode numbers (ArduPlane 4.x ``mode.h``)."""

_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
_PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET", 9: "PRECLAND"}
PX4_AUTO_MISSION = (4, 4)
PX4_AUTO_LOITER = (4, 3)

_FIXED_WING_TYPES = frozenset(
    getattr(M, name)
    for name in (
        "MAV_TYPE_FIXED_WING", "MAV_TYPE_FLAPPING_WING", "MAV_TYPE_VTOL_TAILSITTER_DUOROTOR",
        "MAV_TYPE_VTOL_TAILSITTER_QUADROTOR", "MAV_TYPE_VTOL_TILTROTOR", "MAV_TYPE_VTOL_FIXEDROTOR",
        "MAV_TYPE_VTOL_TAILSITTER", "MAV_TYPE_VTOL_TILTWING", "MAV_TYPE_VTOL_DUOROTOR", "MAV_TYPE_VTOL_QUADROTOR",
    )
    if hasattr(M, name)  # names differ between MAVLink releases
)


def flavour_of(autopilot: int) -> str:
    """``ardupilot``, ``px4`` or ``other`` for a HEARTBEAT autopilot value."""
    if autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot == M.MAV_AUTOPILOT_PX4:
        return "px4"
    return "other"


def mode_name(flavour: str, base_mode: int, custom_mode: int) -> str:
    """Human mode name: ``AUTO``, ``AUTO.MISSION``, ...; ``UNKNOWN(n)`` otherwise."""
    if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "NONE"
    if flavour == "ardupilot":
        return ARDUPLANE_MODES.get(custom_mode, f"UNKNOWN({custom_mode})")
    if flavour == "px4":
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = _PX4_MAIN.get(main, f"MAIN{main}")
        return f"{name}.{_PX4_AUTO_SUB.get(sub, sub)}" if main == 4 else name
    return f"CUSTOM({custom_mode})"


def set_mode_command(flavour: str, mode: str) -> tuple[int, tuple[float, ...]]:
    """MAV_CMD_DO_SET_MODE parameters for a mode name.

    Parameters
    ----------
    flavour : ``ardupilot`` or ``px4``
    mode : str
        An ArduPlane mode name (``AUTO``) or a PX4 one (``AUTO.MISSION``, ``AUTO.LOITER``).

    Returns
    -------
    (command, params) : the command id and its 7 params
    """
    flag = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if flavour == "px4":
        table = {"AUTO.MISSION": PX4_AUTO_MISSION, "AUTO.LOITER": PX4_AUTO_LOITER, "AUTO.RTL": (4, 5)}
        main, sub = table[mode]
        return M.MAV_CMD_DO_SET_MODE, (flag, float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
    number = {v: k for k, v in ARDUPLANE_MODES.items()}[mode]
    return M.MAV_CMD_DO_SET_MODE, (flag, float(number), 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class Telemetry:
    """A frozen snapshot of one vehicle's state.

    Positions are geodetic here (the edge); the daemon converts to ENU.
    ``position_valid`` is False until a 3-D GPS fix or a HOME_POSITION arrived:
    ArduPlane reports 0/0 (or garbage near it) before its fix.
    """

    sysid: int
    compid: int
    flavour: str
    vehicle_type: int
    fixed_wing: bool
    mode: str
    custom_mode: int
    armed: bool
    system_status: int
    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    ground_speed_m_s: float
    course_rad: float
    position_valid: bool
    gps_fix: int
    home: tuple[float, float, float] | None
    mission_seq: int
    mission_total: int
    boot_ms: int
    reboots: int
    last_heartbeat_s: float
    last_message_s: float
    mode_changes: int = 0  # HEARTBEATs whose custom_mode differed from the one before (since discovery)
    wind_m_s: tuple[float, float] | None = None  # the autopilot's wind estimate, ENU m/s, the air mass's velocity
    wind_received_s: float = -math.inf  # when it arrived (WIND or WIND_COV)
    last_position_s: float = -math.inf  # the latest GLOBAL_POSITION_INT (ground station's protocol clock)
    link_up_s: float = -math.inf  # when the link last came up: discovery, recovery after a loss, a reboot
    gps_fix_s: float = -math.inf  # the latest GPS_RAW_INT (-inf: none since discovery or the last reboot)
    had_fix: bool = False  # a 3-D fix was reported since discovery or the last reboot
    climb_m_s: float = 0.0  # vertical speed, up positive (GLOBAL_POSITION_INT vz, NED cm/s, negated)
    mission_id: int = 0  # MISSION_CURRENT.mission_id: the on-board mission's opaque id (0: not supported, or none)
    mission_reports: int = 0  # MISSION_CURRENT messages received (since discovery)


@dataclass(slots=True)
class VehicleState:
    """Mutable telemetry of one vehicle, fed by :meth:`handle`.

    Reboots are detected when the vehicle's boot time (``time_boot_ms`` of
    GLOBAL_POSITION_INT, ATTITUDE or SYSTEM_TIME) goes backwards by more than
    a few seconds.
    """

    sysid: int
    compid: int = 1
    autopilot: int = 0
    vehicle_type: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_rel_m: float = 0.0
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    gps_fix: int = 0
    home: tuple[float, float, float] | None = None
    mission_seq: int = -1
    mission_total: int = 0
    boot_ms: int = 0
    reboots: int = 0
    mode_changes: int = 0
    last_heartbeat_s: float = -math.inf
    last_message_s: float = -math.inf
    last_position_s: float = -math.inf
    link_up_s: float = -math.inf
    gps_fix_s: float = -math.inf
    had_fix: bool = False
    statustexts: list[str] = field(default_factory=list)
    wind_m_s: tuple[float, float] | None = None
    wind_received_s: float = -math.inf
    climb_m_s: float = 0.0
    mission_id: int = 0
    mission_reports: int = 0

    @property
    def flavour(self) -> str:
        return flavour_of(self.autopilot)

    def handle(self, msg: MavMessage, now_s: float) -> bool:
        """Update from one message of this vehicle; True when it rebooted."""
        self.last_message_s = now_s
        handler = _HANDLERS.get(msg.get_type())
        return bool(handler(self, msg, now_s)) if handler else False

    def _boot(self, boot_ms: int) -> bool:
        rebooted = self.boot_ms > 0 and boot_ms + 5000 < self.boot_ms
        if rebooted:
            self.reboots += 1
            self.home = None
            self.gps_fix = 0
            self.gps_fix_s = -math.inf
            self.had_fix = False
            self.mission_seq = -1
        self.boot_ms = boot_ms
        return rebooted

    def snapshot(self) -> Telemetry:
        speed = math.hypot(self.vn_m_s, self.ve_m_s)
        return Telemetry(
            sysid=self.sysid,
            compid=self.compid,
            flavour=self.flavour,
            vehicle_type=self.vehicle_type,
            fixed_wing=self.vehicle_type in _FIXED_WING_TYPES,
            mode=mode_name(self.flavour, self.base_mode, self.custom_mode),
            custom_mode=self.custom_mode,
            armed=bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
            system_status=self.system_status,
            lat_deg=self.lat_deg,
            lon_deg=self.lon_deg,
            alt_rel_m=self.alt_rel_m,
            ground_speed_m_s=speed,
            course_rad=math.atan2(self.vn_m_s, self.ve_m_s),
            position_valid=self.gps_fix >= 3 or self.home is not None,
            gps_fix=self.gps_fix,
            home=self.home,
            mission_seq=self.mission_seq,
            mission_total=self.mission_total,
            boot_ms=self.boot_ms,
            reboots=self.reboots,
            last_heartbeat_s=self.last_heartbeat_s,
            last_message_s=self.last_message_s,
            mode_changes=self.mode_changes,
            wind_m_s=self.wind_m_s,
            wind_received_s=self.wind_received_s,
            last_position_s=self.last_position_s,
            link_up_s=self.link_up_s,
            gps_fix_s=self.gps_fix_s,
            had_fix=self.had_fix,
            climb_m_s=self.climb_m_s,
            mission_id=self.mission_id,
            mission_reports=self.mission_reports,
        )


def _on_heartbeat(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    v.compid = msg.get_srcComponent()
    v.autopilot = int(msg.autopilot)
    v.vehicle_type = int(msg.type)
    v.base_mode = int(msg.base_mode)
    if int(msg.custom_mode) != v.custom_mode and v.last_heartbeat_s > -math.inf:
        v.mode_changes += 1  # autopilots drop a DO_CHANGE_SPEED demand on every mode change (README "Phase keeping")
    v.custom_mode = int(msg.custom_mode)
    v.system_status = int(msg.system_status)
    v.last_heartbeat_s = now_s
    return False


def _on_global_position(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    rebooted = v._boot(int(msg.time_boot_ms))
    v.last_position_s = now_s
    v.lat_deg = msg.lat * 1e-7
    v.lon_deg = msg.lon * 1e-7
    v.alt_rel_m = msg.relative_alt * 1e-3
    v.vn_m_s = msg.vx * 1e-2  # NED cm/s: x north, y east
    v.ve_m_s = msg.vy * 1e-2
    v.climb_m_s = -msg.vz * 1e-2  # NED: z down
    return rebooted


def _on_boot_time(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    return v._boot(int(msg.time_boot_ms))


def _on_gps(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    v.gps_fix = int(msg.fix_type)
    v.gps_fix_s = now_s
    v.had_fix = v.had_fix or v.gps_fix >= 3
    return False


def _on_home(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    v.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    return False


def _on_mission_current(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    v.mission_seq = int(msg.seq)
    v.mission_total = int(getattr(msg, "total", 0) or 0)
    v.mission_id = int(getattr(msg, "mission_id", 0) or 0)
    v.mission_reports += 1
    return False


def _on_statustext(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    v.statustexts.append(str(msg.text))
    del v.statustexts[:-20]
    return False


def _set_wind(v: VehicleState, east_m_s: float, north_m_s: float, now_s: float) -> None:
    if math.isfinite(east_m_s) and math.isfinite(north_m_s) and math.hypot(east_m_s, north_m_s) < 100.0:
        v.wind_m_s = (float(east_m_s), float(north_m_s))
        v.wind_received_s = now_s


def _on_wind(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    """ArduPilot's WIND (168): ``direction`` the wind comes FROM (deg from north), ``speed`` m/s."""
    d = math.radians(float(msg.direction))
    speed = float(msg.speed)
    _set_wind(v, -speed * math.sin(d), -speed * math.cos(d), now_s)  # blowing to: the opposite bearing
    return False


def _on_wind_cov(v: VehicleState, msg: MavMessage, now_s: float) -> bool:
    """PX4's WIND_COV (231): ``wind_x`` north, ``wind_y`` east, m/s (NED; NaN when unknown), the air's velocity."""
    _set_wind(v, float(msg.wind_y), float(msg.wind_x), now_s)
    return False


_HANDLERS: dict[str, Callable[[VehicleState, MavMessage, float], bool]] = {
    "HEARTBEAT": _on_heartbeat,
    "GLOBAL_POSITION_INT": _on_global_position,
    "ATTITUDE": _on_boot_time,
    "SYSTEM_TIME": _on_boot_time,
    "GPS_RAW_INT": _on_gps,
    "HOME_POSITION": _on_home,
    "MISSION_CURRENT": _on_mission_current,
    "STATUSTEXT": _on_statustext,
    "WIND": _on_wind,
    "WIND_COV": _on_wind_cov,
}


# --------------------------------------------------------------------------- position freshness

PositionState = Literal["fresh", "none", "awaiting", "stale", "no_fix"]

_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2-D"}


@dataclass(frozen=True, slots=True, kw_only=True)
class PositionCheck:
    """Whether a vehicle's reported position may be planned with (:func:`position_check`).

    Attributes
    ----------
    state : str
        ``fresh`` (plan with it); ``none`` (no position fix yet: not planned for, nothing
        to warn about); ``awaiting`` (its link came up, by discovery, recovery or a
        reboot, and no position arrived since: not planned for, briefly; plans wait
        for it); ``stale`` (no position for longer than the timeout while the link is
        up); ``no_fix`` (GPS_RAW_INT reports less than a 3-D fix).  ``stale`` and
        ``no_fix`` are the ones an operator is warned about.
    text : str
        Why, for the log and the live status (``""`` when fresh).
    age_s : float
        How long positions have been missing while the link was up, s.
    """

    state: PositionState
    text: str = ""
    age_s: float = 0.0

    @property
    def usable(self) -> bool:
        return self.state == "fresh"

    @property
    def failed(self) -> bool:
        """Stale or without a 3-D fix: warned about, not planned for."""
        return self.state in ("stale", "no_fix")


def position_check(t: Telemetry, now_s: float, timeout_s: float) -> PositionCheck:
    """Judge one vehicle's position at ``now_s`` (protocol clock, s).

    The age is ``min(now, last heartbeat) - max(last position, link up)``: a link that
    falls silent stops the positions and the heartbeats together, so its vehicle is
    *lost* (the fleet's heartbeat timeout), never *stale*; and a link that comes back
    (recovery, reboot) restarts the count instead of showing the age of the last
    position before the silence, which is ``awaiting`` until a new one arrives.

    Parameters
    ----------
    t : Telemetry
    now_s : float, s
    timeout_s : float, s
        ``link.position_timeout_s``.
    """
    if t.had_fix and t.gps_fix < 3:
        return PositionCheck(state="no_fix", text=f"GPS fix lost ({_FIX_NAMES.get(t.gps_fix, t.gps_fix)})")
    if not t.position_valid or (t.gps_fix_s > -math.inf and t.gps_fix < 3):
        return PositionCheck(state="none", text="no position fix yet")
    heard = min(now_s, t.last_heartbeat_s)
    since = max(t.last_position_s, t.link_up_s)
    age = max(0.0, heard - since)
    if age > timeout_s:
        if t.last_position_s < t.link_up_s:
            return PositionCheck(state="stale", text=f"no position for {age:.1f} s since its link came up", age_s=age)
        return PositionCheck(state="stale", text=f"position stale for {age:.1f} s", age_s=age)
    if t.last_position_s < t.link_up_s:
        return PositionCheck(state="awaiting", text="awaiting a position since its link came up", age_s=age)
    return PositionCheck(state="fresh", age_s=age)


# --------------------------------------------------------------------------- commands


@dataclass(frozen=True, slots=True, kw_only=True)
class CommandResult:
    ok: bool
    result: int | None
    reason: str


class CommandMachine:
    """One command with COMMAND_ACK checked and retried.

    Parameters
    ----------
    command : int
        MAV_CMD.
    params : 7 floats
        param1..param7 (for COMMAND_INT, params 5 and 6 are degE7 integers x, y).
    target_system, target_component : int
    use_int : bool
        Send COMMAND_INT (frame ``frame``) instead of COMMAND_LONG.  ArduPilot
        accepts MAV_CMD_DO_REPOSITION only as COMMAND_INT.
    policy : RetryPolicy
        IN_PROGRESS acks extend the wait; TEMPORARILY_REJECTED is retried.
        Adaptive (the default): resends after the RTO of ``rtt``, fails after
        ``policy.patience_s`` without an answer.
    rtt : RttEstimator, optional
        The vehicle's round-trip estimate: COMMAND_LONG to COMMAND_ACK is
        sampled (Karn's rule), shared with its mission transfers.
    """

    def __init__(
        self,
        command: int,
        params: tuple[float, ...],
        *,
        target_system: int,
        target_component: int = 1,
        own_system: int = 255,
        use_int: bool = False,
        frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        policy: RetryPolicy = RetryPolicy(timeout_s=1.0, retries=3),
        rtt: RttEstimator | None = None,
    ) -> None:
        if len(params) != 7:
            raise ValueError("a command takes 7 params")
        self.rtt = rtt if rtt is not None else RttEstimator()
        self._sent_at = 0.0
        self._last_sent_at = 0.0
        self._progress_at = 0.0
        self._sends = 0
        self.command = command
        self.params = params
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.use_int = use_int
        self.frame = frame
        self.policy = policy
        self.result: CommandResult | None = None
        self._attempt = 0
        self._deadline = 0.0

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def next_deadline_s(self) -> float:
        return self._deadline

    def _message(self) -> MavMessage:
        p = self.params
        if self.use_int:
            return M.MAVLink_command_int_message(
                self.target_system, self.target_component, self.frame, self.command, 0, 0,
                p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6],
            )
        return M.MAVLink_command_long_message(
            self.target_system, self.target_component, self.command, min(self._attempt, 255), *p
        )

    def _timeout_s(self) -> float:
        p = self.policy
        return self.rtt.rto_s(min_s=p.min_timeout_s, max_s=p.timeout_s) if p.adaptive else p.timeout_s

    def start(self, now_s: float) -> list[MavMessage]:
        self._deadline = now_s + self._timeout_s()
        self._sent_at = self._progress_at = self._last_sent_at = now_s
        self._sends = 1
        return [self._message()]

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.done or msg.get_type() != "COMMAND_ACK" or msg.get_srcSystem() != self.target_system:
            return []
        if int(msg.command) != self.command or getattr(msg, "target_system", 0) not in (0, self.own_system):
            return []
        code = int(msg.result)
        name = M.enums["MAV_RESULT"][code].name if code in M.enums["MAV_RESULT"] else str(code)
        if self._sends == 1 and now_s <= self._deadline:  # Karn's rule: only an answer to a command sent once, in time
            self.rtt.sample(now_s - self._sent_at)
        elif self._sends > 1:
            self.rtt.ambiguous(now_s - self._last_sent_at)
        self._sends = 0  # later acks (IN_PROGRESS, then the result) are no samples
        self._progress_at = now_s
        if code == M.MAV_RESULT_ACCEPTED:
            self.result = CommandResult(ok=True, result=code, reason="accepted")
        elif code == M.MAV_RESULT_IN_PROGRESS:
            self._deadline = now_s + 3 * self.policy.timeout_s
        elif code == M.MAV_RESULT_TEMPORARILY_REJECTED and self._attempt < self.policy.retries:
            self._deadline = now_s + self.policy.timeout_s  # "not now": try again after the full timeout, whatever the round trip
        else:
            self.result = CommandResult(ok=False, result=code, reason=name)
        return []

    def on_tick(self, now_s: float) -> list[MavMessage]:
        if self.done or now_s < self._deadline:
            return []
        p = self.policy
        if p.adaptive:
            if now_s - self._progress_at >= p.patience_s - 1e-9:
                self.result = CommandResult(ok=False, result=None, reason="timeout")
                return []
            self.rtt.on_timeout()
        elif self._attempt >= p.retries:
            self.result = CommandResult(ok=False, result=None, reason="timeout")
            return []
        self._attempt += 1
        self._sends += 1
        self._last_sent_at = now_s
        self._deadline = now_s + self._timeout_s()
        if p.adaptive:
            self._deadline = min(self._deadline, self._progress_at + p.patience_s)
        return [self._message()]
