"""The fleet: aircraft discovered on the ground station's links.

Vehicles are discovered from HEARTBEAT (an autopilot component, not another
ground station); only fixed-wing aircraft are planned for, others are listed
and left alone.  A vehicle is *lost* after ``heartbeat_timeout_s`` without a
heartbeat and recovered when heartbeats resume; a reboot (its boot time going
backwards) is an event too.  A vehicle whose position is older than
``position_timeout_s`` while its link is up, or whose GPS reports less than a
3-D fix, has *lost its position* (one WARNING line, ``sys N: position stale for
3.4 s: not planned for``) until fresh 3-D fixes return (an INFO line): events
``position_lost`` and ``position_back`` (:func:`~.vehicle.position_check`).  On discovery, recovery and reboot the fleet asks
for telemetry with MAV_CMD_SET_MESSAGE_INTERVAL, falling back to
REQUEST_DATA_STREAM when the autopilot refuses or ignores it, and downloads
the mission the aircraft already flies.

The fleet sends the ground station's own HEARTBEAT (MAV_TYPE_GCS) once a
second on every link: PX4 sends STATUSTEXT only to links that do.

Messages are routed to the vehicle's protocol machines (telemetry set-up,
download, the mission job); everything else on the link (TIMESYNC,
TERRAIN_REQUEST, SIMSTATE, ESC telemetry, other vehicles' traffic) falls
through the dispatch tables and is ignored.
"""

from __future__ import annotations

__all__ = ["Fleet", "FleetEvent", "VehicleRecord"]

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from .forward import Forwarder, PeerFrame, changes_aircraft
from .link import Link, MavMessage, mavlink2
from .mission_protocol import DownloadMachine, RetryPolicy, RttEstimator, WireItem
from .tlog import TlogWriter
from .vehicle import CommandMachine, PositionCheck, VehicleState, position_check

M = mavlink2
_log = logging.getLogger(__name__)

EventKind = Literal["discovered", "lost", "recovered", "rebooted", "mission_downloaded", "mission_download_failed",
                    "position_lost", "position_back", "operator_command"]

_TELEMETRY = (  # (message id, rate Hz)
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 2.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
)
_WIND_TELEMETRY = {  # the wind estimate, last (an autopilot may refuse it): ArduPilot's WIND, PX4's WIND_COV
    "ardupilot": (M.MAVLINK_MSG_ID_WIND, 1.0),
    "px4": (M.MAVLINK_MSG_ID_WIND_COV, 1.0),
}
_NOT_VEHICLES = frozenset({M.MAV_TYPE_GCS, M.MAV_TYPE_GIMBAL, M.MAV_TYPE_ADSB, M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_TYPE_CAMERA})


def _signed_frame(msg: MavMessage) -> bool:
    """Whether a message came in a MAVLink 2 frame flagged as signed (valid or not)."""
    buf = msg.get_msgbuf()
    return len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & 0x01)


@dataclass(frozen=True, slots=True, kw_only=True)
class FleetEvent:
    """Something that happened to an aircraft.

    ``detail``: for ``operator_command``, what another ground station sent it and
    from where (``MISSION_COUNT from udp:127.0.0.1:14550``); empty otherwise.
    """

    kind: EventKind
    sysid: int
    detail: str = ""  # operator_command: what and from where ("MISSION_COUNT from udp:127.0.0.1:14550")


def _message_name(msg_id: int) -> str:
    cls = M.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"message {msg_id}"


class _TelemetrySetup:
    """Ask for telemetry: SET_MESSAGE_INTERVAL per message, else REQUEST_DATA_STREAM."""

    def __init__(self, sysid: int, compid: int, own: int, rtt: RttEstimator | None = None, flavour: str = "") -> None:
        self.sysid, self.compid, self.own = sysid, compid, own
        self.rtt = rtt
        self.queue = list(_TELEMETRY)
        if flavour in _WIND_TELEMETRY:
            self.queue.append(_WIND_TELEMETRY[flavour])
        self.machine: CommandMachine | None = None
        self.done = False
        self.fallback = False

    @property
    def next_deadline_s(self) -> float:
        return self.machine.next_deadline_s if self.machine else 0.0

    def _next(self, now_s: float) -> list[MavMessage]:
        if not self.queue:
            self.done = True
            home = CommandMachine(
                M.MAV_CMD_REQUEST_MESSAGE,
                (float(M.MAVLINK_MSG_ID_HOME_POSITION), 0, 0, 0, 0, 0, 0),
                target_system=self.sysid,
                target_component=self.compid,
                own_system=self.own,
                rtt=self.rtt,
            )
            return home.start(now_s)  # fire and forget: HOME_POSITION also streams on ArduPilot
        msg_id, rate = self.queue.pop(0)
        self.machine = CommandMachine(
            M.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(msg_id), 1e6 / rate, 0, 0, 0, 0, 0),
            target_system=self.sysid,
            target_component=self.compid,
            own_system=self.own,
            policy=RetryPolicy(timeout_s=1.0, retries=2),
            rtt=self.rtt,
        )
        return self.machine.start(now_s)

    def start(self, now_s: float) -> list[MavMessage]:
        return self._next(now_s)

    def _check(self, now_s: float) -> list[MavMessage]:
        if self.machine is None or not self.machine.done:
            return []
        res = self.machine.result
        assert res is not None
        if not res.ok and res.result not in (None, M.MAV_RESULT_UNSUPPORTED):
            # the command works but not for this message (PX4 answers FAILED for MISSION_CURRENT,
            # which its mission manager sends on its own, not as a configurable stream): go on
            _log.info("sys %d: SET_MESSAGE_INTERVAL %s refused (%s); it comes at the autopilot's own rate, if at all",
                      self.sysid, _message_name(int(self.machine.params[0])), res.reason)
            return self._next(now_s)
        if not res.ok and not self.fallback:
            self.fallback = True
            self.queue = []
            _log.info("sys %d: SET_MESSAGE_INTERVAL %s: falling back to REQUEST_DATA_STREAM", self.sysid, res.reason)
            self.done = True
            return [M.MAVLink_request_data_stream_message(self.sysid, self.compid, M.MAV_DATA_STREAM_ALL, 4, 1)]
        return self._next(now_s)

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.machine is None or self.done:
            return []
        return self.machine.on_message(msg, now_s) + self._check(now_s)

    def on_tick(self, now_s: float) -> list[MavMessage]:
        if self.machine is None or self.done:
            return []
        return self.machine.on_tick(now_s) + self._check(now_s)


@dataclass(slots=True)
class VehicleRecord:
    """One aircraft as the ground station knows it (mutable)."""

    sysid: int
    link_index: int
    telemetry: VehicleState
    first_seen_s: float
    lost: bool = False
    machines: list[Any] = field(default_factory=list)
    job: Any = None
    onboard_mission: tuple[WireItem, ...] | None = None
    uploaded_key: tuple[Any, ...] | None = None
    last_upload: str = ""
    last_upload_s: float | None = None
    assigned_group: int | None = None
    circle: tuple[float, float, float, str] | None = None  # x_m, y_m, radius_m, direction
    last_event_log_s: float = -1e18
    rtt: RttEstimator = field(default_factory=RttEstimator)  # its link's round trip, shared by all its machines
    position: PositionCheck = PositionCheck(state="none", text="no position fix yet")  # judged at every tick
    position_warned: bool = False  # its stale position or lost fix was told (once), until fresh fixes return

    @property
    def planned(self) -> bool:
        """A fixed-wing aircraft (others are listed and left alone)."""
        return self.telemetry.snapshot().fixed_wing


class Fleet:
    """Vehicles on a set of links (mutable; owned by the daemon).

    Parameters
    ----------
    links : sequence of Link
    own_sysid : int
        The ground station's system id (255 by default); its own echoes are ignored.
    heartbeat_timeout_s : float
        Silence after which a vehicle is lost.
    position_timeout_s : float
        A position older than this (while heartbeats arrive) is stale.
    tlog : TlogWriter, optional
        Records every frame in both directions.
    download_on_discovery : bool
        Download the mission each aircraft already flies (a restarted daemon
        then uploads only what differs).
    silence_warn_s, silence_repeat_s : float
        A link on which no valid MAVLink frame arrived for ``silence_warn_s``
        (since the first tick, or since its last frame) gets a WARNING line
        naming it, repeated every ``silence_repeat_s`` while it stays silent.
    forwarder : Forwarder, optional
        Other ground stations (``--forward``, :mod:`.forward`): every frame the
        links receive (but our own echoes) and every frame this ground station
        sends (its HEARTBEAT once, not once per link) is passed on to them as
        it is; what they send is written, as it is, to the link of the
        aircraft it targets (``target_system``; every link when it is 0, absent,
        or an aircraft not heard yet), never handled as the aircraft's.  A
        frame that changes an aircraft (:func:`.forward.changes_aircraft`) is
        an ``operator_command`` event for that aircraft (for every aircraft
        when broadcast).
    """

    def __init__(
        self,
        links: Sequence[Link],
        *,
        own_sysid: int = 255,
        heartbeat_timeout_s: float = 5.0,
        position_timeout_s: float = 3.0,
        tlog: TlogWriter | None = None,
        download_on_discovery: bool = True,
        silence_warn_s: float = 5.0,
        silence_repeat_s: float = 30.0,
        forwarder: Forwarder | None = None,
    ) -> None:
        self.links = list(links)
        self.forwarder = forwarder
        self._own_id_warned: set[str] = set()  # forward sources told they use our system id
        self.silence_warn_s = silence_warn_s
        self.silence_repeat_s = silence_repeat_s
        self.last_heard_s: list[float | None] = [None] * len(self.links)  # protocol clock of each link's last frame
        self._silent_since: list[float] | None = None
        self._silence_note_at: list[float] = [0.0] * len(self.links)
        self.own_sysid = own_sysid
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.position_timeout_s = position_timeout_s
        self.tlog = tlog
        self.download_on_discovery = download_on_discovery
        self.vehicles: dict[int, VehicleRecord] = {}
        self.others: dict[int, str] = {}
        self._next_heartbeat = 0.0
        self.link_errors: dict[int, str] = {}  # link index -> its latest socket error, while failing
        self._failing: dict[tuple[int, str], str] = {}  # (link index, "send" | "receive") -> error text

    # ------------------------------------------------------------------ sending

    def send(self, link_index: int, msgs: Sequence[MavMessage], *, forward: bool = True) -> None:
        """Encode and send ``msgs`` on one link; shown to the forward endpoints too unless ``forward`` is False."""
        link = self.links[link_index]
        for msg in msgs:
            try:
                link.send(msg)
            except OSError as exc:  # a socket error on one link must not stop the others
                self._link_failed(link_index, "send", exc)
                return
            self._link_works(link_index, "send")
            if self.tlog is not None:
                self.tlog.write(msg)
            if forward and self.forwarder is not None:
                self.forwarder.send(msg.get_msgbuf())

    def _write(self, link_index: int, msg: MavMessage) -> None:
        """Write a forwarded frame to one link as it came (its signature, if any, kept)."""
        try:
            self.links[link_index].write(bytes(msg.get_msgbuf()))
        except OSError as exc:
            self._link_failed(link_index, "send", exc)
            return
        self._link_works(link_index, "send")
        if self.tlog is not None:
            self.tlog.write(msg)

    def send_to(self, rec: VehicleRecord, msgs: Sequence[MavMessage]) -> None:
        self.send(rec.link_index, msgs)

    # ------------------------------------------------------------------ receiving

    def poll(self, now_s: float, *, max_per_link: int = 500) -> list[FleetEvent]:
        """Read what every link has now (bounded), update and route it."""
        events: list[FleetEvent] = []
        for i, link in enumerate(self.links):
            for _ in range(max_per_link):
                try:
                    msg = link.recv(0.0)
                except OSError as exc:
                    self._link_failed(i, "receive", exc)
                    break
                if msg is None:
                    break
                self._link_works(i, "receive")
                self.last_heard_s[i] = now_s
                if self._silent_since is not None:
                    self._silent_since[i] = now_s
                    self._silence_note_at[i] = now_s + self.silence_warn_s
                if self.tlog is not None:
                    self.tlog.write(msg)
                if self.forwarder is not None and msg.get_srcSystem() != self.own_sysid:
                    self.forwarder.send(msg.get_msgbuf())
                events.extend(self._handle(i, msg, now_s))
        if self.forwarder is not None:
            for frame in self.forwarder.poll(max_frames=max_per_link):
                events.extend(self._from_forward(frame))
        return events

    def _from_forward(self, frame: PeerFrame) -> list[FleetEvent]:
        """Route a frame from a forward endpoint to the aircraft (module docstring of :mod:`.forward`)."""
        msg = frame.msg
        if msg.get_srcSystem() == self.own_sysid and frame.source not in self._own_id_warned:
            self._own_id_warned.add(frame.source)
            _log.warning("--forward %s: that ground station uses our system id %d: the aircraft's answers to it and to us "
                         "cannot be told apart; give it another (MAVProxy --source-system 254, QGroundControl's "
                         "MAVLink settings) or this one another (--sysid)", frame.source, self.own_sysid)
        target = int(getattr(msg, "target_system", 0) or 0)
        if target == self.own_sysid:
            return []  # for this ground station, not for an aircraft
        rec = self.vehicles.get(target) if target else None
        for i in [rec.link_index] if rec is not None else range(len(self.links)):
            self._write(i, msg)
        what = changes_aircraft(msg)
        if what is None:
            return []
        detail = f"{what} from {frame.source}"
        _log.debug("sys %s: %s", target or "all", detail)
        sysids = [target] if target else sorted(self.vehicles)
        return [FleetEvent(kind="operator_command", sysid=s, detail=detail) for s in sysids]

    def _handle(self, link_index: int, msg: MavMessage, now_s: float) -> list[FleetEvent]:
        sysid = msg.get_srcSystem()
        if sysid in (0, self.own_sysid):
            return []
        rec = self.vehicles.get(sysid)
        events: list[FleetEvent] = []
        if rec is None:
            if msg.get_type() != "HEARTBEAT":
                return []
            if msg.type in _NOT_VEHICLES or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                self.others.setdefault(sysid, f"type {msg.type}")
                return []
            rec = VehicleRecord(sysid=sysid, link_index=link_index, telemetry=VehicleState(sysid=sysid), first_seen_s=now_s)
            self.vehicles[sysid] = rec
            rec.telemetry.handle(msg, now_s)
            rec.telemetry.link_up_s = now_s
            _log.info("discovered sys %d on link %d (%s, type %d)", sysid, link_index, rec.telemetry.flavour, msg.type,
                      extra={"fields": {"event": "discovered", "sysid": sysid, "link": link_index,
                                        "autopilot": rec.telemetry.flavour, "mav_type": int(msg.type)}})
            events.append(FleetEvent(kind="discovered", sysid=sysid))
            if _signed_frame(msg) and getattr(self.links[link_index], "signing", None) is None:
                _log.warning("sys %d signs its messages (MAVLink 2 signing) and this ground station has no key "
                             "(link.signing_key): it will ignore our commands and mission uploads", sysid)
            self._setup(rec, now_s)
            return events
        if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() != rec.telemetry.compid and msg.autopilot == M.MAV_AUTOPILOT_INVALID:
            return []  # another component of the same system (a camera, a companion computer)
        rec.link_index = link_index  # a vehicle may move between redundant links
        if rec.telemetry.handle(msg, now_s):
            _log.warning("sys %d rebooted", sysid)
            rec.uploaded_key = None
            rec.onboard_mission = None
            rec.telemetry.link_up_s = now_s
            events.append(FleetEvent(kind="rebooted", sysid=sysid))
            self._setup(rec, now_s)
        if rec.lost and msg.get_type() == "HEARTBEAT":
            rec.lost = False
            rec.telemetry.link_up_s = now_s  # the position from before the silence is no position now
            _log.info("sys %d recovered", sysid, extra={"fields": {"event": "recovered", "sysid": sysid}})
            events.append(FleetEvent(kind="recovered", sysid=sysid))
            self._setup(rec, now_s)
        if msg.get_type() == "UNKNOWN_410" and now_s - rec.last_event_log_s > 30.0:
            # PX4 explains refusals (arming, mission start) only in EVENT messages, which
            # pymavlink's dialects do not decode: say that one came, so an operator looks
            rec.last_event_log_s = now_s
            _log.warning("sys %d sent a PX4 EVENT (id 410): a refusal or a warning; QGroundControl shows its text", sysid)
        for m in [*rec.machines, rec.job]:
            if m is not None and not m.done:
                self.send_to(rec, m.on_message(msg, now_s))
        events.extend(self._reap(rec))
        return events

    def _setup(self, rec: VehicleRecord, now_s: float) -> None:
        rec.machines = [m for m in rec.machines if not m.done]
        setup = _TelemetrySetup(rec.sysid, rec.telemetry.compid, self.own_sysid, rec.rtt, rec.telemetry.flavour)
        rec.machines.append(setup)
        self.send_to(rec, setup.start(now_s))
        if self.download_on_discovery and rec.job is None:
            self.download_mission(rec, now_s)

    def download_mission(self, rec: VehicleRecord, now_s: float) -> None:
        """Read the mission ``rec`` holds: a ``mission_downloaded`` event (or ``mission_download_failed``) follows."""
        dl = DownloadMachine(target_system=rec.sysid, target_component=rec.telemetry.compid, own_system=self.own_sysid, rtt=rec.rtt)
        rec.machines.append(dl)
        self.send_to(rec, dl.start(now_s))

    def _reap(self, rec: VehicleRecord) -> list[FleetEvent]:
        events = []
        keep = []
        for m in rec.machines:
            if not m.done:
                keep.append(m)
            elif isinstance(m, DownloadMachine) and m.result is not None and m.result.ok:
                rec.onboard_mission = m.result.items
                _log.info("sys %d: mission downloaded: %d item(s)", rec.sysid, len(m.result.items),
                          extra={"fields": {"event": "mission_downloaded", "sysid": rec.sysid, "items": len(m.result.items)}})
                events.append(FleetEvent(kind="mission_downloaded", sysid=rec.sysid))
            elif isinstance(m, DownloadMachine) and m.result is not None:
                _log.warning("sys %d: mission download failed: %s", rec.sysid, m.result.reason)
                events.append(FleetEvent(kind="mission_download_failed", sysid=rec.sysid))
        rec.machines = keep
        return events

    # ------------------------------------------------------------------ time

    def tick(self, now_s: float) -> list[FleetEvent]:
        """Heartbeats out, timeouts of every machine, lost vehicles."""
        events: list[FleetEvent] = []
        if now_s >= self._next_heartbeat:
            self._next_heartbeat = now_s + 1.0
            hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)
            for i in range(len(self.links)):
                self.send(i, [hb], forward=i == 0)  # the other ground stations see our heartbeat once
        self._note_silence(now_s)
        for rec in self.vehicles.values():
            if not rec.lost and now_s - rec.telemetry.last_heartbeat_s > self.heartbeat_timeout_s:
                rec.lost = True
                _log.warning("sys %d lost: no heartbeat for %.0f s", rec.sysid, now_s - rec.telemetry.last_heartbeat_s,
                             extra={"fields": {"event": "lost", "sysid": rec.sysid}})
                events.append(FleetEvent(kind="lost", sysid=rec.sysid))
            if not rec.lost:
                events.extend(self._judge_position(rec, now_s))
            for m in [*rec.machines, rec.job]:
                if m is not None and not m.done:
                    self.send_to(rec, m.on_tick(now_s))
            events.extend(self._reap(rec))
        return events

    def _judge_position(self, rec: VehicleRecord, now_s: float) -> list[FleetEvent]:
        """Judge ``rec``'s position; warn once when it goes stale or loses its fix, tell when it is back."""
        snap = rec.telemetry.snapshot()
        check = position_check(snap, now_s, self.position_timeout_s)
        rec.position = check
        if not snap.fixed_wing:
            return []
        fields = {"sysid": rec.sysid, "state": check.state, "why": check.text, "age_s": check.age_s}
        if check.failed and not rec.position_warned:
            rec.position_warned = True
            _log.warning("sys %d: %s: not planned for", rec.sysid, check.text,
                         extra={"fields": {"event": "position_lost", **fields}})
            return [FleetEvent(kind="position_lost", sysid=rec.sysid)]
        if check.usable and rec.position_warned:
            rec.position_warned = False
            _log.info("sys %d: fresh positions with a 3-D fix again: planned for again", rec.sysid,
                      extra={"fields": {"event": "position_back", **fields}})
            return [FleetEvent(kind="position_back", sysid=rec.sysid)]
        return []

    def _link_failed(self, link_index: int, what: str, exc: OSError) -> None:
        """Log a link's socket error once per direction (again only when it changes), not on every pass."""
        text = f"{what} failed: {exc}"
        if self._failing.get((link_index, what)) != text:
            _log.warning("link %s: %s", self.link_name(link_index), text)
        self._failing[(link_index, what)] = text
        self.link_errors[link_index] = text

    def _link_works(self, link_index: int, what: str) -> None:
        if self._failing.pop((link_index, what), None) is not None:
            _log.info("link %s: %s works again", self.link_name(link_index), what)
            if not any(i == link_index for i, _ in self._failing):
                self.link_errors.pop(link_index, None)

    def link_name(self, link_index: int) -> str:
        """The link's connection string (``link 2`` for links without one)."""
        return getattr(self.links[link_index], "connection", None) or f"{link_index}"

    def _note_silence(self, now_s: float) -> None:
        """A WARNING per link that has heard nothing for ``silence_warn_s``, then every ``silence_repeat_s``."""
        if self._silent_since is None:  # the first tick starts every link's clock
            self._silent_since = [now_s if t is None else t for t in self.last_heard_s]
            self._silence_note_at = [t + self.silence_warn_s for t in self._silent_since]
        for i, since in enumerate(self._silent_since):
            if now_s < self._silence_note_at[i]:
                continue
            quiet_s = now_s - since
            self._silence_note_at[i] = now_s + self.silence_repeat_s
            if self.last_heard_s[i] is None:
                _log.warning("link %s: no MAVLink heard for %.0f s (is the aircraft or radio on, the address and port right?)",
                             self.link_name(i), quiet_s)
            else:
                _log.warning("link %s: no MAVLink heard for %.0f s (it had traffic before)", self.link_name(i), quiet_s)

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self.forwarder is not None:
            self.forwarder.close()
        if self.tlog is not None:
            self.tlog.close()
