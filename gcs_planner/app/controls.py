"""Operator controls: requests made on another thread (the web page), carried out on the daemon's loop.

The web server runs in its own thread; the daemon's state is only ever read
and changed on the daemon's I/O loop.  A request is therefore parsed and
checked where it arrives (:meth:`ControlRequest.from_json`: a bad one is
answered at once with the field and the problem), queued
(:meth:`ControlQueue.submit`, which returns a
:class:`concurrent.futures.Future`), and carried out by the loop at the
start of its next pass (:meth:`ControlQueue.drain`), whose answer (a line of
text, or a :class:`~gcs_planner.errors.ControlError`) completes the future.

The actions (README, "Operator overrides"):

``pause`` / ``resume``
    Stop and restart planning: no plan is made and nothing uploaded while
    paused (uploads already under way finish); the aircraft fly what they have.
``set_aside`` / ``release`` (``sysid``)
    Take an aircraft out of planning (no uploads to it, the others re-planned
    without it) and give it back.
``exclude_track`` / ``include_track`` (``track_id``)
    Leave a track out of planning, and take it back in.
"""

from __future__ import annotations

__all__ = ["ACTIONS", "ControlQueue", "ControlRequest"]

import queue
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from ..errors import ControlError

ACTIONS: tuple[str, ...] = ("pause", "resume", "set_aside", "release", "exclude_track", "include_track")
"""Every control action, in the order the page shows them."""

_NEEDS: dict[str, str | None] = {"pause": None, "resume": None, "set_aside": "sysid", "release": "sysid",
                                 "exclude_track": "track_id", "include_track": "track_id"}


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlRequest:
    """One operator action.

    Attributes
    ----------
    action : str
        One of :data:`ACTIONS`.
    sysid : int or None
        The aircraft (``set_aside``, ``release``).
    track_id : int or None
        The track (``exclude_track``, ``include_track``).
    source : str
        Who asked, for the log: ``web 127.0.0.1:51234``.
    """

    action: str
    sysid: int | None = None
    track_id: int | None = None
    source: str = ""

    @staticmethod
    def from_json(doc: Any, *, source: str = "") -> ControlRequest:
        """A request from a JSON object ``{"action": ..., "sysid": ..., "track_id": ...}``.

        Raises
        ------
        ControlError
            Not an object, an unknown action, or a missing or non-integer ``sysid`` / ``track_id``
            (the message names the field and the problem).
        """
        if not isinstance(doc, Mapping):
            raise ControlError(f"a control request is a JSON object with an 'action', not {type(doc).__name__}")
        action = doc.get("action")
        if action not in _NEEDS:
            raise ControlError(f"action: {action!r} is not one of {', '.join(ACTIONS)}")
        unknown = sorted(set(doc) - {"action", "sysid", "track_id"})
        if unknown:
            raise ControlError(f"{unknown[0]}: not a field of a control request (action, sysid, track_id)")
        need = _NEEDS[action]
        values: dict[str, int | None] = {"sysid": None, "track_id": None}
        for name in ("sysid", "track_id"):
            value = doc.get(name)
            if value is None:
                if name == need:
                    raise ControlError(f"{name}: {action} needs one")
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ControlError(f"{name}: {value!r} is not a whole number >= 0")
            if name == "sysid" and not 1 <= value <= 255:
                raise ControlError(f"sysid: {value} is not a MAVLink system id (1-255)")
            values[name] = value
        return ControlRequest(action=action, sysid=values["sysid"], track_id=values["track_id"], source=source)

    def describe(self) -> str:
        """``set_aside sys 2``, ``exclude_track track 41``, ``pause``."""
        if self.sysid is not None:
            return f"{self.action} sys {self.sysid}"
        if self.track_id is not None:
            return f"{self.action} track {self.track_id}"
        return self.action


class ControlQueue:
    """Requests from any thread, carried out on the loop's (module docstring)."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[tuple[ControlRequest, Future[str]]] = queue.SimpleQueue()

    def submit(self, request: ControlRequest) -> Future[str]:
        """Queue ``request`` (any thread); the future gets the loop's answer or its :class:`ControlError`."""
        future: Future[str] = Future()
        self._queue.put((request, future))
        return future

    def drain(self, handle: Callable[[ControlRequest], str]) -> int:
        """Carry out every queued request with ``handle`` (on the loop); returns how many there were.

        ``handle`` answers with a line of text or raises :class:`ControlError`; any other
        exception is passed to the requester too, and the loop goes on.
        """
        n = 0
        while not self._queue.empty():  # on every pass of the loop: nearly always empty
            try:
                request, future = self._queue.get_nowait()
            except queue.Empty:
                break
            n += 1
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(handle(request))
            except Exception as exc:  # noqa: BLE001 - handed to the requester, who reports it; the loop goes on
                future.set_exception(exc)
        return n
