"""The vehicle side of the MAVLink mission protocol, as ArduPlane 4.x behaves.

Upload: MISSION_COUNT -> the server requests each item (MISSION_REQUEST, id 40,
as ArduPlane does even over MAVLink 2; MISSION_REQUEST_INT with
``request_int=True``, as PX4 does) -> MISSION_ITEM_INT or MISSION_ITEM ->
"Flight plan received" and MISSION_ACK.  Not atomic, as ArduPlane's
MissionItemProtocol_Waypoints: the accepted MISSION_COUNT truncates the stored
mission to the new count, and every item is written over the stored one as it
arrives.  An unsupported command or a bad coordinate ends the upload with the
reason in MISSION_ACK, and so does a client that goes silent (re-requests every
``retry_s`` of simulated time, then "Mission upload timeout" and
MAV_MISSION_OPERATION_CANCELLED after ``retries`` of them): what was written so
far stays, the new items first and the previous mission's after them, up to the
new count.  (The mission being flown does not change with what is stored: see
:meth:`sitl.autopilot.Autopilot.write_items`.)  Item 0 is home: it is accepted
without looking and discarded.  A legacy MISSION_ITEM is accepted with the
warning ArduPlane sends ("got MISSION_ITEM; GCS should send MISSION_ITEM_INT").
A duplicate of an item already received is ignored, an item ahead of the
expected one makes the server request the expected one again, and one beyond
the count is answered with MAV_MISSION_INVALID_SEQUENCE while the upload goes
on.  A repeat of the last item after completion is answered with the ACK again
(the client lost it).  During an upload a MISSION_COUNT from another client is
DENIED, as are downloads (MISSION_REQUEST_LIST, MISSION_REQUEST_INT); a
client's MISSION_ACK does not cancel it (ArduPilot waits for its timeout).

Download: MISSION_REQUEST_LIST -> MISSION_COUNT (home included) -> items on
request (MISSION_ITEM_INT for MISSION_REQUEST_INT, MISSION_ITEM for the
legacy MISSION_REQUEST), in stored form (see :mod:`sitl.mission`).

MISSION_CLEAR_ALL is refused with MAV_MISSION_ERROR while the mission runs
(in AUTO) or an upload is in progress, as AP_Mission::clear refuses it.

Only the plain mission type is implemented: fence and rally requests are
answered with MISSION_ACK MAV_MISSION_UNSUPPORTED.  While the autopilot
initialises (the INITIALISING heartbeats) an upload is refused with
MAV_MISSION_NO_SPACE and "Only 0 items are supported", as ArduPlane refuses it
before its mission storage is set up; the GPS fix does not matter.

Time is the simulator's clock (seconds), passed to every call.
"""

from __future__ import annotations

__all__ = ["MissionServer", "Reply"]

import logging
from collections.abc import Callable
from dataclasses import dataclass

from gcs_planner.mavlink.link import MavMessage
from gcs_planner.mavlink.link import mavlink2 as _m

from .mission import StoredItem, item_from_message, item_to_message

Reply = Callable[[MavMessage], None]

_log = logging.getLogger(__name__)


@dataclass(slots=True)
class _Upload:
    peer: tuple[int, int]
    count: int
    reply: Reply
    expected: int = 0
    last_request_s: float = 0.0
    retries_left: int = 0
    warned_legacy: bool = False


@dataclass(slots=True)
class _Completed:
    peer: tuple[int, int]
    last_seq: int
    at_s: float


def _written(seq: int, count: int) -> str:
    """What an upload that ended before item ``seq`` of ``count`` left stored, as ArduPlane leaves it."""
    kept = f"the previous mission's items after them, up to {count - 1} items" if seq > 1 else \
        f"the previous mission, cut to at most {count - 1} items"
    new = f"items 1-{seq - 1} of it written, " if seq > 1 else "no item of it written: "
    return new + kept + " (not atomic, as ArduPlane)"


class MissionServer:
    """Mission protocol state machine of one vehicle (mutable).

    Parameters
    ----------
    stored : callable() -> tuple of StoredItem
        The current mission with home at index 0.
    commit : callable(tuple of StoredItem)
        Install the mission (items after home) once an upload completed or the
        mission was cleared.
    write : callable(tuple of StoredItem)
        Store the mission (items after home) while an upload writes it item by item.
    ready : callable() -> bool
        False while the autopilot initialises: uploads are refused with NO_SPACE.
    running : callable() -> bool
        True while the mission runs (AUTO): MISSION_CLEAR_ALL is refused.
    log_prefix : str
        Prefixed to log lines (``sys 2``).
    request_int : bool
        Request items with MISSION_REQUEST_INT instead of ArduPlane's MISSION_REQUEST.
    max_items : int
    retry_s : float
        Simulated seconds before an unanswered request is repeated.
    retries : int
        Repeats before the upload is cancelled.
    """

    def __init__(
        self,
        *,
        stored: Callable[[], tuple[StoredItem, ...]],
        commit: Callable[[tuple[StoredItem, ...]], None],
        write: Callable[[tuple[StoredItem, ...]], None],
        ready: Callable[[], bool],
        running: Callable[[], bool] = lambda: False,
        log_prefix: str = "",
        request_int: bool = False,
        max_items: int = 700,
        retry_s: float = 1.5,
        retries: int = 5,
    ) -> None:
        self._stored = stored
        self._commit = commit
        self._write = write
        self._ready = ready
        self._running = running
        self._prefix = log_prefix
        self.request_int = request_int
        self.max_items = max_items
        self.retry_s = retry_s
        self.retries = retries
        self._upload: _Upload | None = None
        self._completed: _Completed | None = None
        self.rejected: list[str] = []
        self.handlers: dict[str, Callable[[MavMessage, Reply, float], None]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
        }

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # ------------------------------------------------------------------ helpers

    def _reject(self, text: str) -> None:
        _log.warning("%s: %s", self._prefix, text)
        self.rejected.append(text)

    @staticmethod
    def _text(reply: Reply, text: str, severity: int = _m.MAV_SEVERITY_INFO) -> None:
        reply(_m.MAVLink_statustext_message(severity, text.encode("ascii")))

    @staticmethod
    def _ack(reply: Reply, msg: MavMessage, result: int, mission_type: int = 0) -> None:
        reply(_m.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    def _request(self, up: _Upload, now_s: float) -> None:
        cls = _m.MAVLink_mission_request_int_message if self.request_int else _m.MAVLink_mission_request_message
        up.reply(cls(up.peer[0], up.peer[1], up.expected, 0))
        up.last_request_s = now_s

    # ------------------------------------------------------------------ upload

    def _on_count(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != _m.MAV_MISSION_TYPE_MISSION:
            self._reject(f"upload of mission_type {mission_type} refused: only missions are supported")
            self._ack(reply, msg, _m.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and self._upload.peer != peer:
            self._reject(f"upload from {peer[0]}/{peer[1]} denied: {self._upload.peer[0]}/{self._upload.peer[1]} is uploading")
            self._ack(reply, msg, _m.MAV_MISSION_DENIED)
            return
        max_items = self.max_items if self._ready() else 0  # no mission storage yet while initialising
        if msg.count > max_items:
            self._reject(f"upload of {msg.count} items refused: at most {max_items}"
                         + ("" if max_items else " while initialising"))
            self._text(reply, f"Only {max_items} items are supported", _m.MAV_SEVERITY_WARNING)
            self._ack(reply, msg, _m.MAV_MISSION_NO_SPACE)
            return
        if self._upload is not None:
            _log.info("%s: new MISSION_COUNT restarts the upload in progress", self._prefix)
        self._completed = None
        self._write(self._stored()[1 : msg.count])  # truncated to the new count (home included)
        if msg.count == 0:
            self._upload = None
            self._commit(())
            self._text(reply, "Flight plan received")
            self._ack(reply, msg, _m.MAV_MISSION_ACCEPTED)
            return
        up = _Upload(peer=peer, count=msg.count, reply=reply, retries_left=self.retries)
        self._upload = up
        self._request(up, now_s)

    def _on_item(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        if getattr(msg, "mission_type", 0) != _m.MAV_MISSION_TYPE_MISSION:
            self._ack(reply, msg, _m.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        up = self._upload
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.peer != peer:
            done = self._completed
            if done is not None and done.peer == peer and msg.seq == done.last_seq:
                self._ack(reply, msg, _m.MAV_MISSION_ACCEPTED)
            else:
                _log.debug("%s: %s seq %d outside an upload ignored", self._prefix, msg.get_type(), msg.seq)
            return
        up.reply = reply
        if msg.seq >= up.count:
            self._reject(f"item {msg.seq} beyond the count {up.count}")
            self._ack(reply, msg, _m.MAV_MISSION_INVALID_SEQUENCE)
            self._request(up, now_s)
            return
        if msg.seq < up.expected:
            _log.debug("%s: duplicate item %d ignored", self._prefix, msg.seq)
            return
        if msg.seq > up.expected:
            _log.info("%s: item %d out of order, requesting %d again", self._prefix, msg.seq, up.expected)
            self._request(up, now_s)
            return
        if msg.get_type() == "MISSION_ITEM" and not up.warned_legacy:
            up.warned_legacy = True
            self._text(reply, "got MISSION_ITEM; GCS should send MISSION_ITEM_INT", _m.MAV_SEVERITY_WARNING)
        if msg.seq > 0:
            item, result = item_from_message(msg)
            if item is None:
                self._upload = None
                self._reject(
                    f"upload aborted at item {msg.seq} (command {msg.command}): "
                    f"{_m.enums['MAV_MISSION_RESULT'][result].name}; {_written(msg.seq, up.count)}"
                )
                self._ack(reply, msg, result)
                return
            stored = list(self._stored()[1:])
            if msg.seq - 1 < len(stored):
                stored[msg.seq - 1] = item
            else:
                stored.append(item)
            self._write(tuple(stored))
        up.expected += 1
        up.retries_left = self.retries
        if up.expected < up.count:
            self._request(up, now_s)
            return
        self._upload = None
        self._completed = _Completed(peer=peer, last_seq=msg.seq, at_s=now_s)
        self._commit(self._stored()[1:])
        _log.info("%s: mission of %d items accepted", self._prefix, up.count)
        self._text(reply, "Flight plan received")
        self._ack(reply, msg, _m.MAV_MISSION_ACCEPTED)

    def update(self, now_s: float) -> None:
        """Repeat an unanswered request, or cancel a silent upload."""
        up = self._upload
        if up is None or now_s - up.last_request_s < self.retry_s:
            return
        if up.retries_left <= 0:
            self._upload = None
            self._reject(f"upload timed out waiting for item {up.expected} of {up.count}; {_written(up.expected, up.count)}")
            self._text(up.reply, "Mission upload timeout", _m.MAV_SEVERITY_WARNING)
            up.reply(_m.MAVLink_mission_ack_message(up.peer[0], up.peer[1], _m.MAV_MISSION_OPERATION_CANCELLED, 0))
            return
        up.retries_left -= 1
        self._request(up, now_s)

    # ------------------------------------------------------------------ download, clear, ack

    def _on_request_list(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != _m.MAV_MISSION_TYPE_MISSION:
            self._ack(reply, msg, _m.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._upload is not None:  # someone is uploading: no downloads until it ends
            self._ack(reply, msg, _m.MAV_MISSION_DENIED)
            return
        reply(_m.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), len(self._stored()), 0))

    def _on_request(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != _m.MAV_MISSION_TYPE_MISSION:
            self._ack(reply, msg, _m.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._upload is not None and msg.get_type() == "MISSION_REQUEST_INT":  # the legacy request is not checked
            self._ack(reply, msg, _m.MAV_MISSION_DENIED)
            return
        items = self._stored()
        if not 0 <= msg.seq < len(items):
            self._ack(reply, msg, _m.MAV_MISSION_INVALID_SEQUENCE)
            return
        reply(
            item_to_message(
                items[msg.seq],
                msg.seq,
                as_int=msg.get_type() == "MISSION_REQUEST_INT",
                target_system=msg.get_srcSystem(),
                target_component=msg.get_srcComponent(),
            )
        )

    def _on_ack(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        # the client's ACK ends a download; an upload goes on until it completes or times out, as on ArduPilot
        if self._upload is not None:
            _log.info("%s: MISSION_ACK %d from %d/%d during an upload ignored", self._prefix, msg.type,
                      msg.get_srcSystem(), msg.get_srcComponent())

    def _on_clear_all(self, msg: MavMessage, reply: Reply, now_s: float) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type not in (_m.MAV_MISSION_TYPE_MISSION, _m.MAV_MISSION_TYPE_ALL):
            self._ack(reply, msg, _m.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._upload is not None or self._running():
            self._reject("MISSION_CLEAR_ALL refused: " + ("an upload is in progress" if self._upload else "the mission is running (AUTO)"))
            self._ack(reply, msg, _m.MAV_MISSION_ERROR, mission_type)
            return
        self._commit(())
        self._ack(reply, msg, _m.MAV_MISSION_ACCEPTED, mission_type)
