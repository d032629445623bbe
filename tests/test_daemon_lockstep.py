"""The daemon against the SITL in lock-step over in-memory MAVLink links.

The simulation and the daemon share the simulated clock and run in one
thread: a step of one, then a step of the other, so these runs are
deterministic and fast.  The links still carry real encoded MAVLink 2 frames.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.config.loader import load_config
from gcs_planner.app.daemon import Daemon, DaemonOptions
from gcs_planner.app.mission_record import MissionRecord
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.mavlink.mission_job import MissionJob
from gcs_planner.mavlink.vehicle import CommandMachine
from gcs_planner.mavlink.tlog import TlogWriter
from gcs_planner.planning.pipeline import build_plan
from gcs_planner.tracks.feed import TrackIngest
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.sim import Simulation
from sitl.testing import MemoryFeed

ROOT = Path(__file__).resolve().parents[1]




def _rig(*, start: str = "airborne", takeoff: bool = False, tlog: Path | None = None, options: DaemonOptions | None = None,
         sim: Simulation | None = None, feed: MemoryFeed | None = None, regroup_period_s: float = 60.0,
         layout: str | None = None, record: MissionRecord | None = None, shared_hysteresis: float | None = None,
         clearance_m: float | None = None, sensor: str = "legacy", plan_with=build_plan):
    """The daemon and the built-in SITL in lock-step.  ``sensor``: the SITL's GMTI sensor; these tests are about
    planning, uploads and flight, so by default the legacy sensor's scan a second with ids (the whole picture
    from the first seconds); ``test_the_radar_feed_plans_and_flies_the_fleet`` flies the default radar."""
    config = load_config(ROOT / "configs" / "paper.yaml")
    base = config.scenario
    loiter = base.planner.loiter if layout is None else replace(base.planner.loiter, layout=layout)
    if shared_hysteresis is not None:
        loiter = replace(loiter, shared_hysteresis=shared_hysteresis)
    planner = replace(base.planner, regroup_period_s=regroup_period_s, loiter=loiter)
    if clearance_m is not None:
        planner = replace(planner, clearance_m=clearance_m)
    scenario = replace(base, planner=planner)
    if sim is None:
        sitl = config.runtime.sitl
        sim = Simulation(scenario, replace(sitl, start=start, gmti=replace(sitl.gmti, model=sensor)), world=True)
        feed = MemoryFeed()
        sim.add_feed(feed)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    writer = TlogWriter(tlog, lambda: 1.7e9 + sim.now_s) if tlog else None
    fleet = Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0, tlog=writer)
    ingest = TrackIngest(scenario.origin, MultiTargetTracker(config.runtime.tracks.tracker))  # as the daemon builds it
    opts = options or DaemonOptions(takeoff=takeoff)
    daemon = Daemon(scenario, fleet, feed, ingest, options=opts, clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s,
                    record=record, runner=InlinePlanRunner(), planner=plan_with)
    return scenario, sim, daemon, feed, vehicle


def _run(sim: Simulation, daemon: Daemon, seconds: float) -> None:
    for _ in range(int(round(seconds * sim.settings.rate_hz))):
        sim.step()
        daemon.step()


def _assert_flying_their_circles(sim: Simulation, daemon: Daemon) -> None:
    """Every aircraft's last upload verified, in AUTO, on its circle (within 15% of the radius)."""
    truth = sim.truth()
    for i, sysid in enumerate(truth.sysids.tolist()):
        rec = daemon.fleet.vehicles[sysid]
        assert rec.last_upload.startswith("ok") and "verified" in rec.last_upload
        assert truth.modes[i] == "AUTO"
        cx, cy, r, *_ = rec.circle
        assert math.hypot(truth.aircraft_xyz_m[i, 0] - cx, truth.aircraft_xyz_m[i, 1] - cy) == pytest.approx(r, rel=0.15)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory):
    tlog = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    record = MissionRecord(tlog.parent / "missions.json")
    # plans on events only, so that by the end every aircraft has settled on its circle
    scenario, sim, daemon, feed, _ = _rig(tlog=tlog, regroup_period_s=1000.0, record=record)
    _run(sim, daemon, 150.0)
    daemon.fleet.tlog.flush()
    return scenario, sim, daemon, feed, tlog


@pytest.mark.slow
def test_plans_uploads_and_flies_every_aircraft(flown) -> None:
    scenario, sim, daemon, _, _ = flown
    assert daemon.plans >= 1
    _assert_flying_their_circles(sim, daemon)
    # the planner saw the GMTI feed, never ground truth: track ids are the sensor's
    assert daemon.ingest.stats.detections > 1000 and daemon.ingest.stats.malformed == 0
    assert 150 < daemon.track_count() < 300


@pytest.mark.slow
def test_the_radar_feed_plans_and_flies_the_fleet() -> None:
    """The default sensor, the stand-off radar (dwells every 5 s, no ids, no stopped targets), through the
    tracker: the daemon plans from its tracks, uploads, verifies and flies every aircraft onto its circle."""
    scenario, sim, daemon, _, _ = _rig(regroup_period_s=1000.0, sensor="radar")
    assert sim.settings.gmti.model == "radar"
    _run(sim, daemon, 180.0)  # the first tracks confirm after three dwells; re-plans follow the track count
    _assert_flying_their_circles(sim, daemon)
    s = daemon.ingest.stats
    assert s.dwells >= 34 and s.detections > 1500 and s.malformed == 0  # a dwell every 5 s
    ids = daemon.tracker.estimates(sim.now_s).ids
    assert 20 < len(ids) < 300 and (ids >= daemon.tracker.settings.id_base).all()  # the tracker's own ids: the radar has none


def test_tlog_replays_with_pymavlink(flown) -> None:
    *_, tlog = flown
    log = mavutil.mavlink_connection(str(tlog))
    types: set[str] = set()
    n = 0
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        n += 1
        types.add(msg.get_type())
    assert n > 1000
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"} <= types


def test_phase_keeping_airspeeds_reach_the_aircraft(flown) -> None:
    # before the restart test below, which flies the same aircraft on with a ground station of its own
    _, sim, daemon, _, _ = flown
    assert daemon.plan.layout == "shared"
    assert set(daemon.speed_commands) == {1, 2, 3}  # DO_CHANGE_SPEED sent to every aircraft on the shared circle
    truth = sim.truth()
    for i, sysid in enumerate(truth.sysids.tolist()):
        assert sim.autopilots[i].speed_m_s == pytest.approx(daemon.speed_commands[sysid])  # accepted and applied
        assert 20.0 <= daemon.speed_commands[sysid] <= 30.0
    rec = daemon.fleet.vehicles[1]
    assert not any(isinstance(m, CommandMachine) and not m.done for m in rec.machines)  # acknowledged


def test_restarted_daemon_keeps_missions_that_match(flown) -> None:
    scenario, sim, old, feed, _ = flown
    flown_circles = {s: r.circle for s, r in old.fleet.vehicles.items()}
    # a new ground station on the same aircraft, tolerant of any circle move: it must adopt, not upload
    opts = DaemonOptions(circle_tolerance_m=1e9)
    # the circle's radius must stay: a hysteresis of 1 keeps the circle the fleet flies (the next test says why)
    _, _, new, _, _ = _rig(sim=sim, feed=feed, options=opts, record=MissionRecord(old.record.path), shared_hysteresis=1.0)
    jobs_before = {s: r.job for s, r in new.fleet.vehicles.items()}
    _run(sim, new, 20.0)
    assert new.plans >= 1
    for sysid, rec in new.fleet.vehicles.items():
        assert rec.onboard_mission is not None
        assert rec.job is jobs_before.get(sysid) is None, "nothing uploaded: the aircraft already fly the plan"
        cx, cy, r, d, *_ = rec.uploaded_key
        ox, oy, orr, od, *_ = flown_circles[sysid]
        assert math.hypot(cx - ox, cy - oy) < 2.0 and r == pytest.approx(orr, abs=1.0) and d == od


def test_restarted_daemon_keeps_the_shared_circle_its_fleet_flies(flown) -> None:
    _, sim, old, feed, _ = flown
    assert old.plan.layout == "shared"
    flown_circles = {r.circle[:4] for r in old.fleet.vehicles.values()}  # each on its own altitude layer
    assert len(flown_circles) == 1
    # no tolerance at all: only keeping the very circle (the layout's hysteresis) avoids an upload. The targets
    # have moved on since the first plan (they flee the cameras as pointed), so how much better a new circle would
    # be is the world's business: a hysteresis of 1 keeps any circle the fleet flies, if the layout is told of it
    _, _, new, _, _ = _rig(sim=sim, feed=feed, options=DaemonOptions(circle_tolerance_m=0.0), record=MissionRecord(old.record.path),
                           shared_hysteresis=1.0)
    _run(sim, new, 20.0)
    assert new.plans >= 1 and new.plan.layout == "shared"
    assert all(r.job is None for r in new.fleet.vehicles.values())
    [(fx, fy, fr, fd)] = flown_circles
    for r in new.fleet.vehicles.values():  # as read back from the aircraft (degE7: about a centimetre)
        (cx, cy, cr, cd, *_) = r.circle
        assert math.hypot(cx - fx, cy - fy) < 0.05 and cr == pytest.approx(fr, abs=0.5) and cd == fd


def test_restarted_daemon_uploads_when_the_plan_differs(flown) -> None:
    _, sim, old, feed, _ = flown
    # the restarted ground station is configured for one circle per group: a different plan
    _, _, new, _, _ = _rig(sim=sim, feed=feed, options=DaemonOptions(circle_tolerance_m=0.0), layout="groups",
                           record=MissionRecord(old.record.path))
    _run(sim, new, 20.0)
    assert new.plan.layout == "groups"
    # every aircraft gets its new mission, but one the plan refuses for separation (it says so)
    refused = {s for s, r in new.fleet.vehicles.items() if s not in new.plan.missions}
    assert all(isinstance(r.job, MissionJob) for s, r in new.fleet.vehicles.items() if s not in refused)
    assert len(refused) <= 1 and all(any(f"no mission uploaded to vehicle {s}" in w for w in new.plan.warnings) for s in refused)


def test_aircraft_on_the_ground_are_left_alone_without_takeoff() -> None:
    _, sim, daemon, _, _ = _rig(start="ground")
    _run(sim, daemon, 30.0)
    assert daemon.plans == 0
    assert all(r.job is None for r in daemon.fleet.vehicles.values())
    truth = sim.truth()
    assert not truth.armed.any() and (truth.aircraft_xyz_m[:, 2] < 5).all()


@pytest.mark.slow
def test_takeoff_arms_and_climbs_into_the_mission() -> None:
    scenario, sim, daemon, _, _ = _rig(start="ground", takeoff=True)
    _run(sim, daemon, 20.0)
    first_jobs = {s: r.job for s, r in daemon.fleet.vehicles.items()}
    for job in first_jobs.values():
        assert job.done and job.result.ok and job.arm
        assert job.items[1].command == M.MAV_CMD_NAV_TAKEOFF  # after ArduPilot's home item
    _run(sim, daemon, 70.0)
    truth = sim.truth()
    assert truth.armed.all()
    assert (truth.aircraft_xyz_m[:, 2] > 50).all()
    assert all(m == "AUTO" for m in truth.modes)


@pytest.mark.slow
def test_other_vehicle_types_are_listed_and_left_alone() -> None:
    _, sim, daemon, _, vehicle = _rig()
    quad = M.MAVLink(None, srcSystem=42, srcComponent=1)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, 4, 3)
    for _ in range(40):
        vehicle.write(hb.pack(quad))
        _run(sim, daemon, 1.0)
    rec = daemon.fleet.vehicles[42]
    assert not rec.planned
    assert 42 not in {a.vehicle_id for a in daemon.plan.assignment.assignments}
    assert rec.job is None
    assert any(r.sysid == 42 and not r.planned for r in daemon.status())


def test_malformed_feed_lines_cost_nothing_else() -> None:
    _, sim, daemon, feed, _ = _rig()
    _run(sim, daemon, 10.0)
    good = daemon.track_count()
    for k in range(200):
        feed.lines.append((b'{"v": 1, "kind": "detection", "lat_deg": "north"}', "127.0.0.1:9"))
        feed.lines.append((bytes([k % 256]) * 40, "127.0.0.1:9"))
    _run(sim, daemon, 10.0)
    assert daemon.ingest.stats.malformed == 400
    assert daemon.track_count() >= 0.8 * good
    assert daemon.plans >= 1 and daemon.plan_errors == 0


@pytest.mark.slow
def test_signed_fleet_flies_for_the_keyed_ground_station_only() -> None:
    from gcs_planner.mavlink.signing import SignatureVerifier, SigningPolicy, parse_key

    key = parse_key("a5" * 32)
    _, sim, daemon, _, _ = _rig()
    sim.enable_signing(key)
    verifier = SignatureVerifier(key, wall_clock=lambda: 1.7e9 + sim.now_s)
    daemon.fleet.links[0].enable_signing(SigningPolicy(key=key, require=True), verifier=verifier)
    _run(sim, daemon, 40.0)
    assert daemon.plans >= 1
    assert all(r.last_upload.startswith("ok") for r in daemon.fleet.vehicles.values())
    assert all(m == "AUTO" for m in sim.truth().modes)


def test_unsigned_ground_station_cannot_fly_a_signed_fleet() -> None:
    from gcs_planner.mavlink.signing import parse_key

    _, sim, daemon, _, _ = _rig()
    sim.enable_signing(parse_key("5a" * 32))
    _run(sim, daemon, 40.0)
    # it sees the aircraft (heartbeats and reads are allowed) but every upload is refused
    assert daemon.fleet.vehicles and all(not r.last_upload.startswith("ok") for r in daemon.fleet.vehicles.values())
    assert all(m != "AUTO" for m in sim.truth().modes)


@pytest.mark.slow
def test_rebooted_aircraft_gets_its_mission_again() -> None:
    """The aircraft restart: a fresh simulation (boot time from zero, no mission) on the same link."""
    scenario, sim, daemon, feed, vehicle = _rig(regroup_period_s=1000.0)
    _run(sim, daemon, 40.0)
    assert all(r.last_upload.startswith("ok") for r in daemon.fleet.vehicles.values())
    jobs = {s: r.job for s, r in daemon.fleet.vehicles.items()}
    rebooted = Simulation(scenario, sim.settings, world=True)
    rebooted.add_feed(feed)
    rebooted.attach(vehicle)
    t0 = sim.now_s
    daemon.clock = daemon.protocol_clock = lambda: t0 + rebooted.now_s
    _run(rebooted, daemon, 30.0)
    for sysid, rec in daemon.fleet.vehicles.items():
        assert rec.telemetry.reboots == 1
        assert rec.job is not jobs[sysid] and rec.last_upload.startswith("ok"), "uploaded again after the reboot"
    assert all(m == "AUTO" for m in rebooted.truth().modes)


def _run_plans(sim: Simulation, daemon: Daemon, plans: int, limit_s: float = 120.0) -> None:
    end = sim.now_s + limit_s
    while daemon.plans < plans and sim.now_s < end:
        _run(sim, daemon, 0.5)
    assert daemon.plans >= plans


@pytest.mark.slow
def test_geofence_clipping_is_logged_once_while_it_persists_and_again_when_it_returns(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from gcs_planner.app.daemon import warning_key
    from gcs_planner.planning.geofence import Geofence

    scenario, sim, daemon, _, _ = _rig(regroup_period_s=10.0)
    # the bare area as the fence: every radius-200 circle must move to fit the 500 m wide area
    fence = Geofence.from_area(scenario.area, grow_m=0.0, alt_min_m=30.0, alt_max_m=120.0, margin_m=10.0)
    fenced, open_sky = replace(daemon.scenario, geofence=fence), daemon.scenario
    seen: list[set[str]] = []  # the warning keys of every plan

    def plans(n: int) -> None:
        while daemon.plans < n:
            before = daemon.plans
            _run_plans(sim, daemon, before + 1)
            seen.append({warning_key(w) for w in daemon.plan.warnings})

    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    daemon.scenario = fenced
    plans(3)
    phase1 = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan_warning"]
    clip = "group 0: loiter circle of group 0 moved # m from (#) to (#) m to stay inside the geofence"
    assert all(clip in keys for keys in seen), "the clipping persists over the three fenced plans"
    clip_records = [r for r in phase1 if warning_key(r.fields["warning"]) == clip]
    assert len(clip_records) == 1 and clip_records[0].levelno == logging.WARNING  # once, not once per plan
    assert clip_records[0].getMessage().startswith("plan 1: group 0: loiter circle of group 0 moved ")
    keys1 = [warning_key(r.fields["warning"]) for r in phase1]
    # logged once while it persists: again only when it came back after a plan without it
    for key in set(keys1):
        present = [key in keys for keys in seen]
        returns = sum(1 for i, p in enumerate(present) if p and (i == 0 or not present[i - 1]))
        assert keys1.count(key) == returns, (key, keys1.count(key), present)
    # a transition re-planned to stay inside the fence: a WARNING too, and no waypoint dropped (the path judged is flown)
    moved = [r for r in phase1 if "transition planned to another join point of its circle to stay inside the geofence"
             in r.fields["warning"]]
    assert moved and all(r.levelno == logging.WARNING for r in moved)
    assert not any("dropped" in r.fields["warning"] for r in phase1)
    assert daemon.active_warnings.get(clip, "").startswith("group 0: loiter circle of group 0 moved")  # the live status

    caplog.clear()
    daemon.scenario = open_sky
    plans(5)
    assert clip not in seen[-1]
    cleared = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan_warning_cleared"]
    assert [r.levelno for r in cleared if warning_key(r.fields["warning"]) == clip] == [logging.INFO]
    assert clip not in daemon.active_warnings

    caplog.clear()
    daemon.scenario = fenced
    plans(6)
    assert clip in seen[-1]
    again = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan_warning"
             and warning_key(r.fields["warning"]) == clip]
    assert len(again) == 1 and again[0].levelno == logging.WARNING and again[0].getMessage().startswith("plan 6: ")


# ---------------------------------------------------------------------------- take over, link loss (issue 14)


def _operator_flies_a_loiter(scenario, sim: Simulation, sysid: int = 1) -> list:
    """Another ground station uploads takeoff-less 'waypoint, then a 150 m loiter' to ``sysid`` and puts it in AUTO."""
    from sitl.testing import LockstepGcs, loiter_mission

    op, op_vehicle = MemoryLink.pair(a_system=250, b_system=sysid)
    sim.attach(op_vehicle)
    gcs = LockstepGcs(sim, op, target_system=sysid)
    items = loiter_mission(scenario.origin, sysid, (0.0, 600.0), -150.0, 100.0, waypoint_m=(0.0, 300.0))
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(10) == M.MAV_RESULT_ACCEPTED  # ArduPlane AUTO
    return items


def _log_lines(caplog: pytest.LogCaptureFixture, text: str) -> list:
    return [r for r in caplog.records if text in r.getMessage()]


@pytest.mark.slow
def test_an_operators_mission_found_at_start_is_replaced_and_logged(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    scenario, sim, daemon, _, _ = _rig(regroup_period_s=1000.0)
    _operator_flies_a_loiter(scenario, sim)
    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    _run(sim, daemon, 25.0)
    [line] = _log_lines(caplog, "replacing the operator's mission")
    assert line.levelno == logging.WARNING and line.getMessage() == "sys 1: replacing the operator's mission of 3 items"
    job = daemon.fleet.vehicles[1].job
    assert isinstance(job, MissionJob) and job.result.ok and job.result.verified
    assert daemon.record.match(1, job.items, skip_home=True) is not None  # recorded as ours from now on
    assert all(daemon.fleet.vehicles[s].job.result.ok for s in (2, 3))  # found with no mission: uploaded, nothing replaced


@pytest.mark.slow
def test_take_over_off_leaves_an_operators_aircraft_alone(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from sitl.testing import LockstepGcs

    scenario, sim, daemon, _, _ = _rig(regroup_period_s=1000.0, options=DaemonOptions(take_over=False))
    items = _operator_flies_a_loiter(scenario, sim)
    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    _run(sim, daemon, 25.0)
    [line] = _log_lines(caplog, "operator's mission")
    assert line.levelno == logging.WARNING
    assert line.getMessage() == "sys 1: flies the operator's mission of 3 items; left alone, not planned for (daemon.take_over: false)"
    rec = daemon.fleet.vehicles[1]
    assert rec.job is None and rec.last_upload.startswith("left alone")
    assert daemon.plans >= 1 and 1 not in {a.vehicle_id for a in daemon.plan.assignment.assignments}
    assert all(daemon.fleet.vehicles[s].job.result.ok for s in (2, 3))
    # the aircraft still holds and flies the operator's mission
    op, op_vehicle = MemoryLink.pair(a_system=251, b_system=1)
    sim.attach(op_vehicle)
    onboard = LockstepGcs(sim, op, target_system=1).download()
    assert [(m.command, m.x, m.y, m.param3) for m in onboard[1:]] == [(m.command, m.x, m.y, m.param3) for m in items[1:]]
    i = sim.truth().sysids.tolist().index(1)
    assert sim.truth().modes[i] == "AUTO"


class _Silenceable:
    """The ground station's link with a switch: silenced, nothing goes through either way (a radio outage)."""

    def __init__(self, link: MemoryLink) -> None:
        self.link = link
        self.silent = False

    def send(self, msg) -> None:
        if not self.silent:
            self.link.send(msg)

    def recv(self, timeout_s: float = 0.0):
        msg = self.link.recv(timeout_s)
        return None if self.silent else msg

    def close(self) -> None:
        self.link.close()


@pytest.mark.slow
def test_a_link_silenced_for_10_s_is_lost_then_recovered_without_a_second_upload(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    # no clearance over buildings: every aircraft takes its own layer in the first plan (with one, a transition
    # over a tall building keeps an aircraft high until it joins, and the next plan, the recovery's here, brings
    # it down to a layer of its own: an upload for a reason of its own)
    scenario, sim, daemon, _, _ = _rig(regroup_period_s=1000.0, clearance_m=0.0)
    link = daemon.fleet.links[0] = _Silenceable(daemon.fleet.links[0])
    _run(sim, daemon, 25.0)
    jobs = {s: r.job for s, r in daemon.fleet.vehicles.items()}
    assert all(j is not None and j.result.ok for j in jobs.values())
    uploads, circles = len(daemon.upload_times_s), {s: r.circle for s, r in daemon.fleet.vehicles.items()}
    caplog.set_level(logging.INFO, logger="gcs_planner")
    before = [(ap.items, ap.current) for ap in sim.autopilots]
    link.silent = True
    _run(sim, daemon, 10.0)
    assert all(r.lost for r in daemon.fleet.vehicles.values())
    assert sorted(r.getMessage().split(" lost")[0] for r in _log_lines(caplog, " lost: no heartbeat")) == ["sys 1", "sys 2", "sys 3"]
    truth = sim.truth()
    assert all(m == "AUTO" for m in truth.modes)  # the aircraft fly on, on their own
    link.silent = False
    _run(sim, daemon, 10.0)
    assert not any(r.lost for r in daemon.fleet.vehicles.values())
    assert sorted(r.getMessage() for r in caplog.records if r.getMessage().endswith(" recovered")) == [
        "sys 1 recovered", "sys 2 recovered", "sys 3 recovered"]
    assert len(daemon.upload_times_s) == uploads and all(daemon.fleet.vehicles[s].job is j for s, j in jobs.items()), \
        "nothing uploaded again: the missions did not change"
    truth = sim.truth()
    on_circle = 0
    for i, sysid in enumerate(truth.sysids.tolist()):  # the same mission, flown on: towards or on the circle given
        items, current = before[i]
        ap = sim.autopilots[i]
        assert ap.items is items and ap.current >= current and truth.modes[i] == "AUTO"
        if ap.current == len(ap.items):  # the loiter (after home): on it
            cx, cy, r, *_ = circles[sysid]
            assert abs(math.hypot(truth.aircraft_xyz_m[i, 0] - cx, truth.aircraft_xyz_m[i, 1] - cy) - r) < 0.15 * r
            on_circle += 1
    assert on_circle >= 1


@pytest.mark.slow
def test_a_planning_error_is_logged_and_the_daemon_plans_on(caplog: pytest.LogCaptureFixture) -> None:
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")
        return build_plan(*args, **kwargs)

    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    _, sim, daemon, _, _ = _rig(regroup_period_s=5.0, plan_with=flaky)
    _run(sim, daemon, 12.0)
    [line] = _log_lines(caplog, "planning failed")
    assert line.levelno == logging.ERROR and line.getMessage().endswith("): RuntimeError: boom")
    assert daemon.plan_errors == 1 and daemon.plans >= 1  # the next one (the period) planned and uploaded
    assert all(isinstance(r.job, MissionJob) for r in daemon.fleet.vehicles.values())


@pytest.mark.slow
def test_an_aircraft_lost_while_its_plan_is_computed_is_not_uploaded_to(caplog: pytest.LogCaptureFixture) -> None:
    """Found lost while the planner ran (here: inside the planner, the inline runner's only 'meanwhile'): the plan is
    applied to the others, and the loss asks for the plan that leaves it out."""
    seen: list[Daemon] = []

    def losing(*args, **kwargs):
        if not seen[0].plans:
            seen[0].fleet.vehicles[2].lost = True  # as Fleet.tick marks it
        return build_plan(*args, **kwargs)

    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    _, sim, daemon, _, _ = _rig(plan_with=losing)
    seen.append(daemon)
    while daemon.plans == 0 and sim.now_s < 10.0:
        sim.step()
        daemon.step()
    assert daemon.plans == 1 and 2 in {a.vehicle_id for a in daemon.plan.assignment.assignments}  # planned with it
    [line] = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan_stale"]
    assert line.fields["sysid"] == 2 and line.getMessage().startswith("sys 2: no longer ready since plan 1 began")
    jobs = {s: r.job for s, r in daemon.fleet.vehicles.items()}
    assert jobs[2] is None and isinstance(jobs[1], MissionJob) and isinstance(jobs[3], MissionJob)
    [plan_line] = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "plan"]
    assert plan_line.fields["uploads"] == 2
