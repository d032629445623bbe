"""The ground-station side of the MAVLink mission protocol, as state machines.

Upload (MISSION_COUNT, then MISSION_ITEM_INT for every MISSION_REQUEST_INT or
legacy MISSION_REQUEST, until MISSION_ACK), download (MISSION_REQUEST_LIST,
MISSION_COUNT, MISSION_REQUEST_INT per item, MISSION_ITEM_INT or MISSION_ITEM,
then our MISSION_ACK) and clear (MISSION_CLEAR_ALL, MISSION_ACK).

The machines never touch a socket or a clock: feed them messages and the time
(:meth:`on_message`, :meth:`on_tick`) and they return the messages to send.
:func:`run` drives one over a :class:`~gcs_planner.mavlink.link.Link` with a
clock; the daemon multiplexes many of them in one loop.

Behaviour that real autopilots need (see README, "MAVLink"):

* timeouts and retries as the MAVLink guide gives them (1.5 s per request,
  5 retries);
* legacy MISSION_REQUEST (ArduPlane 4.x always uses it; PX4 after boot) is
  answered with MISSION_ITEM_INT, which both accept;
* duplicated and out-of-order requests are answered again; requests beyond
  the count are ignored;
* ArduPilot may send an error MISSION_ACK mid-upload and go on requesting
  items: an error ACK only ends the upload if no request follows it within
  the timeout;
* downloaded items keep whatever frame the vehicle reports (ArduPlane reports
  the non-INT frames 3 and 0 for the 6 and 5 uploaded): comparing missions is
  the caller's business (:func:`same_mission`).
"""

from __future__ import annotations

__all__ = [
    "ClearMachine",
    "DownloadMachine",
    "MissionItemLike",
    "MissionResult",
    "RetryPolicy",
    "UploadMachine",
    "WireItem",
    "mission_result_name",
    "run",
    "same_mission",
]

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from .link import Link, MavMessage, mavlink2

_log = logging.getLogger(__name__)

MAV = mavlink2
ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED

_INT_FRAME_OF = {
    mavlink2.MAV_FRAME_GLOBAL: mavlink2.MAV_FRAME_GLOBAL_INT,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT: mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


class MissionItemLike(Protocol):
    """What an uploadable mission item provides (MISSION_ITEM_INT's fields)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass(frozen=True, slots=True, kw_only=True)
class WireItem:
    """A mission item as it came over the wire (download result).

    ``x`` and ``y`` are degE7 integers for global frames (converted from a
    legacy MISSION_ITEM's float degrees); ``frame`` is as reported.
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class RetryPolicy:
    """Timeouts and retries of one transfer.

    Attributes
    ----------
    timeout_s : float
        How long to wait for the vehicle's next message before resending.
    retries : int
        Resends of the same message before the transfer fails.
    """

    timeout_s: float = 1.5
    retries: int = 5


@dataclass(frozen=True, slots=True, kw_only=True)
class MissionResult:
    """How a transfer ended.

    Attributes
    ----------
    ok : bool
    ack : int or None
        The vehicle's final MAV_MISSION_RESULT, when one arrived.
    reason : str
        ``accepted``, ``timeout``, ``rejected: MAV_MISSION_NO_SPACE``, ...
    items : tuple of WireItem
        Download only: the items received.
    resends : int
        How many messages were sent again after a timeout.
    duration_s : float
    """

    ok: bool
    ack: int | None
    reason: str
    items: tuple[WireItem, ...] = ()
    resends: int = 0
    duration_s: float = 0.0


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_NO_SPACE`` for 4, and so on."""
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({code})"


class _Machine:
    """Shared bookkeeping: the vehicle addressed, the timer, dispatch and the result."""

    _HANDLERS: dict[str, Callable[[Any, MavMessage, float], list[MavMessage]]] = {}

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        own_system: int = 255,
        mission_type: int = 0,
        policy: RetryPolicy = RetryPolicy(),
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.mission_type = mission_type
        self.policy = policy
        self.result: MissionResult | None = None
        self._deadline = 0.0
        self._attempts = 0
        self._resends = 0
        self._last: list[MavMessage] = []
        self._t0 = 0.0

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        """Consume one message; returns what to send in reply."""
        if self.done or not self._from_vehicle(msg):
            return []
        handler = self._HANDLERS.get(msg.get_type())
        return handler(self, msg, now_s) if handler else []

    @property
    def done(self) -> bool:
        return self.result is not None

    def _arm(self, now_s: float, out: list[MavMessage], *, fresh: bool = True) -> list[MavMessage]:
        self._deadline = now_s + self.policy.timeout_s
        if fresh:
            self._attempts = 0
        self._last = out
        return out

    def _from_vehicle(self, msg: MavMessage) -> bool:
        if msg.get_srcSystem() != self.target_system:
            return False
        tgt = getattr(msg, "target_system", 0)
        if tgt not in (0, self.own_system):
            return False
        return getattr(msg, "mission_type", 0) == self.mission_type

    def on_tick(self, now_s: float) -> list[MavMessage]:
        """Resend on timeout; fail after ``policy.retries`` resends."""
        if self.done or now_s < self._deadline:
            return []
        return self._timeout(now_s)

    def _timeout(self, now_s: float) -> list[MavMessage]:
        if self._attempts >= self.policy.retries:
            self._finish(now_s, ok=False, ack=None, reason="timeout")
            return []
        self._attempts += 1
        self._resends += 1
        return self._arm(now_s, self._last, fresh=False)

    def _finish(self, now_s: float, *, ok: bool, ack: int | None, reason: str, items: tuple[WireItem, ...] = ()) -> None:
        self.result = MissionResult(
            ok=ok, ack=ack, reason=reason, items=items, resends=self._resends, duration_s=max(0.0, now_s - self._t0)
        )

    @property
    def next_deadline_s(self) -> float:
        return self._deadline


class UploadMachine(_Machine):
    """Upload a mission: MISSION_COUNT, then answer the vehicle's requests.

    Parameters
    ----------
    items : sequence of MissionItemLike
        Items in order; their ``seq`` must be 0 .. n-1.
    target_system, target_component : int
        The vehicle.
    own_system : int
        Our MAVLink system id (messages addressed elsewhere are ignored).
    mission_type : int
        MAV_MISSION_TYPE (0 = mission).
    policy : RetryPolicy
    """

    def __init__(
        self,
        items: Sequence[MissionItemLike],
        *,
        target_system: int,
        target_component: int = 1,
        own_system: int = 255,
        mission_type: int = 0,
        policy: RetryPolicy = RetryPolicy(),
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            own_system=own_system,
            mission_type=mission_type,
            policy=policy,
        )
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"mission item {i} has seq {it.seq}")
        self.items = list(items)
        self.requested: set[int] = set()
        self._error_ack: int | None = None

    def start(self, now_s: float) -> list[MavMessage]:
        self._t0 = now_s
        count = MAV.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self.items), self.mission_type
        )
        return self._arm(now_s, [count])

    def _on_request(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            _log.debug("sys %d requested item %d of %d: ignored", self.target_system, seq, len(self.items))
            return []
        self.requested.add(seq)
        self._error_ack = None  # the vehicle goes on after an error ACK: so do we
        return self._arm(now_s, [self._item_message(self.items[seq])])

    def _on_ack(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        code = int(msg.type)
        if code == ACCEPTED:
            if len(self.requested) == len(self.items):
                self._finish(now_s, ok=True, ack=code, reason="accepted")
            else:
                # an ACCEPTED before every item was requested: only valid for an empty mission
                missing = len(self.items) - len(self.requested)
                self._finish(now_s, ok=not self.items, ack=code, reason=f"accepted with {missing} item(s) never requested")
            return []
        # Error: ArduPilot may still request items; wait one timeout before giving up.
        self._error_ack = code
        self._deadline = now_s + self.policy.timeout_s
        self._last = []
        return []

    def _timeout(self, now_s: float) -> list[MavMessage]:
        if self._error_ack is not None:
            self._finish(now_s, ok=False, ack=self._error_ack, reason=f"rejected: {mission_result_name(self._error_ack)}")
            return []
        return super()._timeout(now_s)

    def _item_message(self, it: MissionItemLike) -> MavMessage:
        return MAV.MAVLink_mission_item_int_message(
            self.target_system,
            self.target_component,
            it.seq,
            it.frame,
            it.command,
            it.current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            self.mission_type,
        )

    _HANDLERS: dict[str, Callable[[UploadMachine, MavMessage, float], list[MavMessage]]] = {
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
    }


class DownloadMachine(_Machine):
    """Download a mission: MISSION_REQUEST_LIST, MISSION_COUNT, one request per item."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.count: int | None = None
        self.received: dict[int, WireItem] = {}

    def start(self, now_s: float) -> list[MavMessage]:
        self._t0 = now_s
        return self._arm(now_s, [MAV.MAVLink_mission_request_list_message(self.target_system, self.target_component, self.mission_type)])

    def _request(self, seq: int) -> MavMessage:
        return MAV.MAVLink_mission_request_int_message(self.target_system, self.target_component, seq, self.mission_type)

    def _next(self, now_s: float) -> list[MavMessage]:
        assert self.count is not None
        for seq in range(self.count):
            if seq not in self.received:
                return self._arm(now_s, [self._request(seq)])
        items = tuple(self.received[s] for s in range(self.count))
        self._finish(now_s, ok=True, ack=ACCEPTED, reason="accepted", items=items)
        return [MAV.MAVLink_mission_ack_message(self.target_system, self.target_component, ACCEPTED, self.mission_type)]

    def _on_count(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.count is None:
            self.count = int(msg.count)
        return self._next(now_s)

    def _on_item(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.count is None or not 0 <= int(msg.seq) < self.count:
            return []
        self.received[int(msg.seq)] = _wire_item(msg)
        return self._next(now_s)

    def _on_ack(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        code = int(msg.type)
        if code != ACCEPTED:
            self._finish(now_s, ok=False, ack=code, reason=f"rejected: {mission_result_name(code)}")
        return []

    _HANDLERS: dict[str, Callable[[DownloadMachine, MavMessage, float], list[MavMessage]]] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_ACK": _on_ack,
    }


class ClearMachine(_Machine):
    """Clear a mission: MISSION_CLEAR_ALL until MISSION_ACK."""

    def start(self, now_s: float) -> list[MavMessage]:
        self._t0 = now_s
        return self._arm(now_s, [MAV.MAVLink_mission_clear_all_message(self.target_system, self.target_component, self.mission_type)])

    def _on_ack(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        code = int(msg.type)
        ok = code == ACCEPTED
        self._finish(now_s, ok=ok, ack=code, reason="accepted" if ok else f"rejected: {mission_result_name(code)}")
        return []

    _HANDLERS = {"MISSION_ACK": _on_ack}


def _wire_item(msg: MavMessage) -> WireItem:
    if msg.get_type() == "MISSION_ITEM":
        # legacy float item: degrees -> degE7 for global frames
        glob = msg.frame in _INT_FRAME_OF or msg.frame in _INT_FRAME_OF.values()
        x = int(round(msg.x * 1e7)) if glob else int(round(msg.x))
        y = int(round(msg.y * 1e7)) if glob else int(round(msg.y))
    else:
        x, y = int(msg.x), int(msg.y)
    return WireItem(
        seq=int(msg.seq),
        frame=int(msg.frame),
        command=int(msg.command),
        current=int(msg.current),
        autocontinue=int(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=x,
        y=y,
        z=float(msg.z),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )


def same_mission(
    planned: Sequence[MissionItemLike],
    downloaded: Sequence[MissionItemLike],
    *,
    skip_home: bool,
    xy_tolerance: int = 1,
    z_tolerance_m: float = 0.01,
    param_tolerance: float = 1e-3,
) -> bool:
    """Whether a downloaded mission is the planned one.

    Frames compare by their INT equivalent (ArduPlane reports 3 for 6); item 0
    is skipped when ``skip_home`` (ArduPilot replaces it with home); ``current``
    is ignored (the vehicle sets it).
    """
    start = 1 if skip_home else 0
    if len(planned) != len(downloaded):
        return False
    for a, b in zip(planned[start:], downloaded[start:], strict=True):
        fa, fb = _INT_FRAME_OF.get(a.frame, a.frame), _INT_FRAME_OF.get(b.frame, b.frame)
        if (fa, a.command, a.autocontinue) != (fb, b.command, b.autocontinue):
            return False
        if abs(a.x - b.x) > xy_tolerance or abs(a.y - b.y) > xy_tolerance or abs(a.z - b.z) > z_tolerance_m:
            return False
        for p in ("param1", "param2", "param3", "param4"):
            pa, pb = getattr(a, p), getattr(b, p)
            if not (pa == pb or abs(pa - pb) <= param_tolerance * max(1.0, abs(pa))):
                return False
    return True


def run(
    machine: UploadMachine | DownloadMachine | ClearMachine,
    link: Link,
    clock: Callable[[], float],
    *,
    poll_s: float = 0.05,
    on_other: Callable[[MavMessage], None] | None = None,
) -> MissionResult:
    """Drive one machine over a link until it finishes.

    Parameters
    ----------
    machine : a fresh machine
    link : Link
    clock : callable returning seconds
        Time as the machine sees it (``time.monotonic``, or a simulator's clock).
    poll_s : float
        Longest single wait on the link, in wall seconds.
    on_other : callable, optional
        Receives every message the machine does not consume (telemetry), so the
        caller's state stays current during a transfer.

    Returns
    -------
    MissionResult
    """
    for out in machine.start(clock()):
        link.send(out)
    while not machine.done:
        now = clock()
        wait = max(0.0, min(poll_s, machine.next_deadline_s - now))
        msg = link.recv(wait)
        now = clock()
        outs = machine.on_message(msg, now) if msg is not None else []
        if msg is not None and not outs and on_other is not None and msg.get_type() not in _MISSION_TYPES:
            on_other(msg)
        outs += machine.on_tick(now)
        for out in outs:
            link.send(out)
    assert machine.result is not None
    return machine.result


_MISSION_TYPES = frozenset(
    {"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT"}
)
