"""Operator overrides: noticing that someone else flies an aircraft, and when they give it back.

The planner flies each aircraft in one mode (ArduPlane ``AUTO``, PX4
``AUTO.MISSION``) on a mission of its own.  Someone else takes an aircraft
over when, while it flies the planner's mission in that mode and no transfer
of ours is under way:

- its mode changes (an RC pilot's switch, another ground station's mode
  command: seen in the next HEARTBEAT, within about a second);
- its mission changes: another ground station on the forward link starts a
  mission upload or clears it (``MISSION_COUNT``, ``MISSION_CLEAR_ALL``, seen
  as it passes: :mod:`gcs_planner.mavlink.forward`), or ``MISSION_CURRENT``
  reports another item count or another ``mission_id`` than the one it
  reported while flying ours (twice running: a ground station on a link of its
  own, not through us).

The aircraft is then set aside (:meth:`Daemon.set_aside_vehicle
<gcs_planner.app.daemon.Daemon.set_aside_vehicle>`): no uploads, the others
re-planned.  It is taken back when the operator gives it back: once it is
back in the planner's mode its mission is read (a download) and, when the
mission record holds it as the planner's, released; flying another mission
in that mode it stays set aside (told once), until a release on the web page.
An aircraft set aside from the page is released only from the page.

This module decides; the daemon observes and acts.  :class:`OverrideWatch`
is a state machine of plain values (no clock, no I/O), so that its tests need
no aircraft.
"""

from __future__ import annotations

__all__ = ["PLANNER_MODES", "OverrideWatch", "Seen", "Verdict", "mission_command"]

from dataclasses import dataclass

PLANNER_MODES: frozenset[str] = frozenset({"AUTO", "AUTO.MISSION"})
"""The modes the planner flies its missions in (ArduPlane, PX4)."""

_MISSION_WRITES = ("MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_WRITE_PARTIAL_LIST")
_MISMATCHES = 2  # MISSION_CURRENT reports in a row with another count or id before the mission counts as changed
_CHECK_AFTER_COMMAND_S = 5.0  # a mission written from the forward link is read only this long after (its upload done)


def mission_command(detail: str) -> bool:
    """Whether an ``operator_command`` event's ``detail`` (``"MISSION_COUNT from udp:..."``) writes the mission."""
    return detail.split(" ", 1)[0] in _MISSION_WRITES


@dataclass(frozen=True, slots=True, kw_only=True)
class Seen:
    """What the daemon sees of one aircraft at one pass.

    Attributes
    ----------
    mode : str
        Its mode name (``AUTO``, ``LOITER``, ``AUTO.MISSION``, ...).
    armed : bool
    ours : bool
        It holds a mission of the planner's (a verified upload, or adopted from the mission record).
    busy : bool
        A transfer or a mode change of ours is under way (the planner changes mode and mission itself).
    mission_total, mission_id : int
        ``MISSION_CURRENT``'s ``total`` and ``mission_id`` (0: not reported).
    mission_reports : int
        ``MISSION_CURRENT`` messages so far: a new one is judged once.
    """

    mode: str
    armed: bool
    ours: bool
    busy: bool
    mission_total: int = 0
    mission_id: int = 0
    mission_reports: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class Verdict:
    """What the daemon is to do about one aircraft.

    ``kind``: ``set_aside`` (someone else flies it), ``check`` (read its mission: is it back on ours?),
    ``release`` (it is), ``foreign`` (it flies another mission in the planner's mode: stays set aside).
    ``why``: the reason, for the log line.
    """

    kind: str
    why: str


@dataclass(slots=True)
class _State:
    flying_ours: bool = False  # seen on the planner's mission in the planner's mode, nothing of ours under way
    total: int | None = None  # MISSION_CURRENT's total and mission_id while it flew ours
    mission_id: int | None = None
    reports: int = 0  # the last MISSION_CURRENT judged
    mismatches: int = 0
    aside: str | None = None  # None, "operator" (noticed here) or "control" (the web page)
    away: bool = False  # set aside by an operator and not seen back since: a return is checked
    checking: bool = False  # a download was asked for
    check_at_s: float = -1.0  # no check before this (a mission written from the forward link: its upload first)


class OverrideWatch:
    """Per aircraft: planned, set aside by an operator, or set aside from the page (module docstring)."""

    def __init__(self) -> None:
        self._states: dict[int, _State] = {}

    def _st(self, sysid: int) -> _State:
        return self._states.setdefault(sysid, _State())

    def observe(self, sysid: int, seen: Seen, now_s: float) -> Verdict | None:
        """Judge one pass's view of an aircraft; a verdict when something is to be done."""
        st = self._st(sysid)
        if st.aside == "operator":
            if seen.mode not in PLANNER_MODES or not seen.armed:
                st.away = True
                return None
            if st.away and not st.checking and not seen.busy and now_s >= st.check_at_s:
                st.away = False
                st.checking = True
                return Verdict(kind="check", why=f"back in {seen.mode}: reading its mission to see whether it is the planner's")
            return None
        if st.aside is not None:
            return None
        if seen.busy or not seen.armed or not seen.ours:
            st.flying_ours = False  # our own upload or mode change, on the ground, or no mission of ours yet
            st.total = st.mission_id = None
            st.mismatches = 0
            return None
        if seen.mode not in PLANNER_MODES:
            if not st.flying_ours:
                return None  # never flown ours in our mode yet: the planner's upload puts it there
            return self._aside(st, f"mode changed to {seen.mode} by someone else (an RC pilot or another ground station)")
        if not st.flying_ours:
            st.flying_ours = True
            st.total = st.mission_id = None
            st.reports = seen.mission_reports
            return None
        if seen.mission_reports == st.reports:
            return None
        st.reports = seen.mission_reports
        if st.total is None:
            st.total, st.mission_id = seen.mission_total, seen.mission_id
            return None
        count_changed = seen.mission_total != 0 and st.total != 0 and seen.mission_total != st.total
        id_changed = seen.mission_id != 0 and st.mission_id not in (None, 0) and seen.mission_id != st.mission_id
        st.mismatches = st.mismatches + 1 if count_changed or id_changed else 0
        if st.mismatches < _MISMATCHES:
            return None
        what = (f"{seen.mission_total} items, the planner's had {st.total}" if count_changed
                else f"mission id {seen.mission_id}, the planner's was {st.mission_id}")
        return self._aside(st, f"its mission changed ({what}) by someone else")

    def operator_command(self, sysid: int, detail: str, now_s: float) -> Verdict | None:
        """A message from another ground station on the forward link that writes this aircraft's mission."""
        st = self._st(sysid)
        if not mission_command(detail):
            return None  # a mode command shows in the next HEARTBEAT
        if st.aside is not None:
            st.away = True  # a new mission: judge it again when it is back in the planner's mode
            st.check_at_s = now_s + _CHECK_AFTER_COMMAND_S
            return None
        verdict = self._aside(st, f"its mission is being written by another ground station ({detail})")
        st.check_at_s = now_s + _CHECK_AFTER_COMMAND_S
        return verdict

    def downloaded(self, sysid: int, *, ours: bool) -> Verdict | None:
        """The mission read after a ``check``: the planner's (release) or not (stays set aside)."""
        st = self._st(sysid)
        if st.aside != "operator" or not st.checking:
            return None
        st.checking = False
        if ours:
            return Verdict(kind="release", why="back in the planner's mode on the planner's mission")
        return Verdict(kind="foreign", why="flies another mission in the planner's mode: still set aside, until it is "
                                           "released on the web page (--web-control), which lets the planner replace it")

    def download_failed(self, sysid: int) -> None:
        """The ``check`` download failed: asked for again at the next pass."""
        st = self._st(sysid)
        if st.checking:
            st.checking = False
            st.away = True

    def set_aside(self, sysid: int, by: str) -> None:
        """Record that ``sysid`` is set aside: ``"operator"`` (noticed here) or ``"control"`` (the page)."""
        st = self._st(sysid)
        st.aside, st.away, st.checking = by, by == "operator", False

    def release(self, sysid: int) -> None:
        """The aircraft is planned for again: judged afresh once it flies the planner's mission."""
        self._states[sysid] = _State()

    def aside_by(self, sysid: int) -> str | None:
        """``"operator"``, ``"control"`` or None."""
        st = self._states.get(sysid)
        return None if st is None else st.aside

    @staticmethod
    def _aside(st: _State, why: str) -> Verdict:
        st.aside, st.away, st.checking, st.flying_ours = "operator", True, False, False
        return Verdict(kind="set_aside", why=why)
