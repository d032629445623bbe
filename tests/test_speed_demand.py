"""Phase keeping's DO_CHANGE_SPEED: when a demand lapses and is sent again (README "Phase keeping").

The state machine (:mod:`gcs_planner.app.speed_demand`), the built-in SITL's ArduPlane
handling of the command, and the daemon against the built-in SITL: a mode change drops the
demand on the aircraft, the daemon sees it lapse and sends it again once the aircraft is back
in AUTO. The real autopilots: tests/test_autopilot_flight.py.
"""

from __future__ import annotations

import logging

import pytest

from gcs_planner.app.speed_demand import DEFAULT_SPEED, RETRY_S, SpeedDemands
from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
from sitl.autopilot import MODES
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, loiter_mission
from test_daemon_lockstep import _rig, _run

# ----------------------------------------------------------------------------- the state machine


def test_a_new_aircraft_is_due_and_nothing_is_sent_while_an_answer_is_awaited() -> None:
    d = SpeedDemands()
    assert d.due(1, 22.0, mode_changes=0, now_s=0.0)
    d.sent(1, 22.0, mode_changes=0, now_s=0.0)
    assert not d.due(1, 25.0, mode_changes=0, now_s=0.5)  # one command in flight per aircraft
    assert d.in_force() == {}  # not before it is accepted
    assert not d.answered(1, ok=True)  # accepted the first time: nothing to tell
    assert d.in_force() == {1: 22.0}


def test_an_accepted_demand_is_replaced_only_by_a_step_or_when_the_mode_changed() -> None:
    d = SpeedDemands(step_m_s=0.5)
    d.sent(1, 22.0, mode_changes=3, now_s=0.0)
    d.answered(1, ok=True)
    assert not d.due(1, 22.4, mode_changes=3, now_s=100.0)  # in force, close enough: never re-sent for nothing
    assert d.due(1, 22.5, mode_changes=3, now_s=1.0)
    assert d.due(1, 22.0, mode_changes=4, now_s=1.0)  # the autopilot dropped it on a mode change
    assert d.lapsed(1, mode_changes=3) is None
    gone = d.lapsed(1, mode_changes=4)
    assert gone is not None and gone.speed_m_s == 22.0
    assert d.in_force() == {} and d.due(1, 22.0, mode_changes=4, now_s=1.0)


def test_a_refusal_is_news_once_per_reason_and_retried_after_the_wait() -> None:
    d = SpeedDemands()
    d.sent(2, 35.0, mode_changes=0, now_s=10.0)
    assert d.answered(2, ok=False, reason="MAV_RESULT_FAILED")  # the first refusal: log it
    assert not d.due(2, 35.0, mode_changes=0, now_s=10.0 + RETRY_S - 0.1)
    assert d.due(2, 35.0, mode_changes=0, now_s=10.0 + RETRY_S)
    assert d.due(2, 30.0, mode_changes=0, now_s=11.0)  # a different demand may go at once
    d.sent(2, 35.0, mode_changes=0, now_s=20.0)
    assert not d.answered(2, ok=False, reason="MAV_RESULT_FAILED")  # the same refusal again: not logged again
    d.sent(2, 35.0, mode_changes=0, now_s=30.0)
    assert not d.answered(2, ok=False, reason="MAV_RESULT_FAILED")
    d.sent(2, 28.0, mode_changes=0, now_s=40.0)
    assert d.answered(2, ok=True)  # accepted after refusals: news
    assert d.in_force() == {2: 28.0} and d.refusals == {}


def test_forget_drops_the_demand_and_a_late_answer_changes_nothing() -> None:
    d = SpeedDemands()
    d.sent(3, 24.0, mode_changes=0, now_s=0.0)
    d.answered(3, ok=True)
    assert d.forget(3).speed_m_s == 24.0  # rebooted, or its link recovered
    assert d.due(3, 24.0, mode_changes=0, now_s=0.1)
    assert not d.answered(3, ok=True)
    assert d.in_force() == {}


def _holding(sysid: int = 1, speed_m_s: float = 27.0, *, mode_changes: int = 0) -> SpeedDemands:
    d = SpeedDemands()
    d.sent(sysid, speed_m_s, mode_changes=mode_changes, now_s=0.0)
    d.answered(sysid, ok=True)
    return d


def test_only_an_accepted_demand_is_held_and_a_refusal_leaves_the_older_one_flown() -> None:
    d = _holding(speed_m_s=27.0)
    d.sent(1, 31.0, mode_changes=0, now_s=5.0)
    assert d.in_force() == {1: 27.0}  # sent, not acknowledged: not remembered as flown
    assert d.answered(1, ok=False, reason="MAV_RESULT_FAILED")
    assert d.in_force() == {1: 27.0}  # ArduPlane keeps flying the one it accepted before
    assert d.demands[1].accepted is False and not d.due(1, 31.0, mode_changes=0, now_s=5.0 + RETRY_S - 0.1)
    assert d.due(1, 31.0, mode_changes=0, now_s=5.0 + RETRY_S)
    assert d.reset_due(1, now_s=6.0)  # were it no longer wanted, the older one would be reset


def test_a_reboot_drops_the_held_demand_and_a_recovered_link_keeps_it_for_a_reset() -> None:
    d = _holding()
    assert d.forget(1, dropped=True).speed_m_s == 27.0  # rebooted: the autopilot forgot it
    assert d.in_force() == {} and not d.reset_due(1, now_s=1.0) and d.due(1, 27.0, mode_changes=0, now_s=1.0)
    d = _holding()
    assert d.forget(1, dropped=False).speed_m_s == 27.0  # lost and recovered: a mode change may have gone unseen
    assert d.due(1, 27.0, mode_changes=0, now_s=1.0)  # decided afresh ...
    assert d.reset_due(1, now_s=1.0)  # ... and still reset if no longer wanted: it may still fly it


def test_a_mode_change_drops_the_held_demand_and_the_answered_one() -> None:
    d = _holding(mode_changes=2)
    d.sent(1, 31.0, mode_changes=2, now_s=5.0)
    d.answered(1, ok=False, reason="MAV_RESULT_FAILED")
    gone = d.lapsed(1, mode_changes=3)
    assert gone is not None and gone.speed_m_s == 27.0
    assert d.in_force() == {} and d.demands == {} and not d.reset_due(1, now_s=6.0)
    assert d.due(1, 31.0, mode_changes=3, now_s=6.0)  # no retry wait: decided afresh in the new mode


def test_a_new_mission_decides_afresh_but_the_aircraft_still_holds_its_demand() -> None:
    d = _holding(speed_m_s=27.0)
    assert not d.due(1, 27.0, mode_changes=0, now_s=1.0)
    assert d.new_mission(1).speed_m_s == 27.0
    assert d.due(1, 27.0, mode_changes=0, now_s=1.0)  # sent again, even unchanged
    assert d.in_force() == {1: 27.0} and d.reset_due(1, now_s=1.0)  # neither autopilot drops it on an upload
    d.sent(1, 25.0, mode_changes=0, now_s=2.0)
    assert d.new_mission(1) is None and d.demands[1].accepted is None  # one awaiting its answer is kept ...
    d.answered(1, ok=True)
    assert d.in_force() == {1: 25.0}  # ... so that its acceptance is held


def test_when_the_layout_leaves_shared_a_held_demand_is_reset_until_accepted() -> None:
    d = _holding(speed_m_s=30.0)
    assert d.reset_due(1, now_s=1.0)
    d.sent(1, DEFAULT_SPEED, mode_changes=0, now_s=1.0)
    assert not d.reset_due(1, now_s=1.5)  # awaiting its answer
    assert d.in_force() == {1: 30.0}  # a reset sent is not a reset done
    assert d.answered(1, ok=False, reason="timeout")
    assert not d.reset_due(1, now_s=1.0 + RETRY_S - 0.1) and d.reset_due(1, now_s=1.0 + RETRY_S)
    d.sent(1, DEFAULT_SPEED, mode_changes=0, now_s=20.0)
    assert d.answered(1, ok=True)  # accepted after a refusal: news
    assert d.in_force() == {} and not d.reset_due(1, now_s=21.0)
    assert d.due(1, 24.0, mode_changes=0, now_s=21.0)  # shared again: phase keeping sends a demand
    assert not _holding().reset_due(2, now_s=0.0)  # an aircraft that holds nothing is never reset


# ----------------------------------------------------------------------------- the built-in SITL (ArduPlane)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def _vfr_airspeed(gcs: LockstepGcs) -> float:
    """The airspeed of the next VFR_HUD the simulator sends (what it queued before is read and dropped)."""
    gcs.wait(lambda x: False, 0.0)
    gcs.received.clear()
    hud = gcs.wait_type("VFR_HUD")
    assert hud is not None
    return float(hud.airspeed)


def test_sitl_handles_do_change_speed_as_arduplane(scenario) -> None:
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
    a, b = MemoryLink.pair()
    sim.attach(b)
    gcs = LockstepGcs(sim, a)
    ap = sim.autopilots[0]
    cruise, lo, hi = ap.params["AIRSPEED_CRUISE"], ap.params["AIRSPEED_MIN"], ap.params["AIRSPEED_MAX"]
    assert gcs.wait_booted()
    x, y = float(sim.truth().aircraft_xyz_m[0, 0]), float(sim.truth().aircraft_xyz_m[0, 1])
    assert gcs.upload(loiter_mission(scenario.origin, 1, (x + 300.0, y), 200.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    # the simulator starts airborne in LOITER: refused there, as ArduPlane refuses it outside AUTO and GUIDED
    assert gcs.command_long(m.MAV_CMD_DO_CHANGE_SPEED, 0, cruise + 3, -1) == m.MAV_RESULT_FAILED
    assert ap.speed_m_s is None
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    assert gcs.command_long(m.MAV_CMD_DO_CHANGE_SPEED, 0, cruise + 3, -1) == m.MAV_RESULT_ACCEPTED
    assert gcs.wait(lambda x: x.get_type() == "STATUSTEXT" and x.text.startswith("Set airspeed")) is not None
    sim.advance(40.0)
    assert _vfr_airspeed(gcs) == pytest.approx(cruise + 3, abs=0.5)  # VFR_HUD reports it (a filtered estimate)
    # outside AIRSPEED_MIN .. AIRSPEED_MAX, or -1 ("no change"): refused, the demand stays
    for bad in (hi + 1, lo - 1, -1.0):
        assert gcs.command_long(m.MAV_CMD_DO_CHANGE_SPEED, 0, bad, -1) == m.MAV_RESULT_FAILED
    assert ap.speed_m_s == cruise + 3
    # setting the mode it is in changes nothing; a mission upload keeps it
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    assert gcs.upload(loiter_mission(scenario.origin, 1, (x + 350.0, y), 200.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    assert ap.speed_m_s == cruise + 3
    # a mode change forgets it (Mode::enter); back in AUTO the aircraft flies AIRSPEED_CRUISE
    assert gcs.set_mode(MODES["LOITER"]) == m.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    assert ap.speed_m_s is None
    sim.advance(40.0)
    assert _vfr_airspeed(gcs) == pytest.approx(cruise, abs=0.5)
    # -2 returns to cruise; the mission item form goes through the same checks
    assert gcs.command_long(m.MAV_CMD_DO_CHANGE_SPEED, 0, cruise + 2, -1) == m.MAV_RESULT_ACCEPTED
    assert gcs.command_long(m.MAV_CMD_DO_CHANGE_SPEED, 0, -2, -1) == m.MAV_RESULT_ACCEPTED
    assert ap.speed_m_s is None
    assert not ap.change_speed(0, hi + 5, -1) and ap.speed_m_s is None
    assert ap.change_speed(0, lo, -1) and ap.speed_m_s == lo


# ----------------------------------------------------------------------------- the daemon against the SITL


@pytest.mark.slow
@pytest.mark.integration
def test_daemon_sends_the_demand_again_after_a_mode_change_drops_it(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    _, sim, daemon, _, _ = _rig(regroup_period_s=1000.0)
    sysids = sim.truth().sysids.tolist()
    for _ in range(40):  # phase keeping starts once every aircraft is on the shared circle
        _run(sim, daemon, 5.0)
        if daemon.plan is not None and daemon.plan.layout == "shared" and set(daemon.speed_commands) == set(sysids):
            break
    assert set(daemon.speed_commands) == set(sysids), daemon.speed_commands
    i, sysid = 0, sysids[0]
    ap = sim.autopilots[i]
    demand = daemon.speed_commands[sysid]
    assert ap.speed_m_s == pytest.approx(demand)

    # an operator flips it to LOITER and back: the autopilot forgets the demand at once
    ap.set_mode(MODES["LOITER"])
    _run(sim, daemon, 1.5)  # a HEARTBEAT in LOITER reaches the daemon
    assert ap.speed_m_s is None
    assert sysid not in daemon.speed_commands  # the daemon saw it lapse ...
    sent_before = daemon.speed_demands.demands.get(sysid)
    assert sent_before is None  # ... and sends nothing while it is not in AUTO
    assert daemon.set_aside.get(sysid, "").startswith("mode changed to LOITER")  # an operator's override
    ap.set_mode(MODES["AUTO"])
    for _ in range(20):  # back on the planner's mission in AUTO: read, released, re-planned, the demand sent again
        _run(sim, daemon, 1.0)
        if sysid in daemon.speed_commands:
            break
    assert sysid in daemon.speed_commands and sysid not in daemon.set_aside, "sent again once back in AUTO"
    assert ap.speed_m_s == pytest.approx(daemon.speed_commands[sysid])
    lapsed = [r for r in caplog.records if "lapsed" in r.getMessage() and f"sys {sysid}:" in r.getMessage()]
    assert len(lapsed) == 1, [r.getMessage() for r in lapsed]
    # the others were re-planned while it was set aside and again when it came back: each holds its demand
    for j, other in enumerate(sysids[1:], start=1):
        assert sim.autopilots[j].speed_m_s == pytest.approx(daemon.speed_commands[other])


@pytest.mark.slow
@pytest.mark.integration
def test_daemon_returns_every_aircraft_to_cruise_when_the_layout_leaves_shared(caplog: pytest.LogCaptureFixture) -> None:
    from dataclasses import replace

    caplog.set_level(logging.INFO, logger="gcs_planner.app.daemon")
    scenario, sim, daemon, _, _ = _rig(regroup_period_s=1000.0)
    sysids = sim.truth().sysids.tolist()
    for _ in range(40):
        _run(sim, daemon, 5.0)
        if daemon.plan is not None and daemon.plan.layout == "shared" and set(daemon.speed_commands) == set(sysids):
            break
    assert set(daemon.speed_commands) == set(sysids), daemon.speed_commands
    assert any(ap.speed_m_s is not None for ap in sim.autopilots)
    # the operator's layout becomes groups: one circle per aircraft, nothing to space
    loiter = replace(scenario.planner.loiter, layout="groups")
    daemon.scenario = replace(scenario, planner=replace(scenario.planner, loiter=loiter))
    daemon._pending_event = "layout groups"
    for _ in range(20):
        _run(sim, daemon, 5.0)
        if daemon.plan.layout == "groups" and not daemon.speed_commands:
            break
    assert daemon.plan.layout == "groups"
    assert daemon.speed_commands == {}, daemon.speed_commands
    assert all(ap.speed_m_s is None for ap in sim.autopilots), [ap.speed_m_s for ap in sim.autopilots]  # AIRSPEED_CRUISE
    resets = [r for r in caplog.records if "no longer wanted" in r.getMessage()]
    assert sorted(r.fields["sysid"] for r in resets) == sorted(sysids)  # once each
    assert all("layout groups" in r.getMessage() for r in resets)
    _run(sim, daemon, 20.0)
    assert len([r for r in caplog.records if "no longer wanted" in r.getMessage()]) == len(sysids)  # not again
