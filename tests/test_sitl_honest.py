"""The built-in SITL does what real ArduPlane 4.8 SITL was measured to do (issue 14, "The built-in SITL
stays honest"; README, "Known differences from ArduPlane / PX4"): uploads that are not atomic, the item
being flown held until it is restarted, downloads and other clients denied during an upload, no clear
while the mission runs, the legacy-item warning, and loiters flown wider with altitude.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
from sitl.autopilot import MODES, eas2tas_squared
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, loiter_mission


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def _sim(scenario, **kw):
    sim = Simulation(scenario, SitlSettings(**kw), vehicles=1, world=False)
    gcs_end, veh_end = MemoryLink.pair()
    sim.attach(veh_end)
    gcs = LockstepGcs(sim, gcs_end)
    assert gcs.wait_booted()
    return sim, gcs


def _waypoints(scenario, points, alt_m=100.0):
    """Home placeholder and one NAV_WAYPOINT (frame 6) per point."""
    items = [m.MAVLink_mission_item_int_message(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)]
    for p in points:
        one = loiter_mission(scenario.origin, 1, p, 100.0, alt_m)[1]
        items.append(m.MAVLink_mission_item_int_message(1, 1, len(items), 6, 16, 0, 1, 0, 0, 0, 0, one.x, one.y, alt_m, 0))
    return items


def test_an_upload_cut_short_leaves_its_first_items_over_the_previous_mission(scenario):
    """Measured on ArduPlane: a 4-item mission, then a count of 3 whose item 1 arrives and nothing more:
    after "Mission upload timeout" the mission is home, the new item 1, the old item 2."""
    sim, gcs = _sim(scenario)
    old = _waypoints(scenario, [(0.0, 500.0), (0.0, 1000.0), (0.0, 1500.0)])
    assert gcs.upload(old) == m.MAV_MISSION_ACCEPTED
    assert any(x.get_type() == "STATUSTEXT" and x.text == "Flight plan received" for x in gcs.received)
    new = _waypoints(scenario, [(700.0, 0.0), (700.0, 700.0)], alt_m=150.0)
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, 0))
    for seq in (0, 1):
        req = gcs.wait(lambda x: x.get_type() == "MISSION_REQUEST" and x.seq == seq)
        assert req is not None
        gcs.send(new[seq])
    ack = gcs.wait_type("MISSION_ACK", timeout_s=20.0)
    assert ack is not None and ack.type == m.MAV_MISSION_OPERATION_CANCELLED
    back = gcs.download()
    assert back is not None and len(back) == 3  # cut to the new count
    assert (back[1].x, back[1].y, back[1].z) == (new[1].x, new[1].y, 150.0)
    assert (back[2].x, back[2].y, back[2].z) == (old[2].x, old[2].y, 100.0)


def _distance_m(sim, centre):
    p = sim.truth().aircraft_xyz_m[0]
    return math.hypot(p[0] - centre[0], p[1] - centre[1])


def test_the_item_flown_is_held_until_restarted(scenario):
    """Measured on ArduPlane: a completed upload that moves the circle being flown changes nothing
    until MISSION_SET_CURRENT; setting AUTO again while in AUTO does not restart it either."""
    sim, gcs = _sim(scenario)
    a, b = (250.0, 350.0), (250.0, 1350.0)
    assert gcs.upload(loiter_mission(scenario.origin, 1, a, 150.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    sim.advance(60.0)
    assert _distance_m(sim, a) < 250.0
    assert gcs.upload(loiter_mission(scenario.origin, 1, b, 150.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    near_a = []
    for _ in range(60):
        sim.advance(1.0)
        near_a.append(_distance_m(sim, a))
    assert max(near_a) < 250.0, "the stored circle moved, the flown one stayed"
    assert sim.autopilots[0].current == 1
    gcs.send(m.MAVLink_mission_set_current_message(1, 1, 1))
    sim.advance(90.0)
    assert _distance_m(sim, b) < 250.0 and _distance_m(sim, a) > 600.0


def test_during_an_upload_downloads_and_other_clients_are_denied_and_an_ack_does_not_cancel(scenario):
    sim, gcs = _sim(scenario)
    items = _waypoints(scenario, [(0.0, 500.0), (0.0, 1000.0)])
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, 0))
    assert gcs.wait_type("MISSION_REQUEST").seq == 0
    gcs.send(m.MAVLink_mission_request_list_message(1, 1, 0))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_DENIED
    other = m.MAVLink(None, srcSystem=200, srcComponent=190)
    gcs.link.write(m.MAVLink_mission_count_message(1, 1, 2, 0).pack(other))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_DENIED
    gcs.send(m.MAVLink_mission_ack_message(1, 1, m.MAV_MISSION_OPERATION_CANCELLED, 0))  # ignored
    gcs.received.clear()
    gcs.send(items[0])
    assert gcs.wait_type("MISSION_REQUEST").seq == 1
    gcs.send(items[1])
    assert gcs.wait_type("MISSION_REQUEST").seq == 2
    gcs.send(items[2])
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert len(sim.autopilots[0].items) == 2


def test_clear_all_is_refused_while_the_mission_runs(scenario):
    sim, gcs = _sim(scenario)
    assert gcs.upload(loiter_mission(scenario.origin, 1, (250.0, 350.0), 150.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, 0))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ERROR
    assert len(sim.autopilots[0].items) == 1
    assert gcs.set_mode(MODES["LOITER"]) == m.MAV_RESULT_ACCEPTED
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, 0))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert sim.autopilots[0].items == ()


def test_a_legacy_mission_item_is_accepted_with_arduplanes_warning(scenario):
    sim, gcs = _sim(scenario)
    legacy = [
        m.MAVLink_mission_item_message(1, 1, it.seq, 3 if it.frame == 6 else it.frame, it.command, 0, 1,
                                       it.param1, it.param2, it.param3, it.param4, it.x * 1e-7, it.y * 1e-7, it.z, 0)
        for it in _waypoints(scenario, [(0.0, 500.0), (0.0, 1000.0)])
    ]
    assert gcs.upload(legacy) == m.MAV_MISSION_ACCEPTED
    warnings = [x.text for x in gcs.received if x.get_type() == "STATUSTEXT" and "MISSION_ITEM_INT" in x.text]
    assert warnings == ["got MISSION_ITEM; GCS should send MISSION_ITEM_INT"]  # once per upload
    assert len(sim.autopilots[0].items) == 2


def test_eas2tas_squared_is_the_isa_density_ratio():
    assert eas2tas_squared(0.0) == pytest.approx(1.0)
    assert eas2tas_squared(684.0) == pytest.approx(1.0684, abs=2e-4)  # CMAC (584 m) plus 100 m
    assert eas2tas_squared(3000.0) == pytest.approx(1.0 / 0.7422, rel=1e-3)  # ISA table: sigma 0.7422 at 3 km


def test_loiter_bank_limit_as_ap_l1_control(scenario):
    sim, _ = _sim(scenario)
    ap = sim.autopilots[0]
    ap.params.set("NAVL1_LIM_BANK", 30.0)
    v = ap.params["AIRSPEED_CRUISE"]
    sea_level_radius = v**2 / (math.tan(math.radians(30.0)) * 9.80665)
    scale = eas2tas_squared(500.0)
    # above the bank-limited radius: the larger of that radius scaled and the one commanded
    assert ap.flown_radius_m(sea_level_radius + 1.0, 500.0) == pytest.approx(sea_level_radius * scale)
    assert ap.flown_radius_m(sea_level_radius + 50.0, 500.0) == pytest.approx(sea_level_radius + 50.0)
    # below it (unachievable at that bank): straight altitude scaling
    assert ap.flown_radius_m(sea_level_radius - 10.0, 500.0) == pytest.approx((sea_level_radius - 10.0) * scale)
    ap.params.set("NAVL1_LIM_BANK", 0.0)
    assert ap.flown_radius_m(sea_level_radius + 50.0, 500.0) == pytest.approx((sea_level_radius + 50.0) * scale)


def _flown_radius(scenario, *, origin_alt_m, **kw):
    sc = replace(scenario, origin=replace(scenario.origin, alt_m=origin_alt_m))
    sim, gcs = _sim(sc, **kw)
    centre = (250.0, 350.0)
    assert gcs.upload(loiter_mission(sc.origin, 1, centre, 200.0, 100.0)) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(MODES["AUTO"]) == m.MAV_RESULT_ACCEPTED
    sim.advance(150.0)
    dists = []
    for _ in range(60):  # a lap
        sim.advance(1.0)
        dists.append(_distance_m(sim, centre))
    return float(np.mean(dists)), float(np.ptp(dists))


@pytest.mark.slow
def test_loiters_are_flown_wider_with_altitude_as_arduplane():
    """ArduPlane at CMAC (584 m) flies a commanded 200 m at 218-221 m; EAS2TAS squared accounts for 214 m
    of it.  The built-in SITL flies that, and 200 m with ``sitl.loiter_radius_scaling: false``."""
    scenario = load_scenario("configs/paper.yaml")
    mean, spread = _flown_radius(scenario, origin_alt_m=584.0)
    assert mean == pytest.approx(200.0 * eas2tas_squared(684.0), rel=0.015)
    assert spread < 10.0
    mean_off, _ = _flown_radius(scenario, origin_alt_m=584.0, loiter_radius_scaling=False)
    assert mean_off == pytest.approx(200.0, rel=0.015)
