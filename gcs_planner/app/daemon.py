"""The ground-station daemon: discover aircraft, ingest tracks, re-plan, upload.

One I/O loop, and plans off it.  Each :meth:`Daemon.step` reads every MAVLink
link and the track feed (bounded, never blocking), advances every protocol
machine, and when a plan is due hands it to the :mod:`plan runner <.plan_runner>`,
which builds it with the same :func:`~gcs_planner.planning.pipeline.build_plan`
as ``gcs-planner plan`` in a worker thread while the loop goes on
(heartbeats, telemetry, upload retries, the live status).  The step that
finds the plan done applies it: it starts a
:class:`~gcs_planner.mavlink.mission_job.MissionJob` for every aircraft whose
mission changed, and logs the plan and its warnings.

One plan at a time: a plan falling due while one is computed waits for it,
and takes its inputs (tracks, aircraft, the previous plan) when it starts, so
the newest tracks win; several falling due meanwhile make one plan.  An
aircraft that stopped being ready while its plan was computed (lost,
rebooted and reading its mission, its position stale, left alone) is not
uploaded to ("sys N: no longer ready since plan M began ...", event
``plan_stale``); the event that made it so asks for the next plan, which
leaves it out.  A planning error is logged and the daemon goes on.  At
shutdown a plan still being computed is abandoned (nothing is uploaded from
it).

A plan is due every ``planner.regroup_period_s`` and on events: a vehicle
joins, is lost, recovers or reboots, or the number of tracks changes by more
than ``daemon.replan_track_change`` (as a fraction) since the last plan.  A
mission counts as changed when the aircraft's loiter circle moves by more than
``daemon.circle_tolerance_m`` or changes radius or direction, or when the
aircraft has no verified mission of ours: an aircraft already loitering where
the new plan wants it is left alone.

A mission found on an aircraft (downloaded on discovery, recovery and reboot)
is adopted, and counts as uploaded, only when the
:class:`~gcs_planner.app.mission_record.MissionRecord` of what this ground
station uploaded holds it, item by item; any other mission is the operator's:
replaced by the plan (logged as its own WARNING line, "sys N: replacing the
operator's mission of M items"), or with ``take_over`` off left alone, that
aircraft not planned for (logged once).

Every plan warning is logged as its own WARNING line when it first appears
(keyed by :func:`warning_key`, so that changing measurements do not make it
new), not again while it persists, at INFO when it clears, and again when it
returns; :meth:`Daemon.current_warnings` gives them to the live status.

Two clocks: ``clock`` schedules plans and ages tracks (simulated time in
``demo``; ``--clock feed`` or ``--speedup`` against a simulator:
:mod:`gcs_planner.runtime`), ``protocol_clock`` times MAVLink retries (always
wall time, as the links are real sockets).
"""

from __future__ import annotations

__all__ = ["Daemon", "DaemonOptions", "VehicleStatus", "separation_text", "warning_key"]

import logging
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .controls import ControlQueue, ControlRequest
from .mission_record import MissionRecord
from .overrides import PLANNER_MODES, OverrideWatch, Seen, Verdict
from .plan_runner import PlanJob, PlanOutcome, PlanRunner, ThreadPlanRunner
from .separation_watch import SeparationWatch, WatchEvent
from .speed_demand import DEFAULT_SPEED, SpeedDemands
from ..errors import ControlError
from ..mavlink.fleet import Fleet, FleetEvent, VehicleRecord
from ..mavlink.gimbal import CameraControl
from ..geo import enu_to_geodetic, geodetic_to_enu
from ..mav_enums import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_INT
from ..mavlink.mission_job import MissionJob
from ..mavlink.mission_protocol import DownloadMachine, RetryPolicy
from ..mavlink.vehicle import CommandMachine, Telemetry
from ..model import Airframe, Plan, VehicleState
from ..scenario import Scenario
from ..planning.camera import ground_aim, point_cameras
from ..planning.geofence import check_mission
from ..planning.gimbal import pitch_yaw_from_vectors
from ..planning.missions import MissionItem, first_item_ahead, loiter_changed, loiter_key
from ..planning.phasing import plan_speeds
from ..planning.separation import PredictedLoss, predict_conflicts
from ..planning.wind import vehicle_wind
from ..planning.radius import RadiusLoop, commanded_radius_m, lap_radius, next_gain, swept_rad
from ..planning.pipeline import PlanningContext, build_plan
from ..text import group_label, num
from ..tracks.feed import TrackIngest, TrackSource
from ..tracks.tracker import MultiTargetTracker

_log = logging.getLogger("gcs_planner.app.daemon")

_PHASE_PERIOD_S = 1.0  # phase keeping runs once a second (daemon clock)
_SEPARATION_PERIOD_S = 1.0  # the live separation watch runs once a second (daemon clock)
_SEPARATION_REPLAN_S = 10.0  # at most one separation re-plan per pair in this time (or the regroup period, if shorter)
_INITIAL_LOSS_MARGIN_S = 10.0  # the plan's expected initial loss of a pair, plus this, is not warned about
_FIRST_PLAN_WAIT_S = 30.0  # the separation watch waits for the first plan at most this long after the first attempt
_FEED_CHUNK_LINES = 50  # track feed lines are taken in chunks of this many ...
_FEED_BUDGET_S = 0.02  # ... until a pass has spent this long on them (wall time), the rest in the next passes ...
_FEED_BACKLOG_MAX = 50_000  # ... unless more than this many wait (ten 5,000-target scans): then all of them
_OVERRIDE_PERIOD_S = 0.2  # each aircraft's mode and mission are judged for an operator's override this often (protocol clock)
_CAMERA_MIN_WALL_S = 0.1  # pointing commands: camera.gimbal.command_rate_hz on the daemon clock, at most 10 a wall second

# a number, and the word before it when that word makes the number an identity (vehicle 3, group 2, sys 1)
_NUMBER = re.compile(r"(\b(?:vehicles?|groups?|sys|sysid|and)\s+)?([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)")
_NUMBER_LIST = re.compile(r"#(?:\s*,\s*#)*(?:\s*\.\.\.)?")


def separation_text(loss: PredictedLoss) -> str:
    """``sys 1 and sys 2: predicted loss of separation in 12 s (95 m apart horizontally, 3 m vertically)``."""
    a, b = loss.vehicles
    when = "now" if loss.in_s <= 0 else f"in {loss.in_s:.0f} s"
    return (f"sys {a} and sys {b}: predicted loss of separation {when} "
            f"({loss.horizontal_m:.0f} m apart horizontally, {loss.vertical_m:.0f} m vertically)")


def warning_key(text: str) -> str:
    """The identity of a plan warning across plans: its text with measured numbers replaced by ``#``.

    ``vehicle 3: mission item 5 (command 16) item at (812, -40) m leaves the
    geofence by 123.0 m`` and the same with ``item 6`` and ``by 121.7 m`` are
    one warning; numbers naming a vehicle or a group (``vehicle 3``, ``group 2``,
    ``groups 1 and 2``) are kept, so each aircraft's and group's warnings stay
    their own; a list of numbers (``ids 4, 17, 80 ...``) counts as one.
    """
    key = _NUMBER.sub(lambda m: m.group(0) if m.group(1) else "#", text)
    return _NUMBER_LIST.sub("#", key)  # "(ids 4, 17, 80 ...)": however many


@dataclass(frozen=True, slots=True, kw_only=True)
class DaemonOptions:
    """Behaviour of the daemon (config ``daemon:`` and ``link:``, CLI flags).

    Attributes
    ----------
    takeoff : bool
        Arm aircraft found on the ground and take off (``--takeoff``); without
        it they are left alone.
    verify : bool
        Verify every upload by downloading it.
    replan_track_change : float
        Re-plan early when the track count changes by more than this fraction.
    replan_on_loss : bool
        Re-plan the groups for the remaining aircraft when one is lost.
    circle_tolerance_m : float
        A loiter circle that moved less than this keeps the uploaded mission.
    min_replan_interval_s : float
        Events cannot trigger plans more often than this.
    policy : RetryPolicy
        Timeout and retries of every MAVLink transfer.
    upload_attempts : int
    airborne_alt_m : float
        Above this (relative to home) and armed, an aircraft counts as airborne.
    take_over : bool
        Replace a mission found on an aircraft that this ground station did not
        upload (the mission record does not hold it); False: leave the aircraft
        alone.
    radius_loop : RadiusLoop
        The closed loop on the loiter radius flown (``daemon.radius_correction``).
    point_cameras : bool
        Aim the aircraft's cameras from the tracks (``daemon.point_cameras``);
        False: no gimbal discovery, no pointing commands.
    """

    takeoff: bool = False
    verify: bool = True
    replan_track_change: float = 0.3
    replan_on_loss: bool = True
    circle_tolerance_m: float = 15.0
    min_replan_interval_s: float = 5.0
    policy: RetryPolicy = RetryPolicy()
    upload_attempts: int = 4
    airborne_alt_m: float = 10.0
    take_over: bool = True
    radius_loop: RadiusLoop = RadiusLoop()
    point_cameras: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleStatus:
    """One row of the status table."""

    sysid: int
    link: int
    flavour: str
    mode: str
    armed: bool
    lost: bool
    planned: bool
    position_m: tuple[float, float, float] | None
    group: int | None
    circle_distance_m: float | None
    last_upload: str
    camera_method: str = ""  # "probing", "gimbal_v2", "roi" ("" before discovery)
    camera: str = ""  # one line: method, last command, the attitude the mount reports
    position_note: str = ""  # why its position is not planned with ("position stale for 3.4 s", "GPS fix lost (2-D)"); "" when fresh
    control: str = "planner"  # "planner": planned for; "operator": set aside (an operator took it over, or the page did)
    control_note: str = ""  # why it is set aside: "mode changed to LOITER by someone else", "set aside from web ..."


WIND_TIMEOUT_S = 10.0
"""An aircraft's wind estimate (WIND, WIND_COV) older than this is dropped: ``planner.wind_m_s`` is planned with."""


def _fresh_wind(snap: Telemetry, now_s: float) -> tuple[float, float] | None:
    """The aircraft's wind estimate while fresh (protocol clock), else None (``planner.wind_m_s``)."""
    if snap.wind_m_s is None or now_s - snap.wind_received_s > WIND_TIMEOUT_S:
        return None
    return snap.wind_m_s


class Daemon:
    """The planning loop over a fleet and a track feed (module docstring).

    Parameters
    ----------
    scenario : Scenario
        City, airframe, camera and planner settings (the config).
    fleet : Fleet
    source : TrackSource or None
        The GMTI feed.
    ingest : TrackIngest
    options : DaemonOptions
    clock, protocol_clock : callables returning seconds
    plan_out : Path, optional
        Folder for every plan's JSON.
    plan_writer : callable(Path, Plan), optional
        Writes a plan document (the CLI passes the JSON writer).
    record : MissionRecord, optional
        What this ground station uploaded, across restarts; by default one in
        memory (only this run's uploads are its own).
    runner : PlanRunner, optional
        Where plans are computed: by default a :class:`~.plan_runner.ThreadPlanRunner`
        (off the I/O loop); the lock-step tests pass an
        :class:`~.plan_runner.InlinePlanRunner`.  Camera pointing runs on a
        runner of the same kind (:meth:`~.plan_runner.PlanRunner.sibling`).
    planner : callable, optional
        :func:`~gcs_planner.planning.pipeline.build_plan` (its signature); tests
        pass a slow one.
    """

    def __init__(
        self,
        scenario: Scenario,
        fleet: Fleet,
        source: TrackSource | None,
        ingest: TrackIngest,
        *,
        options: DaemonOptions = DaemonOptions(),
        clock: Callable[[], float] = time.monotonic,
        protocol_clock: Callable[[], float] = time.monotonic,
        plan_out: Path | None = None,
        plan_writer: Callable[[Path, Plan], None] | None = None,
        record: MissionRecord | None = None,
        runner: PlanRunner | None = None,
        planner: Callable[..., Plan] = build_plan,
    ) -> None:
        self.scenario = scenario
        self.fleet = fleet
        self.source = source
        self.ingest = ingest
        self.tracker: MultiTargetTracker = ingest.tracker
        self.options = options
        self.clock = clock
        self.protocol_clock = protocol_clock
        self.plan_out = plan_out
        self.plan_writer = plan_writer
        self.record = record if record is not None else MissionRecord(None)
        self.foreign: dict[int, int] = {}  # sysid -> items of the operator's mission found on it, until replaced
        self.left_alone: set[int] = set()  # sysids flying an operator's mission, not planned for (take_over off)
        self.context = PlanningContext.from_scenario(scenario)
        self.runner: PlanRunner = runner if runner is not None else ThreadPlanRunner()
        self._feed_backlog: list[tuple[bytes, str]] = []  # feed lines read, not yet taken in
        self._held: list[tuple[VehicleRecord, list[Any]]] | None = None  # first messages of uploads, held for the record
        self.pointing: PlanRunner = self.runner.sibling("gcs-point")  # camera pointing, off the loop as plans are
        self.planner = planner
        self._plan_started_s = -math.inf  # protocol clock at which the plan being computed began
        self.plan: Plan | None = None
        self.plans = 0
        self.plan_errors = 0
        self._next_plan = -math.inf
        self._last_plan_at = -math.inf
        self._tracks_at_plan = 0
        self._pending_event: str | None = "start"
        self.upload_times_s: list[float] = []
        self.speed_demands = SpeedDemands()  # phase keeping's airspeed demands: sent, in force, lapsed
        self._speed_machines: dict[int, CommandMachine] = {}  # per sysid: the DO_CHANGE_SPEED awaiting its answer
        self._next_phase_s = -math.inf
        self.active_warnings: dict[str, str] = {}  # warning_key -> latest text, of the last plan (status)
        self._warning_since: dict[str, int] = {}  # warning_key -> the plan it appeared in
        self.cameras: dict[int, CameraControl] = {}  # per sysid: the camera commanding (a machine in its record)
        self._next_camera_s = -math.inf
        self._camera_wall_s = -math.inf
        self._low_home_warned: set[tuple[int, float]] = set()  # (sysid, home AMSL m) told its plan is too low
        self.radius_gain: dict[int, float] = {}  # per sysid: commanded / planned loiter radius (closed loop), kept across plans
        self._laps: dict[int, _LapSamples] = {}  # per sysid: positions on its loiter since the last lap
        self.separation_watch = SeparationWatch(
            replan_interval_s=min(scenario.planner.regroup_period_s, _SEPARATION_REPLAN_S))
        self._next_separation_s = -math.inf
        self._plan_made_at = -math.inf  # daemon clock of the latest plan (its expected initial losses count from it)
        self._first_plan_attempt = -math.inf
        self.controls = ControlQueue()  # operator controls from other threads (the web page), carried out in step()
        self.paused = False  # planning paused by an operator: no plans, no uploads
        self.set_aside: dict[int, str] = {}  # sysid -> why: aircraft an operator holds, not planned for or uploaded to
        self.excluded_tracks: set[int] = set()  # track ids an operator left out of planning
        self.overrides = OverrideWatch()  # who flies each aircraft: the planner, an operator (noticed), the page
        self._next_override_s = -math.inf
        self._override_jobs: dict[int, int] = {}  # sysid -> id() of the mission job last seen by the override watch

    # ------------------------------------------------------------------ loop

    def step(self) -> None:
        """One pass: links, tracks, machines, and a plan when one is due."""
        self.controls.drain(self._control)
        pnow = self.protocol_clock()
        now = self.clock()
        for ev in self.fleet.poll(pnow):
            self._on_event(ev)
        if self.source is not None:
            try:
                lines = self.source.poll(now)
            except OSError as exc:
                _log.warning("track feed %s: %s", self.source.spec, exc)
                lines = []
            self._feed_backlog.extend(lines)
            self._take_feed(now)
        for ev in self.fleet.tick(pnow):
            self._on_event(ev)
        self._finish_jobs(pnow)
        if pnow >= self._next_override_s:
            self._next_override_s = pnow + _OVERRIDE_PERIOD_S
            self._watch_overrides(pnow)
        if self.options.radius_loop.enabled:
            self._measure_radii(pnow)
        self.ingest.flush(now)
        if self._plan_due(now):
            self._request_plan(now)
        self.runner.poll()  # a plan done is applied here, on the loop
        if now >= self._next_phase_s:
            self._next_phase_s = now + _PHASE_PERIOD_S
            self._keep_phases(pnow)
        if now >= self._next_separation_s and self._separation_watch_ready(now):
            self._next_separation_s = now + _SEPARATION_PERIOD_S
            self._watch_separation(now)
        self._command_cameras(now, pnow)
        self.pointing.poll()

    def _take_feed(self, now: float) -> None:
        """Take in the track feed's lines read, for at most ``_FEED_BUDGET_S`` of this pass (wall time).

        A 5,000-target scan costs the loop 100-300 ms to parse and track: spread over a few
        passes, heartbeats and retries do not wait for it.  On a simulated protocol clock
        (the lock-step tests) the budget never runs out: everything read is taken in.
        """
        t0 = self.protocol_clock()
        backlog = self._feed_backlog
        while backlog:
            batch = backlog[:_FEED_CHUNK_LINES]
            del backlog[:_FEED_CHUNK_LINES]
            self.ingest.feed(batch, now)
            if self.protocol_clock() - t0 >= _FEED_BUDGET_S and len(backlog) <= _FEED_BACKLOG_MAX:
                break

    @property
    def speed_commands(self) -> dict[int, float]:
        """Airspeed demands (phase keeping) the aircraft accepted and still hold, by sysid, m/s."""
        return self.speed_demands.in_force()

    def _keep_phases(self, pnow: float) -> None:
        """Phase keeping on shared circles: DO_CHANGE_SPEED where the demand moved by a step or lapsed.

        Sent only to an aircraft flying its mission (AUTO, PX4 AUTO.MISSION), armed, with no upload
        in progress; sent again when the autopilot dropped it (module :mod:`.speed_demand`).  An
        aircraft that holds a demand phase keeping no longer wants (the layout left ``shared``,
        or phase keeping is off) is sent speed -2: back to its default cruise speed.
        """
        now = self.clock()
        self._speed_answers(now)
        for sysid in sorted(set(self.speed_demands.demands) | set(self.speed_demands.held)):
            rec = self.fleet.vehicles.get(sysid)
            snap = rec.telemetry.snapshot() if rec is not None else None
            gone = self.speed_demands.lapsed(sysid, mode_changes=snap.mode_changes) if snap is not None else None
            if gone is not None and snap is not None:
                _log.info("sys %d: airspeed demand %.1f m/s lapsed: the mode changed (now %s), and the autopilot drops "
                          "DO_CHANGE_SPEED on every mode change; sent again while it flies its mission in AUTO",
                          sysid, gone.speed_m_s, snap.mode,
                          extra={"fields": {"event": "speed_lapsed", "sysid": sysid, "speed_m_s": gone.speed_m_s,
                                            "why": "mode", "mode": snap.mode}})
        if self.plan is None:
            return
        pairs = [(rec, vs) for rec, vs in self.vehicle_states() if rec.job is None or rec.job.done]
        by_id = {rec.sysid: rec for rec, _ in pairs}
        speeds = plan_speeds(self.plan, {vs.id: vs.position_m for _, vs in pairs}, {vs.id: vs.course_rad for _, vs in pairs},
                             airframe=self.scenario.airframe, settings=self.scenario.planner.loiter,
                             airframes={vs.id: vs.airframe for _, vs in pairs},
                             winds_m_s={vs.id: vehicle_wind(vs, self.scenario.planner) for _, vs in pairs})
        for sysid, v in speeds.items():
            rec = by_id.get(sysid)
            if rec is None:
                continue
            snap = rec.telemetry.snapshot()
            if not snap.armed or snap.mode not in ("AUTO", "AUTO.MISSION"):
                continue  # ArduPlane refuses it outside AUTO/GUIDED; PX4 would apply it to an operator's Hold or RTL
            if not self.speed_demands.due(sysid, v, mode_changes=snap.mode_changes, now_s=now):
                continue
            self._send_speed(rec, v, snap.mode_changes, now, pnow)
            _log.debug("sys %d: airspeed %.1f m/s (phase keeping)", sysid, v)
        for sysid in sorted(set(self.speed_demands.held) - set(speeds)):
            rec = by_id.get(sysid)
            if rec is None:
                continue
            snap = rec.telemetry.snapshot()
            if not snap.armed or snap.mode not in ("AUTO", "AUTO.MISSION"):
                continue  # outside AUTO the demand has lapsed anyway (a mode change)
            if not self.speed_demands.reset_due(sysid, now_s=now):
                continue
            held = self.speed_demands.held[sysid].speed_m_s
            why = "phase keeping is off" if not self.scenario.planner.loiter.phase_keeping else \
                f"it no longer shares a circle (layout {self.plan.layout})"
            _log.info("sys %d: airspeed demand %.1f m/s no longer wanted (%s): DO_CHANGE_SPEED -2, back to its default "
                      "cruise speed", sysid, held, why,
                      extra={"fields": {"event": "speed_reset", "sysid": sysid, "speed_m_s": held, "why": why}})
            self._send_speed(rec, DEFAULT_SPEED, snap.mode_changes, now, pnow)

    def _send_speed(self, rec: VehicleRecord, v: float, mode_changes: int, now: float, pnow: float) -> None:
        """DO_CHANGE_SPEED (airspeed ``v`` m/s, or -2: the default cruise; throttle -1: unchanged), its answer awaited."""
        cmd = CommandMachine(
            MAV_CMD_DO_CHANGE_SPEED, (0.0, v, -1.0, 0.0, 0.0, 0.0, 0.0), target_system=rec.sysid,
            target_component=rec.telemetry.compid, own_system=self.fleet.own_sysid, rtt=rec.rtt,
        )
        self.speed_demands.sent(rec.sysid, v, mode_changes=mode_changes, now_s=now)
        self._speed_machines[rec.sysid] = cmd
        rec.machines.append(cmd)
        self.fleet.send_to(rec, cmd.start(pnow))

    def _speed_answers(self, now: float) -> None:
        """Take in the answers to DO_CHANGE_SPEED; a refusal is logged (once per reason) and retried later."""
        for sysid, cmd in list(self._speed_machines.items()):
            if not cmd.done:
                continue
            del self._speed_machines[sysid]
            res = cmd.result
            assert res is not None
            v = cmd.params[1]
            news = self.speed_demands.answered(sysid, ok=res.ok, reason=res.reason)
            if v == DEFAULT_SPEED:
                if res.ok:
                    _log.info("sys %d: back to its default cruise speed (DO_CHANGE_SPEED -2 accepted)", sysid,
                              extra={"fields": {"event": "speed_reset", "sysid": sysid, "ok": True}})
                elif news:
                    _log.warning("sys %d: DO_CHANGE_SPEED -2 (back to the default cruise speed) not accepted: %s; tried "
                                 "again every %.0f s", sysid, res.reason, self.speed_demands.retry_s,
                                 extra={"fields": {"event": "speed_reset", "sysid": sysid, "ok": False, "reason": res.reason}})
                continue
            if res.ok and news:
                _log.info("sys %d: airspeed demand %.1f m/s accepted", sysid, v,
                          extra={"fields": {"event": "speed_demand", "sysid": sysid, "speed_m_s": v, "ok": True}})
            elif not res.ok and news:
                _log.warning("sys %d: airspeed demand %.1f m/s (DO_CHANGE_SPEED) not accepted: %s; phase keeping tries "
                             "again every %.0f s (ArduPlane takes it only in AUTO or GUIDED, between AIRSPEED_MIN and "
                             "AIRSPEED_MAX)", sysid, v, res.reason, self.speed_demands.retry_s,
                             extra={"fields": {"event": "speed_demand", "sysid": sysid, "speed_m_s": v, "ok": False,
                                               "reason": res.reason}})

    def run(self, should_stop: Callable[[], bool], *, idle_s: float = 0.005, on_step: Callable[[], None] | None = None) -> None:
        """Step until ``should_stop()``; sleeps ``idle_s`` between passes."""
        while not should_stop():
            self.step()
            if on_step is not None:
                on_step()
            time.sleep(idle_s)

    def shutdown(self, *, grace_s: float = 5.0) -> None:
        """Finish uploads in progress (at most ``grace_s``), abandon the rest.

        Aircraft keep whatever mission they have; nothing is disarmed.  A plan
        still being computed is abandoned: no upload starts from it.
        """
        running = self.runner.running
        if not self.runner.close(wait_s=0.0):
            _log.info("shutdown: the plan in progress (%s) is abandoned; the aircraft keep their missions", running)
        self.pointing.close(wait_s=0.0)
        end = self.protocol_clock() + grace_s
        for rec in self.fleet.vehicles.values():
            if rec.job is not None and not rec.job.done:
                rec.job.abandon(self.protocol_clock())
        while self.protocol_clock() < end and any(
            r.job is not None and not r.job.done and r.job.phase == "upload" for r in self.fleet.vehicles.values()
        ):
            pnow = self.protocol_clock()
            self.fleet.poll(pnow)
            self.fleet.tick(pnow)
            time.sleep(0.002)

    def close(self, *, grace_s: float = 5.0) -> None:
        """:meth:`shutdown`, then close every MAVLink link and the track feed."""
        self.shutdown(grace_s=grace_s)
        self.fleet.close()
        if self.source is not None:
            self.source.close()

    # ------------------------------------------------------------------ separation (live)

    def _separation_watch_ready(self, now: float) -> bool:
        """Whether the watch runs: from the first plan on (whose expected initial losses it needs: aircraft that
        start inside the minima, as the paper's, are not warned about before the plan that separates them), or
        before it when there is nobody to plan for (every aircraft left alone) or the first plan is late
        (``_FIRST_PLAN_WAIT_S`` after the first attempt)."""
        if self.plan is not None:
            return True
        if self._first_plan_attempt == -math.inf:
            return False
        if now - self._first_plan_attempt >= _FIRST_PLAN_WAIT_S:
            return True
        return not any(not r.lost and r.telemetry.snapshot().fixed_wing and r.sysid not in self.left_alone
                       for r in self.fleet.vehicles.values())

    def _watch_separation(self, now: float) -> None:
        """Extrapolate every airborne aircraft's reported position; warn of, and re-plan for, predicted losses.

        Watched: every aircraft not lost, airborne (armed, above ``daemon.airborne_alt_m``) and with a fresh
        position (:func:`~gcs_planner.mavlink.vehicle.position_check`), planned for or not (an aircraft left
        alone flies among ours).  Constant velocity over ``planner.separation.live_horizon_s``, the vertical
        minimum less ``altitude_tolerance_m``; an aircraft climbing or descending to the layer of the mission
        it flies levels off there.  What is told and when: :mod:`.separation_watch`.
        """
        sep = self.scenario.planner.separation
        o = self.scenario.origin
        ids: list[int] = []
        pos: list[tuple[float, float, float]] = []
        vel: list[tuple[float, float, float]] = []
        level: list[float] = []
        busy: set[int] = set()
        for rec in sorted(self.fleet.vehicles.values(), key=lambda r: r.sysid):
            snap = rec.telemetry.snapshot()
            if rec.lost or not rec.position.usable or not (snap.armed and snap.alt_rel_m > self.options.airborne_alt_m):
                continue
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            home_above_origin = snap.home[2] - o.alt_m if snap.home is not None else 0.0
            ids.append(rec.sysid)
            pos.append((float(e), float(n), home_above_origin + snap.alt_rel_m))
            vel.append((snap.ground_speed_m_s * math.cos(snap.course_rad), snap.ground_speed_m_s * math.sin(snap.course_rad),
                        snap.climb_m_s))
            level.append(float(rec.circle[4]) if rec.circle is not None and len(rec.circle) > 4 else math.nan)
            if (rec.job is not None and not rec.job.done) or any(isinstance(m, _Deferred) for m in rec.machines):
                busy.add(rec.sysid)
        losses = predict_conflicts(ids, np.array(pos).reshape(-1, 3), np.array(vel).reshape(-1, 3),
                                   horizontal_m=sep.horizontal_m, vertical_m=sep.vertical_m, horizon_s=sep.live_horizon_s,
                                   altitude_tolerance_m=sep.altitude_tolerance_m, level_off_m=np.array(level))
        events = self.separation_watch.update(now, losses, watched=ids, expected_until_s=self._expected_losses(), busy=busy)
        expected = [ev for ev in events if ev.kind == "expected"]
        if expected:  # one line for all of them: the plan has warned of each pair already
            until = self._expected_losses()
            _log.info("%s: inside the separation minima while they climb or descend to their layers, as plan %d expects: "
                      "not warned about for up to %.0f s more", ", ".join(f"sys {a} and sys {b}" for a, b in
                                                                       (ev.vehicles for ev in expected)),
                      self.plans, max(until.get(ev.vehicles, now) for ev in expected) - now,
                      extra={"fields": {"event": "separation", "state": "expected",
                                        "pairs": [list(ev.vehicles) for ev in expected]}})
        for ev in events:
            if ev.kind != "expected":
                self._report_separation(ev)

    def _expected_losses(self) -> dict[tuple[int, int], float]:
        """Per pair, until when (daemon clock) the latest plan expects its initial loss (the climb or descent to the layers)."""
        report = self.plan.separation if self.plan is not None else None
        if report is None:
            return {}
        return {tuple(sorted(p.vehicles)): self._plan_made_at + p.initial_loss_s + _INITIAL_LOSS_MARGIN_S
                for p in report.pairs if p.initial_loss_s > 0}

    def _report_separation(self, ev: WatchEvent) -> None:
        a, b = ev.vehicles
        loss = ev.loss
        sep = self.scenario.planner.separation
        fields = {"event": "separation", "state": ev.kind, "sysids": [a, b], "in_s": loss.in_s,
                  "horizontal_m": loss.horizontal_m, "vertical_m": loss.vertical_m, "replan": ev.replan,
                  "horizon_s": sep.live_horizon_s}
        if ev.kind == "warning":
            _log.warning("%s: %s", separation_text(loss), ev.note, extra={"fields": fields})
        elif ev.kind == "cleared":
            _log.info("sys %d and sys %d: separation clear again (no loss predicted within %g s)", a, b, sep.live_horizon_s,
                      extra={"fields": fields})
        elif ev.kind == "unwatched":
            _log.info("sys %d and sys %d: separation no longer watched (one of them is lost, landed or without a fresh "
                      "position)", a, b, extra={"fields": fields})
        else:
            _log.debug("%s: still predicted: re-planning", separation_text(loss), extra={"fields": fields})
        if ev.replan:
            self._pending_event = f"sys {a}/sys {b} separation"

    def separation_warnings(self) -> list[str]:
        """The pairs predicted to lose separation now, soonest first (live status)."""
        losses = sorted(self.separation_watch.warnings.values(), key=lambda x: (x.in_s, x.vehicles))
        return [separation_text(x) for x in losses]

    # ------------------------------------------------------------------ events

    def _on_event(self, ev: FleetEvent) -> None:
        rec = self.fleet.vehicles.get(ev.sysid)
        if ev.kind in ("rebooted", "recovered"):
            self._speed_machines.pop(ev.sysid, None)
            # a reboot forgets it; a silent link may have hidden a mode change (the aircraft may still hold it)
            gone = self.speed_demands.forget(ev.sysid, dropped=ev.kind == "rebooted")
            if gone is not None and gone.accepted:
                _log.info("sys %d: airspeed demand %.1f m/s counted as lapsed (%s); sent again", ev.sysid, gone.speed_m_s,
                          ev.kind, extra={"fields": {"event": "speed_lapsed", "sysid": ev.sysid,
                                                     "speed_m_s": gone.speed_m_s, "why": ev.kind}})
        if rec is not None and ev.kind in ("discovered", "rebooted"):
            self._discover_camera(rec)
        if ev.kind == "mission_downloaded" and rec is not None:
            ours = self._adopt_onboard(rec)
            if rec.sysid in self.set_aside:
                self._act_on(rec, self.overrides.downloaded(rec.sysid, ours=ours))
            return
        if ev.kind == "mission_download_failed":
            self.overrides.download_failed(ev.sysid)
            return
        if ev.kind == "operator_command":  # another ground station on the forward link: its mission writes count
            if rec is not None:
                self._act_on(rec, self.overrides.operator_command(rec.sysid, ev.detail, self.protocol_clock()))
            return
        if ev.kind in ("lost", "position_lost") and not self.options.replan_on_loss:
            return
        self._pending_event = f"sys {ev.sysid} {ev.kind.replace('_', ' ')}"

    def _adopt_onboard(self, rec: VehicleRecord) -> bool:
        """Judge a downloaded mission: ours (the record holds it: adopt it; True), none, or the operator's."""
        items = rec.onboard_mission or ()
        self.foreign.pop(rec.sysid, None)
        self.left_alone.discard(rec.sysid)
        flavour = rec.telemetry.snapshot().flavour
        skip_home = flavour != "px4"  # ArduPilot's item 0 is home, rewritten by the aircraft
        if len(items) <= (1 if skip_home else 0):
            return False  # no mission (ArduPilot: home only)
        ours = self.record.match(rec.sysid, items, skip_home=skip_home)
        if ours is None:
            self._not_ours(rec, len(items))
            return False
        loiters = [it for it in items if it.command == MAV_CMD_NAV_LOITER_UNLIM]
        rec.last_upload = f"adopted ({ours.state} {ours.uploaded_utc})"
        if not loiters:
            _log.info("sys %d flies a mission of %d items that this ground station uploaded (%s), without a loiter",
                      rec.sysid, len(items), ours.uploaded_utc)
            return True
        lo = loiters[-1]
        o = self.scenario.origin
        e, n, _ = geodetic_to_enu(lo.x * 1e-7, lo.y * 1e-7, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        rec.circle = (float(e), float(n), abs(lo.param3), "cw" if lo.param3 > 0 else "ccw")
        if lo.frame == MAV_FRAME_GLOBAL_INT:  # its layer, as loiter_key has it (m above the origin)
            rec.circle = (*rec.circle, float(lo.z) - o.alt_m)
        rec.uploaded_key = rec.circle
        _log.info("sys %d already flies a loiter at (%s) r %.0f m, of the mission this ground station uploaded (%s)",
                  rec.sysid, f"{num(e)}, {num(n)}", abs(lo.param3), ours.uploaded_utc,
                  extra={"fields": {"event": "adopted", "sysid": rec.sysid, "items": len(items), "uploaded_utc": ours.uploaded_utc}})
        return True

    def _not_ours(self, rec: VehicleRecord, count: int) -> None:
        """A mission this ground station did not upload: replaced at the next plan, or (take_over off) left alone."""
        rec.uploaded_key = None
        rec.circle = None
        fields = {"event": "foreign_mission", "sysid": rec.sysid, "items": count, "take_over": self.options.take_over}
        if self.options.take_over:
            self.foreign[rec.sysid] = count
            _log.info("sys %d flies a mission of %d items that this ground station did not upload: the plan replaces it",
                      rec.sysid, count, extra={"fields": fields})
            return
        self.left_alone.add(rec.sysid)
        rec.last_upload = "left alone: operator's mission"
        _log.warning("sys %d: flies the operator's mission of %d items; left alone, not planned for (daemon.take_over: false)",
                     rec.sysid, count, extra={"fields": fields})

    # ------------------------------------------------------------------ camera

    def _discover_camera(self, rec: VehicleRecord) -> None:
        """Ask the aircraft for its gimbal manager (again after a reboot): Gimbal v2 or ROI."""
        if not self.options.point_cameras:
            return
        pnow = self.protocol_clock()
        cc = self.cameras.get(rec.sysid)
        if cc is None:
            link = self.fleet.links[rec.link_index]
            cc = CameraControl(target_system=rec.sysid, target_component=rec.telemetry.compid, own_system=self.fleet.own_sysid,
                               own_component=int(getattr(link, "source_component", 190)))
            self.cameras[rec.sysid] = cc
            msgs = cc.start(pnow)
        else:
            msgs = cc.restart(pnow)
        if cc not in rec.machines:
            rec.machines.append(cc)
        self.fleet.send_to(rec, msgs)

    def _command_cameras(self, now: float, pnow: float) -> None:
        """Point every discovered camera, ``camera.gimbal.command_rate_hz`` times a (daemon clock) second.

        The pointing is the Monte Carlo's (:func:`point_cameras` over the current
        tracks, each aircraft's task from the latest plan); sent as Gimbal v2
        pitch and earth-frame yaw, or as a region of interest where the boresight
        meets the ground.  It is computed off the loop, as plans are (the
        daemon's ``pointing`` runner); while one pointing is computed the next
        is not asked for, so the rate drops to what the computation allows,
        and the commands go out, on the loop, when it is done.
        """
        if now < self._next_camera_s or pnow - self._camera_wall_s < _CAMERA_MIN_WALL_S:
            return
        if self.pointing.running is not None:
            return  # the last one is still being computed
        self._next_camera_s = now + 1.0 / self.scenario.camera.gimbal.command_rate_hz
        self._camera_wall_s = pnow
        self.pointing.submit(PlanJob(label="pointing", prepare=lambda: self._prepare_pointing(now),
                                     finish=self._send_pointing))

    def _prepare_pointing(self, now: float) -> Callable[[], tuple[list[VehicleRecord], np.ndarray, np.ndarray]] | None:
        """On the loop: the aircraft to point and what they look at; the computation (None: nothing to point)."""
        o = self.scenario.origin
        recs, xyz = [], []
        for rec in sorted(self.fleet.vehicles.values(), key=lambda r: r.sysid):
            cc = self.cameras.get(rec.sysid)
            snap = rec.telemetry.snapshot()
            if cc is None or cc.method == "probing" or rec.lost or not snap.fixed_wing or not rec.position.usable:
                continue
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            home_above_origin = snap.home[2] - o.alt_m if snap.home is not None else 0.0
            recs.append(rec)
            xyz.append((float(e), float(n), max(home_above_origin + snap.alt_rel_m, 1.0)))
        if not recs:
            return None
        tracks = self.tracker.tracks(now)
        aims = np.full((len(recs), 2), np.nan)
        groups: list[np.ndarray] = []
        tasks = self._camera_tasks()
        for i, rec in enumerate(recs):
            task = tasks.get(rec.sysid)
            if task is not None:
                aims[i] = task[0]
            members = task[1] if task is not None else ()
            groups.append(tracks.positions_m[np.isin(tracks.ids, members)] if len(members) else np.zeros((0, 2)))
        if len(tracks) == 0 and not tasks:
            return None  # nothing known to look at: leave the cameras as they are
        uav = np.array(xyz)
        scenario, context = self.scenario, self.context

        def work() -> tuple[list[VehicleRecord], np.ndarray, np.ndarray]:  # off the loop: nothing here reads the daemon
            bore = point_cameras(uav, scenario.camera, los=context.los, area=scenario.area, picture_xy=tracks.positions_m,
                                 aims_xy=aims, groups_xy=groups, search_xy=context.search_xy)
            return recs, bore, ground_aim(uav, bore, max_distance_m=scenario.camera.range_max_m)

        return work

    def _send_pointing(self, outcome: PlanOutcome) -> None:
        """On the loop: the pointing computed; each camera still there and discovered is commanded."""
        if outcome.error is not None:
            _log.error("camera pointing failed: %s: %s", type(outcome.error).__name__, outcome.error)
            return
        o = self.scenario.origin
        recs, bore, ground = outcome.value
        for i, rec in enumerate(recs):
            cc = self.cameras.get(rec.sysid)
            if cc is None or cc.method == "probing" or rec.lost or self.fleet.vehicles.get(rec.sysid) is not rec:
                continue  # rebooted (probing again) or lost while it was computed
            if cc.method == "gimbal_v2":
                last_yaw = cc.last_command[1] if cc.last_command is not None and len(cc.last_command) == 2 else 0.0
                pitch, yaw = pitch_yaw_from_vectors(bore[i : i + 1], yaw_fallback_deg=[last_yaw])
                msgs = cc.point_gimbal(float(pitch[0]), float(yaw[0]), self.protocol_clock())
            else:
                lat, lon, _ = enu_to_geodetic(float(ground[i, 0]), float(ground[i, 1]), 0.0, lat0_deg=o.lat_deg,
                                              lon0_deg=o.lon_deg, alt0_m=o.alt_m)
                msgs = cc.point_roi(float(lat), float(lon), o.alt_m)
            self.fleet.send_to(rec, msgs)

    def _camera_tasks(self) -> dict[int, tuple[tuple[float, float], tuple[int, ...]]]:
        """Per sysid: its group's centroid (the aim) and track ids, from the latest plan (as the Monte Carlo's tasks)."""
        plan = self.plan
        if plan is None or plan.assignment is None:
            return {}
        circles = {c.group: c for c in plan.circles}
        groups = {g.id: g for g in plan.grouping.groups}
        out = {}
        for a in plan.assignment.assignments:
            g = groups.get(a.group_id)
            c = circles.get(a.group_id)
            if g is None and c is None:
                continue
            aim = g.centroid_m if g is not None else c.aim_m  # type: ignore[union-attr]
            out[a.vehicle_id] = ((float(aim[0]), float(aim[1])), tuple(g.target_ids) if g is not None else ())
        return out

    # ------------------------------------------------------------------ planning

    def _awaiting_position(self) -> bool:
        """Whether an aircraft whose link just came up (discovery, recovery, reboot) still waits for its first position.

        Plans wait for it (at most ``link.position_timeout_s``, then it is stale), so that the
        plan its recovery triggers includes it, planned from where it is now.
        """
        pnow = self.protocol_clock()
        timeout = self.fleet.position_timeout_s
        for rec in self.fleet.vehicles.values():
            if rec.lost or rec.sysid in self.left_alone or not rec.telemetry.snapshot().fixed_wing:
                continue
            p = rec.position
            if p.state == "awaiting" or (p.state == "none" and pnow - rec.telemetry.link_up_s <= timeout):
                return True
        return False

    def _plan_due(self, now: float) -> bool:
        if self.paused:
            return False
        due = self._plan_time_due(now)
        return due and not self._awaiting_position()

    def _plan_time_due(self, now: float) -> bool:
        if now >= self._next_plan:
            return True
        if self._pending_event is None and self.options.replan_track_change > 0:
            n = self.tracker.count(now)
            base = max(self._tracks_at_plan, 1)
            if abs(n - self._tracks_at_plan) / base > self.options.replan_track_change:
                self._pending_event = f"track count {self._tracks_at_plan} -> {n}"
        return self._pending_event is not None and now - self._last_plan_at >= self.options.min_replan_interval_s

    def own_airframe(self, sysid: int) -> Airframe | None:
        """The configured vehicle's own airframe (``vehicles[].airframe``, matched by sysid); None: the scenario's."""
        return next((v.airframe for v in self.scenario.vehicles if v.sysid == sysid), None)

    def vehicle_states(self) -> list[tuple[VehicleRecord, VehicleState]]:
        """The aircraft to plan for, as the planner sees them (ENU), each with its configured airframe (by sysid)."""
        out = []
        o = self.scenario.origin
        for rec in sorted(self.fleet.vehicles.values(), key=lambda r: r.sysid):
            snap = rec.telemetry.snapshot()
            if rec.lost or not snap.fixed_wing or not rec.position.usable or rec.sysid in self.left_alone:
                continue  # a stale position or a lost GPS fix: not planned for (the fleet warned, once)
            if rec.sysid in self.set_aside:
                continue  # an operator holds it
            if any(isinstance(m, DownloadMachine) for m in rec.machines):
                continue  # reading the mission it already flies: one transfer at a time
            airborne = snap.armed and snap.alt_rel_m > self.options.airborne_alt_m
            if not airborne and not self.options.takeoff:
                continue
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            own = self.own_airframe(rec.sysid)
            a = own or self.scenario.airframe
            speed = min(max(snap.ground_speed_m_s, a.speed_min_m_s), a.speed_max_m_s)
            out.append(
                (
                    rec,
                    VehicleState(
                        id=rec.sysid,
                        sysid=rec.sysid,
                        position_m=(float(e), float(n)),
                        course_rad=snap.course_rad if snap.ground_speed_m_s > 1.0 else 0.0,
                        speed_m_s=speed,
                        alt_m=max(snap.alt_rel_m, 0.0),
                        flavour="px4" if snap.flavour == "px4" else "ardupilot",
                        airframe=own,
                        wind_m_s=_fresh_wind(snap, self.protocol_clock()),
                    ),
                )
            )
        return out

    def _request_plan(self, now: float) -> None:
        """A plan is due: hand it to the runner (started now when none runs, else after the one running)."""
        reason = self._pending_event or "period"
        self._pending_event = None
        self._last_plan_at = now
        if self._first_plan_attempt == -math.inf:
            self._first_plan_attempt = now
        self._next_plan = now + self.scenario.planner.regroup_period_s
        running = self.runner.running
        if running is not None:
            _log.debug("plan (%s) waits for the plan in progress (%s)", reason, running)
        self.runner.submit(PlanJob(label=reason, prepare=lambda: self._prepare_plan(reason), finish=self._apply_plan))

    def planning_note(self) -> str:
        """The plan being computed, for the live status: ``planning (period) for 4 s`` (wall time), or ""."""
        running = self.runner.running
        if running is None:
            return ""
        return f"planning ({running}) for {self.protocol_clock() - self._plan_started_s:.0f} s"

    def _prepare_plan(self, reason: str) -> Callable[[], _Planned] | None:
        """On the I/O loop, as the plan starts: its inputs, now; the work for the runner (None: no aircraft ready)."""
        now = self.clock()
        self._plan_started_s = self.protocol_clock()
        pairs = self.vehicle_states()
        if not pairs:
            aside = sum(1 for r in self.fleet.vehicles.values() if not r.lost and r.sysid in self.set_aside)
            grounded = sum(1 for r in self.fleet.vehicles.values()
                           if not r.lost and r.telemetry.snapshot().fixed_wing and r.sysid not in self.set_aside)
            hint = f"; {grounded} on the ground or without a fix (--takeoff flies those on the ground)" if grounded else ""
            hint += f"; {aside} set aside (an operator flies it)" if aside else ""
            _log.info("plan skipped (%s): no aircraft ready (airborne with a position fix)%s", reason, hint)
            self._next_plan = now + min(5.0, self.scenario.planner.regroup_period_s)
            return None
        tracks = self.tracker.tracks(now)
        self._tracks_at_plan = len(tracks)
        if self.excluded_tracks and len(tracks):
            tracks = tracks.subset(~np.isin(tracks.ids, np.fromiter(self.excluded_tracks, np.int64)))
        rng = np.random.default_rng([self.scenario.planner.seed, self.plans])
        flown = {None if rec.circle is None else rec.circle[:4] for rec, _ in pairs}  # each on its own layer
        flown_shared = next(iter(flown)) if self.plan is None and len(pairs) > 1 and len(flown) == 1 else None
        vehicles = [v for _, v in pairs]
        scenario, context, previous, planner = self.scenario, self.context, self.plan, self.planner

        def work() -> _Planned:  # off the loop: nothing here reads or writes the daemon
            plan = planner(tracks, vehicles, scenario, rng=rng, clock=time.perf_counter, context=context,
                           previous=previous, flown_shared=flown_shared)
            return _Planned(pairs=pairs, plan=plan, started_s=now)

        return work

    def _apply_plan(self, outcome: PlanOutcome) -> None:
        """On the I/O loop, as a plan is done: start the uploads, log it and its warnings, write its JSON.

        An aircraft planned for that is no longer ready (lost, rebooted and reading its
        mission, without a usable position, left alone) is not uploaded to: the event
        that made it so asks for a new plan (module docstring).
        """
        reason = outcome.label
        if outcome.error is not None:
            exc = outcome.error
            self.plan_errors += 1
            _log.error("planning failed (%s): %s: %s", reason, type(exc).__name__, exc)
            return
        done: _Planned = outcome.value
        plan, pairs = done.plan, done.pairs
        pnow = self.protocol_clock()
        self.plan = plan
        self.plans += 1
        self._plan_made_at = self.clock()
        ready = {rec.sysid for rec, _ in self.vehicle_states()}
        starts: list[tuple[VehicleRecord, list[MissionItem], tuple[float, float, float, str]]] = []
        upload_warnings: list[str] = []
        by_vehicle = plan.assignment.by_vehicle() if plan.assignment else {}
        circles = {c.group: c for c in plan.circles}
        for rec, vs in pairs:
            a = by_vehicle.get(rec.sysid)
            if a is None:
                continue
            if rec.sysid not in ready or self.fleet.vehicles.get(rec.sysid) is not rec:
                _log.info("sys %d: no longer ready since plan %d began %.1f s ago (lost, without a usable position or "
                          "reading its mission): not uploaded to", rec.sysid, self.plans, self._plan_made_at - done.started_s,
                          extra={"fields": {"event": "plan_stale", "plan": self.plans, "sysid": rec.sysid}})
                continue
            c = replace(circles[a.group_id], altitude_m=plan.altitudes_m.get(rec.sysid, circles[a.group_id].altitude_m))
            rec.assigned_group = a.group_id
            key = loiter_key(c)
            self._adopt_radius_gain(rec, key)
            if not loiter_changed(rec.uploaded_key, key, self.options.circle_tolerance_m):
                continue
            if rec.sysid not in plan.missions:
                continue  # refused by the planner (geofence): the aircraft keeps its mission
            items = self._prepare(rec, plan.missions[rec.sysid], vs)
            if self.scenario.geofence is not None:
                problems = check_mission(items, self.scenario.geofence, origin=self.scenario.origin, vehicle_id=rec.sysid)
                if problems:
                    upload_warnings.extend(f"sys {rec.sysid}: not uploaded: {pr.message}" for pr in problems)
                    continue
            if rec.sysid in self.foreign:
                _log.warning("sys %d: replacing the operator's mission of %d items", rec.sysid, self.foreign.pop(rec.sysid),
                             extra={"fields": {"event": "take_over", "sysid": rec.sysid}})
            starts.append((rec, items, key))
        self._held = []
        try:
            with self.record.batch():  # one write of the record file for the plan's uploads, before their first messages
                for rec, items, key in starts:
                    self._start_job(rec, items, key, pnow)
        finally:
            held, self._held = self._held, None
        for rec, msgs in held:
            self.fleet.send_to(rec, msgs)
        uploads = len(starts)
        warnings = [*plan.warnings, *upload_warnings]
        keys = {warning_key(w) for w in warnings}
        _log.info(
            "plan %d (%s): %d tracks, %d groups, Q %.3f, V %s, %s; %d upload(s); %.0f ms; %d warning(s)%s",
            self.plans,
            reason,
            len(plan.tracks),
            len(plan.grouping.groups),
            plan.grouping.modularity,
            "/".join(f"{c.visibility:.2f}" for c in plan.circles),
            ", ".join(f"sys {v}->{_group_word(a.group_id)}" for v, a in sorted(by_vehicle.items())),
            uploads,
            plan.timing_ms.get("total", 0.0),
            len(keys),
            f" ({len(keys - set(self.active_warnings))} new)" if keys else "",
            extra={"fields": {"event": "plan", "plan": self.plans, "reason": reason, "tracks": len(plan.tracks),
                              "groups": len(plan.grouping.groups), "modularity": plan.grouping.modularity,
                              "visibility": [c.visibility for c in plan.circles],
                              "assignments": {str(v): a.group_id for v, a in by_vehicle.items()},
                              "uploads": uploads, "timing_ms": plan.timing_ms, "warnings": warnings}},
        )
        self._report_warnings(warnings)
        if self.plan_out is not None and self.plan_writer is not None:
            self.plan_writer(self.plan_out / f"plan-{self.plans:04d}.json", plan)

    def _report_warnings(self, warnings: list[str]) -> None:
        """Log each distinct warning once while it persists (WARNING), and when it clears (INFO)."""
        current: dict[str, str] = {}
        for w in warnings:
            current.setdefault(warning_key(w), w)
        for key, text in current.items():
            if key not in self.active_warnings:
                _log.warning("plan %d: %s", self.plans, text,
                             extra={"fields": {"event": "plan_warning", "plan": self.plans, "warning": text, "key": key}})
        for key, text in self.active_warnings.items():
            if key not in current:
                _log.info("plan %d: cleared: %s", self.plans, text,
                          extra={"fields": {"event": "plan_warning_cleared", "plan": self.plans, "warning": text, "key": key}})
        self._warning_since = {k: self._warning_since.get(k, self.plans) for k in current}
        self.active_warnings = current

    def current_warnings(self) -> list[str]:
        """The latest plan's warnings (one per :func:`warning_key`), the most recently appeared first (live status)."""
        order = sorted(self.active_warnings, key=lambda k: -self._warning_since.get(k, 0))  # stable: plan order within a plan
        return [self.active_warnings[k] for k in order]

    def _prepare(self, rec: VehicleRecord, items: tuple[MissionItem, ...], vs: VehicleState) -> list[MissionItem]:
        """Fill ArduPilot's home item; add a takeoff for an aircraft on the ground."""
        snap = rec.telemetry.snapshot()
        out = list(items)
        if vs.flavour == "ardupilot" and out:
            lat, lon, alt = snap.home if snap.home else (snap.lat_deg, snap.lon_deg, 0.0)
            out[0] = replace(out[0], x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=float(alt))
        # the planned altitude above mean sea level (the loiter's, in MAV_FRAME_GLOBAL_INT): the takeoff
        # climbs to it, and an aircraft whose home is near or above it would fly into the ground
        o = self.scenario.origin
        alt_amsl = next((it.z for it in out if it.command == MAV_CMD_NAV_LOITER_UNLIM and it.frame == MAV_FRAME_GLOBAL_INT),
                        o.alt_m + (vs.airframe or self.scenario.airframe).altitude_m)
        if snap.home is not None and alt_amsl - snap.home[2] < self.options.airborne_alt_m:
            key = (rec.sysid, round(snap.home[2]))
            if key not in self._low_home_warned:
                self._low_home_warned.add(key)
                _log.warning("sys %d: the planned altitude %.1f m above mean sea level (origin.alt_m %g + %g m) is %.1f m "
                             "above its home at %.1f m: check origin.alt_m and the planned altitude",
                             rec.sysid, alt_amsl, o.alt_m, alt_amsl - o.alt_m, alt_amsl - snap.home[2], snap.home[2])
        airborne = snap.armed and snap.alt_rel_m > self.options.airborne_alt_m
        if self.options.takeoff and not airborne:
            at = 1 if vs.flavour == "ardupilot" else 0
            lat, lon, _ = enu_to_geodetic(vs.position_m[0], vs.position_m[1], 0.0, lat0_deg=self.scenario.origin.lat_deg,
                                          lon0_deg=self.scenario.origin.lon_deg, alt0_m=self.scenario.origin.alt_m)
            # param1: ArduPlane's minimum climb pitch; PX4 has no such parameter (FW_TKO_PITCH_MIN) and downloads 0
            # absolute, as the mission: ArduPlane and PX4 both climb to it less home's altitude
            takeoff = MissionItem(seq=at, frame=MAV_FRAME_GLOBAL_INT, command=MAV_CMD_NAV_TAKEOFF, current=0,
                                  autocontinue=1, param1=15.0 if vs.flavour == "ardupilot" else 0.0, param2=0.0, param3=0.0, param4=0.0,
                                  x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)), z=float(alt_amsl))
            out.insert(at, takeoff)
            out = [replace(it, seq=i) for i, it in enumerate(out)]
        gain = self.radius_gain.get(rec.sysid, 1.0)
        if gain != 1.0:  # the aircraft's radius correction, kept across plans
            out = [replace(it, param3=math.copysign(commanded_radius_m(abs(it.param3), gain), it.param3))
                   if it.command == MAV_CMD_NAV_LOITER_UNLIM else it for it in out]
        return out

    # ------------------------------------------------------------------ radius flown (closed loop)

    def _measure_radii(self, pnow: float) -> None:
        """Collect each aircraft's positions on its loiter; at every full lap, correct the radius it is given.

        Positions count while the aircraft's current item is the loiter of the mission this
        run uploaded and verified (MISSION_CURRENT), after ``radius_loop.settle_rad`` of it
        (the capture); a new upload or a lost link starts over.
        """
        o = self.scenario.origin
        for rec in self.fleet.vehicles.values():
            job = rec.job
            res = job.result if job is not None and job.done else None
            pending = any(isinstance(m, _Deferred) for m in rec.machines)
            if rec.lost or res is None or not res.ok or pending or rec.circle is None or rec.uploaded_key != job.tag:
                self._laps.pop(rec.sysid, None)
                continue
            loiter = next((it for it in job.items if it.command == MAV_CMD_NAV_LOITER_UNLIM), None)
            snap = rec.telemetry.snapshot()
            if loiter is None or snap.mission_seq != loiter.seq or not snap.position_valid:
                self._laps.pop(rec.sysid, None)
                continue
            lap = self._laps.get(rec.sysid)
            if lap is None or lap.job is not job:
                lap = self._laps[rec.sysid] = _LapSamples(job)
            fix = (snap.lat_deg, snap.lon_deg)
            if fix == lap.last_fix:
                continue
            lap.last_fix = fix
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            lap.points.append((float(e), float(n)))
            centre = (rec.circle[0], rec.circle[1])
            if not lap.settled:
                if swept_rad(np.array(lap.points), centre) >= self.options.radius_loop.settle_rad:
                    lap.settled = True
                    lap.points = lap.points[-1:]
                continue
            measured = lap_radius(np.array(lap.points), centre)
            if measured is None:
                continue
            lap.points = lap.points[-1:]
            self._correct_radius(rec, job.items, loiter, measured.radius_m, measured.fit_center_m, pnow)

    def _adopt_radius_gain(self, rec: VehicleRecord, key: tuple[float, float, float, str]) -> None:
        """An adopted mission (a restarted ground station) flies the planned circle with a corrected radius: keep it.

        Its loiter radius then differs from the plan's by the aircraft's correction; when
        the centre and direction are the plan's and the ratio is within the loop's bounds,
        the ratio becomes the aircraft's gain and the mission counts as the plan's.
        """
        old = rec.uploaded_key
        loop = self.options.radius_loop
        if not loop.enabled or old is None or rec.job is not None or rec.sysid in self.radius_gain or key[2] <= 0:
            return
        ratio = old[2] / math.ceil(key[2] - 1e-9)
        if old[3] != key[3] or math.hypot(old[0] - key[0], old[1] - key[1]) > self.options.circle_tolerance_m \
                or abs(old[2] - key[2]) <= 0.5 or not (loop.gain_min <= ratio <= loop.gain_max):
            return
        self.radius_gain[rec.sysid] = ratio
        rec.uploaded_key = rec.circle = key
        _log.info("sys %d: its loiter of %.0f m is the planned %.0f m circle with a radius correction: kept",
                  rec.sysid, old[2], key[2])

    def _correct_radius(self, rec: VehicleRecord, items: tuple[MissionItem, ...] | list[MissionItem], loiter: MissionItem,
                        flown_m: float, fit_center_m: tuple[float, float], pnow: float) -> None:
        """One lap measured: keep the command, or upload the loiter with a corrected radius."""
        assert rec.circle is not None
        loop = self.options.radius_loop
        planned = rec.circle[2]
        commanded = abs(loiter.param3)
        gain = commanded / planned
        new_gain = next_gain(gain, planned, flown_m, loop)
        new_cmd = commanded_radius_m(planned, new_gain)
        off = math.hypot(fit_center_m[0] - rec.circle[0], fit_center_m[1] - rec.circle[1])
        fields = {"event": "radius_correction", "sysid": rec.sysid, "planned_m": planned, "commanded_m": commanded,
                  "flown_m": flown_m, "next_commanded_m": new_cmd, "gain": new_gain, "fit_center_offset_m": off}
        self.radius_gain[rec.sysid] = new_cmd / planned
        if new_cmd == commanded:
            _log.info("sys %d: radius flown %.1f m over a lap (planned %.0f m, commanded %.0f m): command kept",
                      rec.sysid, flown_m, planned, commanded, extra={"fields": {**fields, "action": "kept"}})
            return
        _log.info("sys %d: radius flown %.1f m over a lap (planned %.0f m, commanded %.0f m): commanding %.0f m",
                  rec.sysid, flown_m, planned, commanded, new_cmd, extra={"fields": {**fields, "action": "corrected"}})
        if new_gain in (loop.gain_min, loop.gain_max):
            _log.warning("sys %d: the radius correction is at its bound (commanded %.0f m for %.0f m planned, flown %.1f m, "
                         "centre %.0f m off): wind or a mis-tuned loiter controller?", rec.sysid, new_cmd, planned, flown_m, off)
        # the loiter alone (ArduPilot: after home; PX4: before its landing sequence): the aircraft stays on its circle
        first = 1 if rec.telemetry.snapshot().flavour != "px4" else 0
        kept = [it for it in items if it.seq < first or it.seq >= loiter.seq]
        out = [replace(it, seq=i, param3=math.copysign(new_cmd, loiter.param3) if it.seq == loiter.seq else it.param3)
               for i, it in enumerate(kept)]
        assert rec.uploaded_key is not None
        self._start_job(rec, out, rec.uploaded_key, pnow)

    def _start_job(self, rec: VehicleRecord, items: list[MissionItem], key: tuple[float, float, float, str], pnow: float) -> None:
        if rec.job is not None and not rec.job.done:
            rec.job.abandon(pnow)
            if not rec.job.done:
                _log.info("sys %d: a new mission waits for the upload in progress", rec.sysid)
        snap = rec.telemetry.snapshot()
        airborne = snap.armed and snap.alt_rel_m > self.options.airborne_alt_m
        first_seq = 1 if snap.flavour != "px4" else 0
        job = MissionJob(
            items,
            target_system=rec.sysid,
            target_component=rec.telemetry.compid,
            own_system=self.fleet.own_sysid,
            flavour=snap.flavour if snap.flavour in ("ardupilot", "px4") else "ardupilot",
            first_seq=first_seq,
            pick_first=self._item_ahead(rec, items, first_seq) if airborne else None,
            mode_now=snap.mode,
            verify=self.options.verify,
            arm=self.options.takeoff and not airborne,
            policy=self.options.policy,
            max_uploads=self.options.upload_attempts,
            tag=key,
            rtt=rec.rtt,
        )
        if rec.job is not None and not rec.job.done:
            rec.machines.append(_Deferred(job, rec.job))
            return
        self._begin(rec, job, pnow)

    def _begin(self, rec: VehicleRecord, job: MissionJob, pnow: float) -> None:
        """Start ``job`` (recorded as sent before its first message)."""
        rec.job = job
        rec.last_upload = "uploading"
        self.record.sent(rec.sysid, job.items, flavour=job.flavour)
        msgs = job.start(pnow)
        if self._held is not None:
            self._held.append((rec, msgs))  # sent once the record's batch is written
        else:
            self.fleet.send_to(rec, msgs)

    def _item_ahead(self, rec: VehicleRecord, items: list[MissionItem], first_seq: int) -> Callable[[], int]:
        """The MissionJob's ``pick_first``: the first transition item still ahead of the aircraft now."""
        o = self.scenario.origin

        def pick() -> int:
            snap = rec.telemetry.snapshot()
            if not snap.position_valid or snap.ground_speed_m_s <= 1.0:
                return first_seq  # no course to judge by
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            a = self.own_airframe(rec.sysid) or self.scenario.airframe
            # turn_radius_min_m is the radius at the top speed; at a fixed bank limit it scales with v^2
            v = min(max(snap.ground_speed_m_s, a.speed_min_m_s), a.speed_max_m_s)
            return first_item_ahead(items, o, (float(e), float(n)), snap.course_rad,
                                    turn_radius_m=a.turn_radius_min_m * (v / a.speed_max_m_s) ** 2, first_seq=first_seq)

        return pick

    def _finish_jobs(self, pnow: float) -> None:
        for rec in self.fleet.vehicles.values():
            for d in [m for m in rec.machines if isinstance(m, _Deferred) and m.ready]:
                rec.machines.remove(d)
                self._begin(rec, d.job, pnow)
            job = rec.job
            if job is None or not job.done or job.reported:
                continue
            job.reported = True
            res = job.result
            assert res is not None
            if res.ok:
                self.record.verified(rec.sysid, job.items, flavour=job.flavour)
                self.speed_demands.new_mission(rec.sysid)  # a fresh mission: phase keeping decides afresh
                rec.uploaded_key = job.tag
                rec.circle = job.tag
                rec.last_upload_s = self.clock()
                self.upload_times_s.append(res.upload_s)
                rec.last_upload = f"ok {1e3 * res.upload_s:.0f} ms" + (" verified" if res.verified else "")
                base = 0 if job.flavour == "px4" else 1
                if res.first_seq > base:
                    _log.info("sys %d: mission started at item %d: item(s) %d-%d were behind the aircraft when it became current",
                              rec.sysid, res.first_seq, base, res.first_seq - 1,
                              extra={"fields": {"event": "mission_start", "sysid": rec.sysid, "first_seq": res.first_seq}})
                _log.info("sys %d: mission of %d items uploaded in %.0f ms%s; %s", rec.sysid, len(job.items),
                          1e3 * res.upload_s, ", verified" if res.verified else "", res.reason,
                          extra={"fields": {"event": "upload", "sysid": rec.sysid, "ok": True, "items": len(job.items),
                                            "upload_ms": 1e3 * res.upload_s, "verified": res.verified}})
            else:
                rec.last_upload = f"failed: {res.reason}"
                _log.warning("sys %d: mission upload failed: %s (the aircraft keeps its previous mission)", rec.sysid, res.reason,
                             extra={"fields": {"event": "upload", "sysid": rec.sysid, "ok": False, "reason": res.reason}})
            for note in res.notes:
                _log.warning("sys %d: %s", rec.sysid, note)

    # ------------------------------------------------------------------ operator

    def _control(self, req: ControlRequest) -> str:
        """Carry out one operator control request on the loop (:mod:`.controls`); its answer, logged."""
        who = f" from {req.source}" if req.source else ""
        fields: dict[str, Any] = {"event": "control", "action": req.action, "source": req.source}
        if req.action in ("pause", "resume"):
            if self.paused == (req.action == "pause"):
                answer = f"planning already {'paused' if self.paused else 'running'}"
            elif req.action == "pause":
                self.paused = True
                answer = "planning paused: no plans and no uploads until resumed; the aircraft fly what they have"
            else:
                self.paused = False
                self._pending_event = "resumed"
                answer = "planning resumed"
            _log.warning("control%s: %s", who, answer, extra={"fields": {**fields, "paused": self.paused}})
            return answer
        if req.action in ("set_aside", "release"):
            assert req.sysid is not None
            fields["sysid"] = req.sysid
            rec = self.fleet.vehicles.get(req.sysid)
            if rec is None:
                known = ", ".join(str(v) for v in sorted(self.fleet.vehicles)) or "none yet"
                raise ControlError(f"sysid: no aircraft sys {req.sysid} (heard: {known})")
            if req.action == "set_aside":
                if req.sysid in self.set_aside:
                    return f"sys {req.sysid} already set aside ({self.set_aside[req.sysid]})"
                self.set_aside_vehicle(rec, f"set aside{who}", by="control", fields=fields)
                return f"sys {req.sysid} set aside: not planned for, nothing uploaded to it"
            if req.sysid not in self.set_aside:
                return f"sys {req.sysid} is not set aside"
            self.release_vehicle(rec, f"released{who}", fields=fields)
            return f"sys {req.sysid} released: planned for again"
        assert req.track_id is not None
        fields["track_id"] = req.track_id
        if req.action == "exclude_track":
            if req.track_id in self.excluded_tracks:
                return f"track {req.track_id} already excluded"
            if not np.any(self.tracker.tracks(self.clock()).ids == req.track_id):
                raise ControlError(f"track_id: no track {req.track_id} now")
            self.excluded_tracks.add(req.track_id)
            answer = f"track {req.track_id} excluded from planning"
        else:
            if req.track_id not in self.excluded_tracks:
                return f"track {req.track_id} is not excluded"
            self.excluded_tracks.discard(req.track_id)
            answer = f"track {req.track_id} planned for again"
        self._pending_event = f"track {req.track_id} {'excluded' if req.action == 'exclude_track' else 'included'}"
        _log.warning("control%s: %s", who, answer, extra={"fields": fields})
        return answer

    def _watch_overrides(self, pnow: float) -> None:
        """Judge every aircraft heard for an operator's override, or its end (:mod:`.overrides`)."""
        for rec in list(self.fleet.vehicles.values()):
            if rec.lost or rec.sysid in self.left_alone:
                continue
            snap = rec.telemetry.snapshot()
            if not snap.fixed_wing:
                continue
            # ours under way, or done since the last look (an upload at 10x speed-up takes less than a look's period)
            busy = (rec.job is not None and not rec.job.done) or any(
                isinstance(m, (DownloadMachine, _Deferred)) for m in rec.machines)
            job_id = id(rec.job) if rec.job is not None else 0
            busy = busy or self._override_jobs.get(rec.sysid, 0) != job_id
            self._override_jobs[rec.sysid] = job_id
            seen = Seen(mode=snap.mode, armed=snap.armed, ours=rec.uploaded_key is not None, busy=busy,
                        mission_total=snap.mission_total, mission_id=snap.mission_id, mission_reports=snap.mission_reports)
            self._act_on(rec, self.overrides.observe(rec.sysid, seen, pnow))

    def _act_on(self, rec: VehicleRecord, verdict: Verdict | None) -> None:
        """Carry out an override verdict: set aside, read the mission, release, or say it stays set aside."""
        if verdict is None:
            return
        fields = {"event": f"operator_{verdict.kind}", "sysid": rec.sysid, "why": verdict.why}
        if verdict.kind == "set_aside":
            self.set_aside_vehicle(rec, verdict.why, by="operator", fields=fields)
        elif verdict.kind == "release":
            self.release_vehicle(rec, verdict.why, fields=fields)
        elif verdict.kind == "check":
            _log.info("sys %d: %s", rec.sysid, verdict.why, extra={"fields": fields})
            self.fleet.download_mission(rec, self.protocol_clock())
        else:
            _log.warning("sys %d: %s", rec.sysid, verdict.why, extra={"fields": fields})

    def set_aside_vehicle(self, rec: VehicleRecord, why: str, *, by: str, fields: dict[str, Any] | None = None) -> None:
        """Stop planning for ``rec``: its upload in progress abandoned, the others re-planned.

        ``by``: ``"operator"`` (an override noticed, :mod:`.overrides`) or ``"control"`` (the page).
        """
        self.set_aside[rec.sysid] = why
        if self.overrides.aside_by(rec.sysid) != by:
            self.overrides.set_aside(rec.sysid, by)
        if rec.job is not None and not rec.job.done:
            rec.job.abandon(self.protocol_clock())
        self._pending_event = f"sys {rec.sysid} set aside"
        _log.warning("sys %d: %s: set aside, nothing uploaded to it until released; the others re-planned", rec.sysid, why,
                     extra={"fields": {**(fields or {}), "event": (fields or {}).get("event", "set_aside"),
                                       "sysid": rec.sysid, "why": why}})

    def release_vehicle(self, rec: VehicleRecord, why: str, *, fields: dict[str, Any] | None = None) -> None:
        """Plan for ``rec`` again: the next plan (asked for now) gives it a mission when it has none of ours."""
        self.set_aside.pop(rec.sysid, None)
        self.overrides.release(rec.sysid)
        if rec.telemetry.snapshot().mode not in PLANNER_MODES:
            rec.uploaded_key = None  # released from the page out of the planner's mode: the next plan uploads and flies it
        self._pending_event = f"sys {rec.sysid} released"
        _log.warning("sys %d: %s: planned for again", rec.sysid, why,
                     extra={"fields": {**(fields or {}), "event": (fields or {}).get("event", "released"),
                                       "sysid": rec.sysid, "why": why}})

    # ------------------------------------------------------------------ status

    def status(self) -> list[VehicleStatus]:
        o = self.scenario.origin
        rows = []
        for rec in sorted(self.fleet.vehicles.values(), key=lambda r: r.sysid):
            snap = rec.telemetry.snapshot()
            pos = None
            dist = None
            if snap.position_valid:
                e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
                pos = (float(e), float(n), snap.alt_rel_m)
                if rec.circle is not None:
                    dist = math.hypot(pos[0] - rec.circle[0], pos[1] - rec.circle[1]) - rec.circle[2]
            cc = self.cameras.get(rec.sysid)
            note = "" if rec.lost or rec.position.usable else rec.position.text
            rows.append(
                VehicleStatus(sysid=rec.sysid, link=rec.link_index, flavour=snap.flavour, mode=snap.mode, armed=snap.armed,
                              lost=rec.lost, planned=snap.fixed_wing, position_m=pos, group=rec.assigned_group,
                              circle_distance_m=dist, last_upload=rec.last_upload,
                              camera_method=cc.method if cc is not None else "", camera=cc.describe() if cc is not None else "",
                              position_note=note, control="operator" if rec.sysid in self.set_aside else "planner",
                              control_note=self.set_aside.get(rec.sysid, ""))
            )
        return rows

    def track_count(self) -> int:
        """Tracks the planner plans from now (the tracker's confirmed and coasting ones)."""
        return self.tracker.count(self.clock())

    def summary(self) -> dict[str, Any]:
        return {
            "plans": self.plans,
            "plan_errors": self.plan_errors,
            "tracks": self.track_count(),
            "feed": {k: getattr(self.ingest.stats, k) for k in self.ingest.stats.__slots__},
            "uploads": len(self.upload_times_s),
        }


def _group_word(group: int) -> str:
    """``g3``, ``shared``, ``idle`` (the plan log line's assignments)."""
    label = group_label(group)
    return f"g{label}" if label.lstrip("-").isdigit() else label


@dataclass(frozen=True, slots=True, kw_only=True)
class _Planned:
    """A plan and what it was planned from: the aircraft (records and states) and when it began (daemon clock, s)."""

    pairs: list[tuple[VehicleRecord, VehicleState]]
    plan: Plan
    started_s: float


class _LapSamples:
    """Positions (ENU m) of one aircraft on the loiter of one job, since the last lap measured."""

    def __init__(self, job: MissionJob) -> None:
        self.job = job
        self.points: list[tuple[float, float]] = []
        self.last_fix: tuple[float, float] | None = None
        self.settled = False


class _Deferred:
    """A job waiting for the upload in progress on the same aircraft to finish."""

    done = False

    def __init__(self, job: MissionJob, blocking: MissionJob) -> None:
        self.job = job
        self.blocking = blocking

    @property
    def ready(self) -> bool:
        return self.blocking.done

    @property
    def next_deadline_s(self) -> float:
        return 0.0

    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        return []

    def on_tick(self, now_s: float) -> list[Any]:
        return []
