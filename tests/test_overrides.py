"""Operator overrides: the state machine alone, the control requests, and the daemon against the built-in SITL.

The scenarios fly the daemon and the SITL in lock-step (``test_daemon_lockstep``'s rig) with a second
ground station on a link of its own to the same aircraft (system id 254): it changes a mode, gives the
aircraft back, uploads a mission of its own; an operator on the page sets aside and releases.
"""

from __future__ import annotations

import logging
from concurrent.futures import Future

import pytest

from gcs_planner.app.controls import ControlQueue, ControlRequest
from gcs_planner.app.overrides import OverrideWatch, Seen, mission_command
from gcs_planner.errors import ControlError
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.mavlink.mission_protocol import UploadMachine
from gcs_planner.mavlink.vehicle import CommandMachine, set_mode_command
from gcs_planner.planning.missions import MissionItem

from test_daemon_lockstep import _rig, _run


def _seen(mode: str = "AUTO", *, armed: bool = True, ours: bool = True, busy: bool = False, total: int = 6,
          mission_id: int = 0, reports: int = 0) -> Seen:
    return Seen(mode=mode, armed=armed, ours=ours, busy=busy, mission_total=total, mission_id=mission_id,
                mission_reports=reports)


# ---------------------------------------------------------------- the state machine


def test_a_mode_change_while_flying_ours_sets_it_aside_and_a_return_on_ours_releases_it() -> None:
    w = OverrideWatch()
    assert w.observe(1, _seen(reports=1), 0.0) is None  # flying ours: learnt
    v = w.observe(1, _seen("LOITER", reports=2), 1.0)
    assert v is not None and v.kind == "set_aside" and "LOITER" in v.why
    w.set_aside(1, "operator")
    assert w.observe(1, _seen("LOITER", reports=3), 2.0) is None  # still the operator's
    check = w.observe(1, _seen("AUTO", reports=4), 3.0)
    assert check is not None and check.kind == "check"
    assert w.observe(1, _seen("AUTO", reports=5), 3.2) is None  # one download at a time
    done = w.downloaded(1, ours=True)
    assert done is not None and done.kind == "release"


def test_modes_the_planner_itself_sets_are_not_overrides() -> None:
    w = OverrideWatch()
    # on the ground, during our own upload and mode change, before it ever flew our mission: nothing
    assert w.observe(1, _seen("MANUAL", armed=False), 0.0) is None
    assert w.observe(1, _seen("LOITER", ours=False), 1.0) is None
    assert w.observe(1, _seen("LOITER", busy=True), 2.0) is None
    assert w.observe(1, _seen("AUTO", busy=True), 3.0) is None
    assert w.observe(1, _seen("AUTO", reports=1), 4.0) is None
    # PX4 names its mission mode AUTO.MISSION
    assert w.observe(2, _seen("AUTO.MISSION", reports=1), 0.0) is None
    assert w.observe(2, _seen("AUTO.MISSION", reports=2), 1.0) is None
    assert w.observe(2, _seen("AUTO.LOITER", reports=3), 2.0).kind == "set_aside"


def test_another_mission_in_auto_stays_aside_until_the_page_releases_it() -> None:
    w = OverrideWatch()
    w.observe(1, _seen(reports=1, total=6), 0.0)
    w.observe(1, _seen(reports=2, total=6), 1.0)  # the count it reports while flying ours
    assert w.observe(1, _seen(reports=3, total=9), 2.0) is None  # once could be a glitch
    v = w.observe(1, _seen(reports=4, total=9), 3.0)
    assert v is not None and v.kind == "set_aside" and "9 items" in v.why
    w.set_aside(1, "operator")
    assert w.observe(1, _seen(reports=5, total=9), 3.2).kind == "check"
    assert w.downloaded(1, ours=False).kind == "foreign"
    assert w.observe(1, _seen(reports=6, total=9), 4.0) is None  # told once, not read again while it stays in AUTO
    w.release(1)  # from the page
    assert w.aside_by(1) is None


def test_a_changed_mission_id_is_a_changed_mission() -> None:
    w = OverrideWatch()
    w.observe(1, _seen(reports=1, mission_id=77), 0.0)
    w.observe(1, _seen(reports=2, mission_id=77), 1.0)
    w.observe(1, _seen(reports=3, mission_id=78), 2.0)
    assert w.observe(1, _seen(reports=4, mission_id=78), 3.0).kind == "set_aside"


def test_a_mission_written_on_the_forward_link_sets_it_aside_and_is_read_after_its_upload() -> None:
    assert mission_command("MISSION_COUNT from udp:127.0.0.1:14550")
    assert not mission_command("COMMAND_LONG DO_SET_MODE from tcpin:0.0.0.0:5760")
    w = OverrideWatch()
    w.observe(1, _seen(reports=1), 0.0)
    assert w.operator_command(1, "COMMAND_LONG DO_SET_MODE from x", 0.5) is None  # seen in the heartbeat instead
    v = w.operator_command(1, "MISSION_COUNT from udp:127.0.0.1:14550", 1.0)
    assert v is not None and v.kind == "set_aside" and "MISSION_COUNT" in v.why
    w.set_aside(1, "operator")
    assert w.observe(1, _seen(reports=2), 2.0) is None  # its upload is still going on
    assert w.observe(1, _seen(reports=3), 6.5).kind == "check"


def test_set_aside_from_the_page_is_released_only_from_the_page() -> None:
    w = OverrideWatch()
    w.observe(1, _seen(reports=1), 0.0)
    w.set_aside(1, "control")
    for t, mode in enumerate(("LOITER", "AUTO", "AUTO", "RTL")):
        assert w.observe(1, _seen(mode, reports=t + 2), float(t)) is None
    assert w.downloaded(1, ours=True) is None
    w.release(1)
    assert w.observe(1, _seen(reports=9), 9.0) is None


# ---------------------------------------------------------------- control requests


@pytest.mark.parametrize(("doc", "field"), [
    ([], "JSON object"), ({"action": "fly"}, "action"), ({"action": "set_aside"}, "sysid"),
    ({"action": "release", "sysid": 0}, "sysid"), ({"action": "release", "sysid": True}, "sysid"),
    ({"action": "exclude_track", "track_id": -1}, "track_id"), ({"action": "pause", "colour": 1}, "colour"),
])
def test_a_bad_control_request_names_the_field(doc: object, field: str) -> None:
    with pytest.raises(ControlError, match=field):
        ControlRequest.from_json(doc)


def test_the_queue_answers_each_request_and_passes_errors_back() -> None:
    q = ControlQueue()
    ok = q.submit(ControlRequest(action="pause"))
    bad = q.submit(ControlRequest(action="release", sysid=9))

    def handle(r: ControlRequest) -> str:
        if r.sysid == 9:
            raise ControlError("sysid: no aircraft sys 9")
        return f"did {r.describe()}"

    assert q.drain(handle) == 2
    assert ok.result(0) == "did pause"
    with pytest.raises(ControlError, match="sys 9"):
        bad.result(0)
    assert q.drain(handle) == 0


# ---------------------------------------------------------------- against the built-in SITL


def _pump(sim, daemon, op: MemoryLink, machine, seconds: float) -> None:
    """Run sim and daemon; the operator's ``machine`` (a CommandMachine or UploadMachine) on its own link."""
    for m in machine.start(sim.now_s):
        op.send(m)
    for _ in range(int(round(seconds * sim.settings.rate_hz))):
        sim.step()
        daemon.step()
        while (msg := op.recv(0.0)) is not None:
            for out in machine.on_message(msg, sim.now_s):
                op.send(out)
        for out in machine.on_tick(sim.now_s):
            op.send(out)
        if machine.done:
            return


def _mode(sim, daemon, op: MemoryLink, sysid: int, mode: str) -> None:
    cmd, params = set_mode_command("ardupilot", mode)
    m = CommandMachine(cmd, params, target_system=sysid, target_component=1, own_system=254)
    _pump(sim, daemon, op, m, 5.0)
    assert m.done and m.result is not None and m.result.ok, m.result


def _uploads_to(records: list[logging.LogRecord], sysid: int) -> list[logging.LogRecord]:
    return [r for r in records if getattr(r, "fields", {}).get("event") == "upload" and r.fields.get("sysid") == sysid]


def _status(daemon, sysid: int):
    return next(r for r in daemon.status() if r.sysid == sysid)


def _until(sim, daemon, predicate, seconds: float) -> float:
    """Run until ``predicate()``; the simulated seconds it took (fails after ``seconds``)."""
    t0 = sim.now_s
    for _ in range(int(round(seconds * sim.settings.rate_hz))):
        if predicate():
            return sim.now_s - t0
        sim.step()
        daemon.step()
    raise AssertionError(f"not within {seconds} s")


@pytest.mark.slow
@pytest.mark.integration
def test_an_operator_takes_an_aircraft_and_gives_it_back(caplog: pytest.LogCaptureFixture) -> None:
    """Another ground station on its own link: LOITER on sys 2 (set aside within 2 s, the others re-planned,
    nothing uploaded to it), AUTO again on the planner's mission (released); then a mission of its own (set
    aside, stays aside in AUTO); the page releases it and the planner takes it back with its own mission.
    Then the page's other controls: pause and resume, set aside and release, exclude a track."""
    caplog.set_level(logging.INFO, logger="gcs_planner")
    scenario, sim, daemon, _, _ = _rig(regroup_period_s=10.0)
    op, op_vehicle = MemoryLink.pair(a_system=254, a_component=190, b_system=2)
    sim.attach(op_vehicle)
    _run(sim, daemon, 30.0)
    rec = daemon.fleet.vehicles[2]
    assert rec.uploaded_key is not None and "verified" in rec.last_upload

    # 1. a mode change by someone else
    plans, n_logged = daemon.plans, len(caplog.records)
    _mode(sim, daemon, op, 2, "LOITER")
    took = _until(sim, daemon, lambda: _status(daemon, 2).control == "operator", 3.0)
    assert took <= 2.0
    assert "mode changed to LOITER" in _status(daemon, 2).control_note
    _until(sim, daemon, lambda: daemon.plans > plans, 10.0)  # the others re-planned without it
    assert 2 not in daemon.plan.assignment.by_vehicle() and set(daemon.plan.assignment.by_vehicle()) == {1, 3}
    _run(sim, daemon, 12.0)  # a period plan too: still nothing for sys 2
    assert 2 not in daemon.plan.assignment.by_vehicle()
    assert sim.truth().modes[1] == "LOITER"
    assert not _uploads_to(caplog.records[n_logged:], 2)

    # 2. given back: AUTO on the planner's mission
    _mode(sim, daemon, op, 2, "AUTO")
    _until(sim, daemon, lambda: _status(daemon, 2).control == "planner", 5.0)
    _until(sim, daemon, lambda: 2 in daemon.plan.assignment.by_vehicle(), 10.0)

    # 3. a mission of its own: set aside, and it stays aside in AUTO
    lat, lon = int(rec.telemetry.lat_deg * 1e7), int(rec.telemetry.lon_deg * 1e7)
    items = [MissionItem(seq=seq, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=cmd, x=lat, y=lon, z=120.0,
                         param3=90.0 if cmd == M.MAV_CMD_NAV_LOITER_UNLIM else 0.0)
             for seq, cmd in enumerate((M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM))]  # 0: home
    n_logged = len(caplog.records)
    up = UploadMachine(items, target_system=2, target_component=1, own_system=254)
    _pump(sim, daemon, op, up, 10.0)
    assert up.done and up.result is not None and up.result.ok, up.result
    _until(sim, daemon, lambda: _status(daemon, 2).control == "operator", 5.0)
    _until(sim, daemon, lambda: any(getattr(r, "fields", {}).get("event") == "operator_foreign" for r in caplog.records), 10.0)
    _run(sim, daemon, 5.0)
    assert _status(daemon, 2).control == "operator"
    assert not _uploads_to(caplog.records[n_logged:], 2)

    # 4. released on the page: the planner takes it back, with its own mission
    answer: Future[str] = daemon.controls.submit(ControlRequest(action="release", sysid=2, source="web 127.0.0.1:1"))
    _run(sim, daemon, 0.1)
    assert answer.result(0) == "sys 2 released: planned for again"
    _until(sim, daemon, lambda: bool(_uploads_to(caplog.records[n_logged:], 2)), 40.0)
    assert "verified" in daemon.fleet.vehicles[2].last_upload and sim.truth().modes[1] == "AUTO"
    assert _status(daemon, 2).control == "planner"
    control_lines = [r for r in caplog.records if getattr(r, "fields", {}).get("event") == "control"]
    assert control_lines and control_lines[-1].levelno == logging.WARNING and "web 127.0.0.1:1" in control_lines[-1].getMessage()

    # 5. the page's other controls
    def ask(**doc) -> str:
        fut = daemon.controls.submit(ControlRequest.from_json(doc, source="test"))
        _run(sim, daemon, 0.1)
        return fut.result(0)

    plans = daemon.plans
    assert ask(action="pause").startswith("planning paused")
    _run(sim, daemon, 12.0)
    assert daemon.plans == plans  # a period and more without a plan
    assert ask(action="resume") == "planning resumed"
    _until(sim, daemon, lambda: daemon.plans > plans, 10.0)
    assert ask(action="set_aside", sysid=3).startswith("sys 3 set aside")
    _until(sim, daemon, lambda: 3 not in daemon.plan.assignment.by_vehicle(), 10.0)
    _run(sim, daemon, 3.0)
    assert _status(daemon, 3).control == "operator"  # flying the planner's mission in AUTO does not release it
    with pytest.raises(ControlError, match="no aircraft sys 9"):
        ask(action="release", sysid=9)
    assert ask(action="release", sysid=3) == "sys 3 released: planned for again"
    _until(sim, daemon, lambda: 3 in daemon.plan.assignment.by_vehicle(), 10.0)
    track = int(daemon.tracker.tracks(sim.now_s).ids[0])
    assert ask(action="exclude_track", track_id=track).endswith("excluded from planning")
    plans = daemon.plans
    _until(sim, daemon, lambda: daemon.plans > plans, 10.0)
    assert track not in daemon.plan.tracks.ids.tolist()
    with pytest.raises(ControlError, match="no track"):
        ask(action="exclude_track", track_id=10**9)
