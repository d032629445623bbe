"""The ground-station daemon: discover aircraft, ingest tracks, re-plan, upload.

One loop, one thread.  Each :meth:`Daemon.step` reads every MAVLink link and
the track feed (bounded, never blocking), advances every protocol machine,
and when a plan is due builds one with the same
:func:`~gcs_planner.planning.pipeline.build_plan` as ``gcs-planner plan``,
then starts a :class:`~gcs_planner.mavlink.mission_job.MissionJob` for every
aircraft whose mission changed.

A plan is due every ``planner.regroup_period_s`` and on events: a vehicle
joins, is lost, recovers or reboots, or the number of tracks changes by more
than ``daemon.replan_track_change`` (as a fraction) since the last plan.  A
mission counts as changed when the aircraft's loiter circle moves by more than
``daemon.circle_tolerance_m`` or changes radius or direction, or when the
aircraft has no verified mission of ours: an aircraft already loitering where
the new plan wants it is left alone.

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

__all__ = ["Daemon", "DaemonOptions", "VehicleStatus", "warning_key"]

import logging
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..mavlink.fleet import Fleet, FleetEvent, VehicleRecord
from ..geo import enu_to_geodetic, geodetic_to_enu
from ..mav_enums import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
from ..mavlink.mission_job import MissionJob
from ..mavlink.mission_protocol import DownloadMachine, RetryPolicy
from ..mavlink.vehicle import CommandMachine
from ..model import Plan, VehicleState
from ..scenario import Scenario
from ..planning.geofence import check_mission
from ..planning.missions import MissionItem, first_item_ahead, loiter_changed, loiter_key
from ..planning.phasing import SPEED_STEP_M_S, plan_speeds
from ..planning.pipeline import PlanningContext, build_plan
from ..text import group_label, num
from ..tracks.feed import TrackIngest, TrackSource
from ..tracks.table import TrackTable

_log = logging.getLogger("gcs_planner.app.daemon")

_PHASE_PERIOD_S = 1.0  # phase keeping runs once a second (daemon clock)

# a number, and the word before it when that word makes the number an identity (vehicle 3, group 2, sys 1)
_NUMBER = re.compile(r"(\b(?:vehicles?|groups?|sys|sysid|and)\s+)?([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)")
_NUMBER_LIST = re.compile(r"#(?:\s*,\s*#)*(?:\s*\.\.\.)?")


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
    ) -> None:
        self.scenario = scenario
        self.fleet = fleet
        self.source = source
        self.ingest = ingest
        self.table: TrackTable = ingest.table
        self.options = options
        self.clock = clock
        self.protocol_clock = protocol_clock
        self.plan_out = plan_out
        self.plan_writer = plan_writer
        self.context = PlanningContext.from_scenario(scenario)
        self.plan: Plan | None = None
        self.plans = 0
        self.plan_errors = 0
        self._next_plan = -math.inf
        self._last_plan_at = -math.inf
        self._tracks_at_plan = 0
        self._pending_event: str | None = "start"
        self.upload_times_s: list[float] = []
        self.speed_commands: dict[int, float] = {}  # last airspeed demand sent per sysid (phase keeping)
        self._next_phase_s = -math.inf
        self.active_warnings: dict[str, str] = {}  # warning_key -> latest text, of the last plan (status)
        self._warning_since: dict[str, int] = {}  # warning_key -> the plan it appeared in

    # ------------------------------------------------------------------ loop

    def step(self) -> None:
        """One pass: links, tracks, machines, and a plan when one is due."""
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
            if lines:
                self.ingest.feed(lines, now)
        for ev in self.fleet.tick(pnow):
            self._on_event(ev)
        self._finish_jobs(pnow)
        self.table.prune(now)
        if self._plan_due(now):
            self._plan(now, pnow)
        if now >= self._next_phase_s:
            self._next_phase_s = now + _PHASE_PERIOD_S
            self._keep_phases(pnow)

    def _keep_phases(self, pnow: float) -> None:
        """Phase keeping on shared circles: DO_CHANGE_SPEED where the demand moved by a step."""
        if self.plan is None:
            return
        pairs = [(rec, vs) for rec, vs in self.vehicle_states() if rec.job is None or rec.job.done]
        by_id = {rec.sysid: rec for rec, _ in pairs}
        speeds = plan_speeds(self.plan, {vs.id: vs.position_m for _, vs in pairs}, {vs.id: vs.course_rad for _, vs in pairs},
                             airframe=self.scenario.airframe, settings=self.scenario.planner.loiter)
        for sysid, v in speeds.items():
            rec = by_id.get(sysid)
            if rec is None or abs(self.speed_commands.get(sysid, math.inf) - v) < SPEED_STEP_M_S:
                continue
            self.speed_commands[sysid] = v
            cmd = CommandMachine(
                MAV_CMD_DO_CHANGE_SPEED, (0.0, v, -1.0, 0.0, 0.0, 0.0, 0.0), target_system=sysid,
                target_component=rec.telemetry.compid, own_system=self.fleet.own_sysid, rtt=rec.rtt,
            )
            rec.machines.append(cmd)
            self.fleet.send_to(rec, cmd.start(pnow))
            _log.debug("sys %d: airspeed %.1f m/s (phase keeping)", sysid, v)

    def run(self, should_stop: Callable[[], bool], *, idle_s: float = 0.005, on_step: Callable[[], None] | None = None) -> None:
        """Step until ``should_stop()``; sleeps ``idle_s`` between passes."""
        while not should_stop():
            self.step()
            if on_step is not None:
                on_step()
            time.sleep(idle_s)

    def shutdown(self, *, grace_s: float = 5.0) -> None:
        """Finish uploads in progress (at most ``grace_s``), abandon the rest.

        Aircraft keep whatever mission they have; nothing is disarmed.
        """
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

    # ------------------------------------------------------------------ events

    def _on_event(self, ev: FleetEvent) -> None:
        rec = self.fleet.vehicles.get(ev.sysid)
        if ev.kind == "mission_downloaded" and rec is not None:
            self._adopt_onboard(rec)
            return
        if ev.kind == "lost" and not self.options.replan_on_loss:
            return
        self._pending_event = f"sys {ev.sysid} {ev.kind}"

    def _adopt_onboard(self, rec: VehicleRecord) -> None:
        """A downloaded mission that ends in our kind of loiter counts as uploaded."""
        items = rec.onboard_mission or ()
        loiters = [it for it in items if it.command == MAV_CMD_NAV_LOITER_UNLIM]
        if not loiters:
            return
        lo = loiters[-1]
        o = self.scenario.origin
        e, n, _ = geodetic_to_enu(lo.x * 1e-7, lo.y * 1e-7, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        rec.circle = (float(e), float(n), abs(lo.param3), "cw" if lo.param3 > 0 else "ccw")
        rec.uploaded_key = rec.circle
        _log.info("sys %d already flies a loiter at (%s) r %.0f m", rec.sysid, f"{num(e)}, {num(n)}", abs(lo.param3))

    # ------------------------------------------------------------------ planning

    def _plan_due(self, now: float) -> bool:
        if now >= self._next_plan:
            return True
        if self._pending_event is None and self.options.replan_track_change > 0:
            n = len(self.table)
            base = max(self._tracks_at_plan, 1)
            if abs(n - self._tracks_at_plan) / base > self.options.replan_track_change:
                self._pending_event = f"track count {self._tracks_at_plan} -> {n}"
        return self._pending_event is not None and now - self._last_plan_at >= self.options.min_replan_interval_s

    def vehicle_states(self) -> list[tuple[VehicleRecord, VehicleState]]:
        """The aircraft to plan for, as the planner sees them (ENU)."""
        out = []
        o = self.scenario.origin
        a = self.scenario.airframe
        for rec in sorted(self.fleet.vehicles.values(), key=lambda r: r.sysid):
            snap = rec.telemetry.snapshot()
            if rec.lost or not snap.fixed_wing or not snap.position_valid:
                continue
            if any(isinstance(m, DownloadMachine) for m in rec.machines):
                continue  # reading the mission it already flies: one transfer at a time
            airborne = snap.armed and snap.alt_rel_m > self.options.airborne_alt_m
            if not airborne and not self.options.takeoff:
                continue
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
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
                    ),
                )
            )
        return out

    def _plan(self, now: float, pnow: float) -> None:
        reason = self._pending_event or "period"
        self._pending_event = None
        self._last_plan_at = now
        self._next_plan = now + self.scenario.planner.regroup_period_s
        pairs = self.vehicle_states()
        if not pairs:
            grounded = sum(1 for r in self.fleet.vehicles.values() if not r.lost and r.telemetry.snapshot().fixed_wing)
            hint = f"; {grounded} on the ground or without a fix (--takeoff flies those on the ground)" if grounded else ""
            _log.info("plan skipped (%s): no aircraft ready (airborne with a position fix)%s", reason, hint)
            self._next_plan = now + min(5.0, self.scenario.planner.regroup_period_s)
            return
        tracks = self.table.tracks(now)
        self._tracks_at_plan = len(tracks)
        rng = np.random.default_rng([self.scenario.planner.seed, self.plans])
        flown = {rec.circle for rec, _ in pairs}
        flown_shared = next(iter(flown)) if self.plan is None and len(pairs) > 1 and len(flown) == 1 else None
        try:
            plan = build_plan(
                tracks,
                [v for _, v in pairs],
                self.scenario,
                rng=rng,
                clock=time.perf_counter,
                context=self.context,
                previous=self.plan,
                flown_shared=flown_shared,
            )
        except Exception as exc:  # noqa: BLE001 - a running daemon keeps running; the error is logged
            self.plan_errors += 1
            _log.error("planning failed (%s): %s: %s", reason, type(exc).__name__, exc)
            return
        self.plan = plan
        self.plans += 1
        uploads = 0
        upload_warnings: list[str] = []
        by_vehicle = plan.assignment.by_vehicle() if plan.assignment else {}
        circles = {c.group: c for c in plan.circles}
        for rec, vs in pairs:
            a = by_vehicle.get(rec.sysid)
            if a is None:
                continue
            c = circles[a.group_id]
            rec.assigned_group = a.group_id
            key = loiter_key(c)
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
            self._start_job(rec, items, key, pnow)
            uploads += 1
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
        airborne = snap.armed and snap.alt_rel_m > self.options.airborne_alt_m
        if self.options.takeoff and not airborne:
            at = 1 if vs.flavour == "ardupilot" else 0
            lat, lon, _ = enu_to_geodetic(vs.position_m[0], vs.position_m[1], 0.0, lat0_deg=self.scenario.origin.lat_deg,
                                          lon0_deg=self.scenario.origin.lon_deg, alt0_m=self.scenario.origin.alt_m)
            takeoff = MissionItem(seq=at, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=MAV_CMD_NAV_TAKEOFF, current=0,
                                  autocontinue=1, param1=15.0, param2=0.0, param3=0.0, param4=0.0,
                                  x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)), z=float(self.scenario.airframe.altitude_m))
            out.insert(at, takeoff)
            out = [replace(it, seq=i) for i, it in enumerate(out)]
        return out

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
        rec.job = job
        rec.last_upload = "uploading"
        self.fleet.send_to(rec, job.start(pnow))

    def _item_ahead(self, rec: VehicleRecord, items: list[MissionItem], first_seq: int) -> Callable[[], int]:
        """The MissionJob's ``pick_first``: the first transition item still ahead of the aircraft now."""
        o = self.scenario.origin

        def pick() -> int:
            snap = rec.telemetry.snapshot()
            if not snap.position_valid or snap.ground_speed_m_s <= 1.0:
                return first_seq  # no course to judge by
            e, n, _ = geodetic_to_enu(snap.lat_deg, snap.lon_deg, 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
            a = self.scenario.airframe
            # turn_radius_min_m is the radius at the top speed; at a fixed bank limit it scales with v^2
            v = min(max(snap.ground_speed_m_s, a.speed_min_m_s), a.speed_max_m_s)
            return first_item_ahead(items, o, (float(e), float(n)), snap.course_rad,
                                    turn_radius_m=a.turn_radius_min_m * (v / a.speed_max_m_s) ** 2, first_seq=first_seq)

        return pick

    def _finish_jobs(self, pnow: float) -> None:
        for rec in self.fleet.vehicles.values():
            for d in [m for m in rec.machines if isinstance(m, _Deferred) and m.ready]:
                rec.machines.remove(d)
                rec.job = d.job
                self.fleet.send_to(rec, d.job.start(pnow))
            job = rec.job
            if job is None or not job.done or job.reported:
                continue
            job.reported = True
            res = job.result
            assert res is not None
            if res.ok:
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
            rows.append(
                VehicleStatus(sysid=rec.sysid, link=rec.link_index, flavour=snap.flavour, mode=snap.mode, armed=snap.armed,
                              lost=rec.lost, planned=snap.fixed_wing, position_m=pos, group=rec.assigned_group,
                              circle_distance_m=dist, last_upload=rec.last_upload)
            )
        return rows

    def summary(self) -> dict[str, Any]:
        return {
            "plans": self.plans,
            "plan_errors": self.plan_errors,
            "tracks": len(self.table),
            "feed": {k: getattr(self.ingest.stats, k) for k in self.ingest.stats.__slots__},
            "uploads": len(self.upload_times_s),
        }


def _group_word(group: int) -> str:
    """``g3``, ``shared``, ``idle`` (the plan log line's assignments)."""
    label = group_label(group)
    return f"g{label}" if label.lstrip("-").isdigit() else label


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
