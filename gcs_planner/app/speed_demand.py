"""Phase keeping's airspeed demands: sent, in force, lapsed, sent again.

The daemon sends each aircraft on a shared circle its airspeed as
``MAV_CMD_DO_CHANGE_SPEED`` (speed type 0, airspeed; throttle -1).  What the
autopilots do with it (README "Phase keeping", with the source files):

* ArduPlane 4.8 accepts it only in AUTO and GUIDED and only between
  ``AIRSPEED_MIN`` and ``AIRSPEED_MAX`` (else MAV_RESULT_FAILED), and forgets
  it on every mode change, on disarming and on a reboot; a mission upload
  keeps it.
* PX4 1.16 accepts any; its navigator forgets it whenever it enters a mode
  (Mission, Hold, ...), and its position controller flies the old value until
  the navigator publishes the next setpoint (a new mission item, an upload);
  a mission upload without a mode change keeps it; a reboot forgets it.

So a demand is *in force* from its ACCEPTED acknowledgement until the
aircraft's mode changes (the HEARTBEAT's custom_mode, counted by
:class:`~gcs_planner.mavlink.vehicle.VehicleState` as ``mode_changes``), it
reboots, or its link is lost and recovered (the mode may have changed
unseen); then it has *lapsed* and :meth:`SpeedDemands.due` asks for it again.
A refused or unanswered demand is asked for again after ``retry_s``.

Pure state (no I/O, no clock): the caller passes the time and the mode-change
count and does the sending and the logging.
"""

from __future__ import annotations

__all__ = ["RETRY_S", "SpeedDemand", "SpeedDemands"]

from dataclasses import dataclass, replace

from ..planning.phasing import SPEED_STEP_M_S

RETRY_S = 10.0
"""A refused or unanswered demand is sent again after this (daemon clock, s)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SpeedDemand:
    """One demand sent to one aircraft.

    Attributes
    ----------
    speed_m_s : float
        The airspeed demanded, m/s.
    mode_changes : int
        The aircraft's mode-change count when it was sent: a different count
        later means the autopilot has dropped it.
    sent_s : float
        When it was sent (daemon clock, s).
    accepted : bool or None
        None while its acknowledgement is awaited.
    """

    speed_m_s: float
    mode_changes: int
    sent_s: float
    accepted: bool | None = None


class SpeedDemands:
    """The latest demand per aircraft (module docstring).

    Parameters
    ----------
    step_m_s : float
        A demand in force is replaced only by one that differs by at least this.
    retry_s : float
        Wait after a refusal or a timeout before sending again.
    """

    def __init__(self, *, step_m_s: float = SPEED_STEP_M_S, retry_s: float = RETRY_S) -> None:
        self.step_m_s = step_m_s
        self.retry_s = retry_s
        self.demands: dict[int, SpeedDemand] = {}  # sysid -> the latest demand sent
        self.refusals: dict[int, str] = {}  # sysid -> why its latest demand was not accepted

    def in_force(self) -> dict[int, float]:
        """Airspeed demands the autopilots accepted and still hold, by sysid (m/s)."""
        return {s: d.speed_m_s for s, d in self.demands.items() if d.accepted}

    def due(self, sysid: int, speed_m_s: float, *, mode_changes: int, now_s: float) -> bool:
        """Whether ``speed_m_s`` is to be sent to ``sysid`` now.

        Yes when it has no demand (or one that lapsed), when its demand in
        force differs by ``step_m_s`` or more, or when its last one was refused
        or unanswered ``retry_s`` ago; never while an answer is awaited.
        """
        d = self.demands.get(sysid)
        if d is None:
            return True
        if d.accepted is None:
            return False
        if not d.accepted:
            return now_s - d.sent_s >= self.retry_s or abs(d.speed_m_s - speed_m_s) >= self.step_m_s
        return d.mode_changes != mode_changes or abs(d.speed_m_s - speed_m_s) >= self.step_m_s

    def sent(self, sysid: int, speed_m_s: float, *, mode_changes: int, now_s: float) -> None:
        """Record a demand just sent (awaiting its answer)."""
        self.demands[sysid] = SpeedDemand(speed_m_s=speed_m_s, mode_changes=mode_changes, sent_s=now_s)

    def answered(self, sysid: int, *, ok: bool, reason: str = "") -> bool:
        """Record the answer to ``sysid``'s demand; True when it is news (a first refusal, or accepted after one).

        A refusal keeps ``sent_s``, so that :meth:`due` waits ``retry_s`` from the send.
        """
        d = self.demands.get(sysid)
        if d is None or d.accepted is not None:
            return False
        self.demands[sysid] = replace(d, accepted=ok)
        if ok:
            return self.refusals.pop(sysid, None) is not None
        news = self.refusals.get(sysid) != reason
        self.refusals[sysid] = reason
        return news

    def lapsed(self, sysid: int, *, mode_changes: int) -> SpeedDemand | None:
        """The demand in force that ``sysid``'s autopilot dropped on a mode change (removed), or None."""
        d = self.demands.get(sysid)
        if d is None or not d.accepted or d.mode_changes == mode_changes:
            return None
        del self.demands[sysid]
        return d

    def forget(self, sysid: int) -> SpeedDemand | None:
        """Drop ``sysid``'s demand (rebooted, or its link recovered): the next :meth:`due` sends again."""
        self.refusals.pop(sysid, None)
        return self.demands.pop(sysid, None)
