"""Putting a planned mission on one aircraft: upload, verify, set current, AUTO.

A :class:`MissionJob` chains the protocol machines the way a careful ground
station does, as one clock-driven state machine:

1. upload (:class:`~.mission_protocol.UploadMachine`); a refused or timed-out
   upload is retried with backoff (ArduPlane answers MISSION_COUNT with
   MAV_MISSION_NO_SPACE right after boot, and accepts the same upload seconds
   later);
2. verify by download (ArduPilot's uploads are not atomic): compare with
   :func:`~.mission_protocol.same_mission`, upload again on a mismatch;
3. MISSION_SET_CURRENT to the first transition item, or with ``pick_first``
   to the item it picks from the aircraft's latest position at each send
   (the daemon passes :func:`~gcs_planner.planning.missions.first_item_ahead`,
   so that waypoints the aircraft flew past during the upload are not flown
   back to), confirmed by MISSION_CURRENT of that item or MISSION_ITEM_REACHED
   of it or a later one (falling back to MAV_CMD_DO_SET_MISSION_CURRENT);
4. AUTO (ArduPlane custom mode 10; PX4 AUTO.MISSION), unless already in it;
5. with ``arm``: arm (an ArduPlane in AUTO then takes off with the mission's
   NAV_TAKEOFF).  Nothing here ever disarms.
"""

from __future__ import annotations

__all__ = ["JobResult", "MissionJob"]

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .link import MavMessage, mavlink2
from .mission_protocol import DownloadMachine, MissionItemLike, RetryPolicy, RttEstimator, UploadMachine, same_mission
from .vehicle import CommandMachine, set_mode_command

M = mavlink2
_log = logging.getLogger(__name__)
_SET_CURRENT_RESEND_S = 0.3


@dataclass(frozen=True, slots=True, kw_only=True)
class JobResult:
    """How a mission job ended.

    Attributes
    ----------
    ok : bool
        The mission is on the aircraft (verified when asked) and it flies it.
    reason : str
    upload_attempts : int
    upload_s : float
        Time of the successful upload (protocol clock), 0 when none.
    verified : bool
    notes : tuple of str
        Non-fatal problems (a refused SET_CURRENT or mode change, ...).
    first_seq : int
        The item made current (the last one sent), -1 when none was.
    """

    ok: bool
    reason: str
    upload_attempts: int
    upload_s: float
    verified: bool
    notes: tuple[str, ...] = ()
    first_seq: int = -1


@dataclass(slots=True)
class _Progress:
    attempts: int = 0
    upload_s: float = 0.0
    verified: bool = False
    notes: list[str] = field(default_factory=list)


class MissionJob:
    """Upload, verify, set current and switch to AUTO (module docstring).

    Parameters
    ----------
    items : sequence of MissionItemLike
        The mission, item 0 already filled with home for ArduPilot.
    target_system, target_component, own_system : int
    flavour : ``ardupilot`` or ``px4``
    first_seq : int
        The item to make current (the first transition item).
    pick_first : callable() -> int, optional
        Called at every MISSION_SET_CURRENT (re)send: the item to make current
        now (replaces ``first_seq``).
    mode_now : str
        The aircraft's mode when the job starts (AUTO is not re-sent).
    verify : bool
        Download and compare after the upload.
    arm : bool
        Arm after switching to AUTO (``--takeoff`` on the ground).
    policy : RetryPolicy
        Per-message timeout and retries of every transfer.
    rtt : RttEstimator, optional
        The aircraft's round-trip estimate, shared by every transfer and
        command of the job (and, from the fleet, with its other machines).
    max_uploads : int
        Upload attempts (refusals, timeouts and failed verifications count).
    backoff_s : sequence of float
        Wait before the 2nd, 3rd, ... attempt.
    tag : any
        The caller's label for what the job uploads (returned untouched).
    """

    def __init__(
        self,
        items: Sequence[MissionItemLike],
        *,
        target_system: int,
        target_component: int = 1,
        own_system: int = 255,
        flavour: str = "ardupilot",
        first_seq: int = 1,
        mode_now: str = "",
        verify: bool = True,
        arm: bool = False,
        policy: RetryPolicy = RetryPolicy(),
        max_uploads: int = 4,
        backoff_s: Sequence[float] = (2.0, 4.0, 8.0),
        tag: Any = None,
        rtt: RttEstimator | None = None,
        pick_first: Callable[[], int] | None = None,
    ) -> None:
        self.rtt = rtt if rtt is not None else RttEstimator()
        self.items = list(items)
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.flavour = flavour
        self.first_seq = first_seq
        self.pick_first = pick_first
        self._sent_current = False
        self.mode_now = mode_now
        self.verify = verify
        self.arm = arm
        self.policy = policy
        self.max_uploads = max_uploads
        self.backoff_s = tuple(backoff_s)
        self.result: JobResult | None = None
        self.tag = tag  # the caller's label for what this job puts on the aircraft
        self.reported = False  # set by the caller once it has acted on the result
        self.phase = "idle"
        self._machine: UploadMachine | DownloadMachine | CommandMachine | None = None
        self._p = _Progress()
        self._wait_until = 0.0
        self._deadline = 0.0
        self._set_current_tries = 0
        self._abandoned = False

    # ------------------------------------------------------------------ driver interface

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def next_deadline_s(self) -> float:
        if self._machine is not None:
            return self._machine.next_deadline_s
        return self._wait_until if self.phase == "backoff" else self._deadline

    def start(self, now_s: float) -> list[MavMessage]:
        return self._upload(now_s)

    def abandon(self, now_s: float) -> None:
        """Stop at the next safe point: an upload in progress is finished first."""
        self._abandoned = True
        if self.phase in ("backoff", "idle"):
            self._end(ok=False, reason="abandoned")

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if self.done:
            return []
        if self.phase == "set_current" and msg.get_srcSystem() == self.target_system:
            kind = msg.get_type()
            # confirmed by the item reported current, or by the item (or a later one) reported reached:
            # an item reached within the tick it was made current is never reported current
            if (kind == "MISSION_CURRENT" and int(msg.seq) == self.first_seq) or (
                kind == "MISSION_ITEM_REACHED" and int(msg.seq) >= self.first_seq
            ):
                return self._mode(now_s)
            if kind in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
                return []
        if self._machine is None:
            return []
        out = self._machine.on_message(msg, now_s)
        return out + self._advance(now_s)

    def on_tick(self, now_s: float) -> list[MavMessage]:
        if self.done:
            return []
        if self.phase == "backoff":
            return self._upload(now_s) if now_s >= self._wait_until else []
        if self.phase == "set_current" and self._machine is None and now_s >= self._deadline:
            return self._set_current(now_s)
        if self._machine is None:
            return []
        return self._machine.on_tick(now_s) + self._advance(now_s)

    # ------------------------------------------------------------------ phases

    def _upload(self, now_s: float) -> list[MavMessage]:
        self._p.attempts += 1
        self.phase = "upload"
        self._machine = UploadMachine(
            self.items,
            target_system=self.target_system,
            target_component=self.target_component,
            own_system=self.own_system,
            policy=self.policy,
            rtt=self.rtt,
        )
        return self._machine.start(now_s)

    def _retry_or_fail(self, now_s: float, why: str) -> list[MavMessage]:
        self._machine = None
        if self._abandoned or self._p.attempts >= self.max_uploads:
            self._end(ok=False, reason=f"{why} (after {self._p.attempts} upload attempt(s))")
            return []
        wait = self.backoff_s[min(self._p.attempts - 1, len(self.backoff_s) - 1)] if self.backoff_s else 0.0
        _log.info("sys %d: %s; retrying the upload in %.0f s", self.target_system, why, wait)
        self.phase = "backoff"
        self._wait_until = now_s + wait
        return []

    def _advance(self, now_s: float) -> list[MavMessage]:
        m = self._machine
        if m is None or not m.done:
            return []
        res = m.result
        assert res is not None
        if self.phase == "upload":
            if not res.ok:
                return self._retry_or_fail(now_s, f"upload {res.reason}")
            self._p.upload_s = res.duration_s
            if self._abandoned:
                self._end(ok=False, reason="abandoned after a complete upload")
                return []
            if not self.verify:
                return self._set_current(now_s)
            self.phase = "verify"
            self._machine = DownloadMachine(
                target_system=self.target_system,
                target_component=self.target_component,
                own_system=self.own_system,
                policy=self.policy,
                rtt=self.rtt,
            )
            return self._machine.start(now_s)
        if self.phase == "verify":
            if not res.ok:
                self._p.notes.append(f"verification download {res.reason}")
                return self._set_current(now_s)  # the upload itself was acknowledged
            if not same_mission(self.items, res.items, skip_home=self.flavour == "ardupilot"):
                return self._retry_or_fail(now_s, "the downloaded mission differs from the planned one")
            self._p.verified = True
            return self._set_current(now_s)
        if self.phase == "set_current_cmd":
            if not res.ok:
                self._p.notes.append(f"set current item refused: {res.reason}")
            return self._mode(now_s)
        if self.phase == "mode":
            if not res.ok:
                self._p.notes.append(f"mode change to AUTO refused: {res.reason}")
                self._end(ok=False, reason=f"mode change to AUTO refused: {res.reason}")
                return []
            return self._arm(now_s)
        if self.phase == "arm":
            if not res.ok:
                self._end(ok=False, reason=f"arming refused: {res.reason}")
                return []
            self._end(ok=True, reason="armed and flying the mission")
            return []
        return []

    def _set_current(self, now_s: float) -> list[MavMessage]:
        self._machine = None
        self.phase = "set_current"
        self._set_current_tries += 1
        if self.pick_first is not None:
            self.first_seq = int(self.pick_first())
        self._sent_current = True
        if self._set_current_tries > self.policy.retries:
            # the message went unanswered: try the command form once
            self.phase = "set_current_cmd"
            self._machine = CommandMachine(
                M.MAV_CMD_DO_SET_MISSION_CURRENT,
                (float(self.first_seq), 0, 0, 0, 0, 0, 0),
                target_system=self.target_system,
                target_component=self.target_component,
                own_system=self.own_system,
                rtt=self.rtt,
            )
            return self._machine.start(now_s)
        # idempotent and confirmed by the next MISSION_CURRENT: resend sooner than a transfer would
        self._deadline = now_s + min(self.policy.timeout_s, _SET_CURRENT_RESEND_S)
        return [M.MAVLink_mission_set_current_message(self.target_system, self.target_component, self.first_seq)]

    def _mode(self, now_s: float) -> list[MavMessage]:
        self._machine = None
        if self.mode_now in ("AUTO", "AUTO.MISSION"):
            return self._arm(now_s)
        self.phase = "mode"
        command, params = set_mode_command(self.flavour, "AUTO.MISSION" if self.flavour == "px4" else "AUTO")
        self._machine = CommandMachine(
            command, params, target_system=self.target_system, target_component=self.target_component, own_system=self.own_system,
            rtt=self.rtt,
        )
        return self._machine.start(now_s)

    def _arm(self, now_s: float) -> list[MavMessage]:
        self._machine = None
        if not self.arm:
            self._end(ok=True, reason="flying the mission")
            return []
        self.phase = "arm"
        self._machine = CommandMachine(
            M.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0, 0, 0, 0, 0, 0, 0),
            target_system=self.target_system,
            target_component=self.target_component,
            own_system=self.own_system,
            rtt=self.rtt,
        )
        return self._machine.start(now_s)

    def _end(self, *, ok: bool, reason: str) -> None:
        self.phase = "done"
        self._machine = None
        self.result = JobResult(
            ok=ok,
            reason=reason,
            upload_attempts=self._p.attempts,
            upload_s=self._p.upload_s,
            verified=self._p.verified,
            notes=tuple(self._p.notes),
            first_seq=self.first_seq if self._sent_current else -1,
        )
