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

* timeouts and retries: the MAVLink guide gives 1.5 s per request and 5
  retries (``RetryPolicy(adaptive=False)``).  By default the timeout adapts to
  the link instead (:class:`RttEstimator`): smoothed round-trip time plus
  four deviations, as TCP computes it (RFC 6298, Karn's rule), between 0.2 s
  and the guide's 1.5 s, doubled after every timeout until a fresh sample;
  the patience stays the guide's, a transfer fails after
  ``(retries + 1) * timeout_s`` without an answer;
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
    "RttEstimator",
    "UploadMachine",
    "WireItem",
    "mission_result_name",
    "run",
    "same_mission",
]

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from ..mav_enums import INT_FRAME_OF
from .link import Link, MavMessage, mavlink2

_log = logging.getLogger(__name__)

MAV = mavlink2
ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED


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
    timeout_s : float, s
        Fixed (``adaptive=False``): how long to wait for the vehicle's next
        message before resending.  Adaptive: the cap of the retransmission
        timeout (RTO).
    retries : int
        Fixed: resends of the same message before the transfer fails.
        Adaptive: the patience is the same time, ``(retries + 1) *
        timeout_s`` without an answer, however many resends the shorter
        timeout fits in it.
    adaptive : bool
        Resend after the RTO of the link's measured round trip
        (:class:`RttEstimator`) instead of after ``timeout_s``.
    min_timeout_s : float, s
        The floor of the adaptive RTO.
    """

    timeout_s: float = 1.5
    retries: int = 5
    adaptive: bool = True
    min_timeout_s: float = 0.2

    @property
    def patience_s(self) -> float:
        """Silence after which a transfer fails, s."""
        return (self.retries + 1) * self.timeout_s


class RttEstimator:
    """The round-trip time of one vehicle's link and its retransmission timeout (mutable).

    RFC 6298: the first sample R sets SRTT = R and RTTVAR = R / 2; later ones
    RTTVAR = 3/4 RTTVAR + 1/4 |SRTT - R| and SRTT = 7/8 SRTT + 1/8 R; the RTO
    is SRTT + max(G, 4 RTTVAR), with G = ``granularity_s`` (a floor on the
    margin so that a perfectly steady link still tolerates a slower answer).
    Before any sample the RTO is the cap.  Every timeout doubles it (up to
    the cap); callers sample only request and answer pairs whose request
    went out once (Karn's rule).

    Unlike TCP, an answer to a resent request (no sample) can also end the
    backoff: on a lossy radio most exchanges need a resend, and keeping the
    doubled RTO until the next clean sample made uploads at 30% loss as slow
    as with the fixed 1.5 s.  It does when it came as quickly after the last
    copy as the estimate expects (within SRTT + max(G, 4 RTTVAR): the
    earlier copies were lost), and fewer than ``stall_after`` such answers
    came in a row.  Otherwise (an answer later than that, as when the round
    trip grew beyond the RTO and the answer is the first copy's) the backoff
    is kept until a valid sample, as RFC 6298 does, so a link that became
    slow still gets measured.

    One estimator is shared by every protocol machine of a vehicle: commands
    and mission transfers alike measure it and use it.
    """

    def __init__(self, *, granularity_s: float = 0.1, stall_after: int = 8) -> None:
        self.granularity_s = granularity_s
        self.stall_after = stall_after
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self.backoff = 0
        self.samples = 0
        self.ambiguous_run = 0  # answers to resent requests since the last valid sample

    def sample(self, rtt_s: float) -> None:
        """One measured round trip, s (non-finite or negative values are ignored)."""
        if not (math.isfinite(rtt_s) and rtt_s >= 0.0):
            return
        if self.srtt_s is None:
            self.srtt_s = rtt_s
            self.rttvar_s = rtt_s / 2.0
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s
        self.samples += 1
        self.backoff = 0
        self.ambiguous_run = 0

    def ambiguous(self, since_last_send_s: float) -> None:
        """An answer to a resent request arrived, ``since_last_send_s`` after the last copy: no sample (Karn).

        The backoff ends when the answer looks like one to the last copy (class docstring).
        """
        self.ambiguous_run += 1
        if self.srtt_s is None or self.ambiguous_run >= self.stall_after:
            return
        if since_last_send_s <= self.srtt_s + max(self.granularity_s, 4.0 * self.rttvar_s):
            self.backoff = 0

    def on_timeout(self) -> None:
        """A request went unanswered: back off (doubling) until the next valid sample."""
        self.backoff = min(self.backoff + 1, 16)

    def rto_s(self, *, min_s: float = 0.2, max_s: float = 1.5) -> float:
        """The retransmission timeout, s, within [min(min_s, max_s), max_s]."""
        lo = min(min_s, max_s)
        if self.srtt_s is None:
            return max_s
        base = self.srtt_s + max(self.granularity_s, 4.0 * self.rttvar_s)
        return min(max_s, max(lo, base) * 2.0**self.backoff)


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
        rtt: RttEstimator | None = None,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.mission_type = mission_type
        self.policy = policy
        self.rtt = rtt if rtt is not None else RttEstimator()
        self.result: MissionResult | None = None
        self._deadline = 0.0
        self._attempts = 0
        self._resends = 0
        self._last: list[MavMessage] = []
        self._t0 = 0.0
        self._progress_at = 0.0
        self._key: tuple[Any, ...] | None = None  # the request awaiting its answer
        self._key_sent_at = 0.0
        self._key_sends = 0
        self._key_last_at = 0.0

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        """Consume one message; returns what to send in reply."""
        if self.done or not self._from_vehicle(msg):
            return []
        handler = self._HANDLERS.get(msg.get_type())
        return handler(self, msg, now_s) if handler else []

    @property
    def done(self) -> bool:
        return self.result is not None

    def _timeout_s(self) -> float:
        p = self.policy
        return self.rtt.rto_s(min_s=p.min_timeout_s, max_s=p.timeout_s) if p.adaptive else p.timeout_s

    def _arm(self, now_s: float, out: list[MavMessage], *, fresh: bool = True, key: tuple[Any, ...] | None = None) -> list[MavMessage]:
        """Send ``out`` and wait; ``key`` names the request (the same key again is a resend)."""
        self._deadline = now_s + self._timeout_s()
        if fresh:
            self._attempts = 0
            self._progress_at = now_s
        if key is not None:
            if key == self._key:
                self._key_sends += 1
            else:
                self._key, self._key_sent_at, self._key_sends = key, now_s, 1
            self._key_last_at = now_s
        self._last = out
        return out

    def _answered(self, key: tuple[Any, ...], now_s: float) -> None:
        """The answer to request ``key`` arrived: a round-trip sample if it went out once (Karn)."""
        if self._key == key:
            if self._key_sends == 1 and now_s <= self._deadline:
                self.rtt.sample(now_s - self._key_sent_at)
            elif self._key_sends == 1:
                pass  # overdue (read after its timeout fell due): likely the vehicle's own re-request, no sample
            else:
                self.rtt.ambiguous(now_s - self._key_last_at)
            self._key = None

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
        p = self.policy
        if p.adaptive:
            if now_s - self._progress_at >= p.patience_s - 1e-9:
                self._finish(now_s, ok=False, ack=None, reason="timeout")
                return []
            self.rtt.on_timeout()
        elif self._attempts >= p.retries:
            self._finish(now_s, ok=False, ack=None, reason="timeout")
            return []
        self._attempts += 1
        self._resends += 1
        if self._key is not None:
            self._key_sends += 1
            self._key_last_at = now_s
        out = self._arm(now_s, self._last, fresh=False)
        if p.adaptive:  # fail exactly when the patience runs out
            self._deadline = min(self._deadline, self._progress_at + p.patience_s)
        return out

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
    rtt : RttEstimator, optional
        The vehicle's round-trip estimate, shared with its other machines
        (a fresh one when not given).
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
        rtt: RttEstimator | None = None,
    ) -> None:
        super().__init__(
            target_system=target_system,
            target_component=target_component,
            own_system=own_system,
            mission_type=mission_type,
            policy=policy,
            rtt=rtt,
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
        return self._arm(now_s, [count], key=("count",))

    def _on_request(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            _log.debug("sys %d requested item %d of %d: ignored", self.target_system, seq, len(self.items))
            return []
        self._answered(("count",) if seq == 0 else ("item", seq - 1), now_s)
        self.requested.add(seq)
        self._error_ack = None  # the vehicle goes on after an error ACK: so do we
        return self._arm(now_s, [self._item_message(self.items[seq])], key=("item", seq))

    def _on_ack(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        code = int(msg.type)
        if code == ACCEPTED:
            self._answered(("item", len(self.items) - 1), now_s)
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
        return self._arm(
            now_s, [MAV.MAVLink_mission_request_list_message(self.target_system, self.target_component, self.mission_type)], key=("list",)
        )

    def _request(self, seq: int) -> MavMessage:
        return MAV.MAVLink_mission_request_int_message(self.target_system, self.target_component, seq, self.mission_type)

    def _next(self, now_s: float) -> list[MavMessage]:
        assert self.count is not None
        for seq in range(self.count):
            if seq not in self.received:
                return self._arm(now_s, [self._request(seq)], key=("request", seq))
        items = tuple(self.received[s] for s in range(self.count))
        self._finish(now_s, ok=True, ack=ACCEPTED, reason="accepted", items=items)
        return [MAV.MAVLink_mission_ack_message(self.target_system, self.target_component, ACCEPTED, self.mission_type)]

    def _on_count(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        self._answered(("list",), now_s)
        if self.count is None:
            self.count = int(msg.count)
        return self._next(now_s)

    def _on_item(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.count is None or not 0 <= int(msg.seq) < self.count:
            return []
        self._answered(("request", int(msg.seq)), now_s)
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
        return self._arm(
            now_s, [MAV.MAVLink_mission_clear_all_message(self.target_system, self.target_component, self.mission_type)], key=("clear",)
        )

    def _on_ack(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        code = int(msg.type)
        self._answered(("clear",), now_s)
        ok = code == ACCEPTED
        self._finish(now_s, ok=ok, ack=code, reason="accepted" if ok else f"rejected: {mission_result_name(code)}")
        return []

    _HANDLERS = {"MISSION_ACK": _on_ack}


def _wire_item(msg: MavMessage) -> WireItem:
    if msg.get_type() == "MISSION_ITEM":
        # legacy float item: degrees -> degE7 for global frames
        glob = msg.frame in INT_FRAME_OF or msg.frame in INT_FRAME_OF.values()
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
    z_tolerance_m: float = 0.02,
    param_tolerance: float = 1e-3,
) -> bool:
    """Whether a downloaded mission is the planned one, on what survives an autopilot's round trip.

    Measured with ArduPlane 4.8 and PX4 1.16 SITL (README, "Mission record"):
    frames compare by their INT equivalent (ArduPlane reports 3 for 6 and 0
    for 5), and not at all where either is not a global frame (ArduPlane
    reports a ``MAV_FRAME_MISSION`` command in frame 0); ``x``/``y`` of a
    global frame within ``xy_tolerance`` (degE7), of any other frame also
    within float32 rounding (PX4 keeps them as float parameters 5/6);
    altitudes within ``z_tolerance_m`` (ArduPilot keeps whole centimetres,
    truncated: 664.123 m comes back as 664.12 m); parameters within
    ``param_tolerance`` relative, NaN equal to NaN; item 0 is skipped when
    ``skip_home`` (ArduPilot replaces it with home); ``current`` is ignored
    (the vehicle sets it).
    """
    start = 1 if skip_home else 0
    if len(planned) != len(downloaded):
        return False
    return all(_same_item(a, b, xy_tolerance, z_tolerance_m, param_tolerance)
               for a, b in zip(planned[start:], downloaded[start:], strict=True))


_FLOAT32_EPS = 2.0**-23  # float32 rounding, relative (twice the unit roundoff)


def _same_item(a: MissionItemLike, b: MissionItemLike, xy_tolerance: int, z_tolerance_m: float, param_tolerance: float) -> bool:
    if (a.command, a.autocontinue) != (b.command, b.autocontinue):
        return False
    fa, fb = INT_FRAME_OF.get(a.frame, a.frame), INT_FRAME_OF.get(b.frame, b.frame)
    both_global = fa in _GLOBAL_INT_FRAMES and fb in _GLOBAL_INT_FRAMES
    if both_global and fa != fb:
        return False
    for pa, pb in ((a.x, b.x), (a.y, b.y)):
        if abs(pa - pb) > xy_tolerance + (0.0 if both_global else abs(pa) * _FLOAT32_EPS):
            return False
    if not abs(a.z - b.z) <= z_tolerance_m + abs(a.z) * _FLOAT32_EPS:
        return False
    for p in ("param1", "param2", "param3", "param4"):
        pa, pb = getattr(a, p), getattr(b, p)
        if not (pa == pb or abs(pa - pb) <= param_tolerance * max(1.0, abs(pa)) or (math.isnan(pa) and math.isnan(pb))):
            return False
    return True


_GLOBAL_INT_FRAMES = frozenset(INT_FRAME_OF.values())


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
