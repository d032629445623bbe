"""Mission protocol of the SITL over the in-memory link, in lock-step."""

from __future__ import annotations

import math

import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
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
    return sim, LockstepGcs(sim, gcs_end), gcs_end


def _mission(scenario, radius=200.0):
    return loiter_mission(scenario.origin, 1, (250.0, 350.0), radius, 100.0, waypoint_m=(100.0, 200.0))


def test_upload_is_requested_with_mission_request_and_reads_back(scenario):
    sim, gcs, _ = _sim(scenario)
    items = _mission(scenario, radius=-199.6)
    assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
    requests = [x.get_type() for x in gcs.received if x.get_type().startswith("MISSION_REQUEST")]
    assert requests == ["MISSION_REQUEST"] * 3
    back = gcs.download()
    assert back is not None and len(back) == 3
    home = back[0]
    assert (home.frame, home.command) == (0, 16)
    assert home.x != 0 and home.y != 0  # home, not what was uploaded at seq 0
    for sent, got in zip(items[1:], back[1:], strict=True):
        assert got.frame == 3  # 6 is stored as 3, as ArduPlane
        assert (got.command, got.x, got.y) == (sent.command, sent.x, sent.y)
        assert got.z == pytest.approx(sent.z, abs=0.01)
    assert back[2].param3 == -199.0  # loiter radius truncated to an integer, sign = direction


def test_request_int_option_and_legacy_download(scenario):
    sim, gcs, _ = _sim(scenario, mission_request_int=True)
    items = _mission(scenario)
    items[1] = m.MAVLink_mission_item_int_message(1, 1, 1, 5, 16, 0, 1, 0, 0, 0, 0, items[1].x, items[1].y, 150.0, 0)
    assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
    assert {x.get_type() for x in gcs.received if x.get_type().startswith("MISSION_REQUEST")} == {"MISSION_REQUEST_INT"}
    back = gcs.download(use_int=False)
    assert back is not None and [b.get_type() for b in back] == ["MISSION_ITEM"] * 3
    assert back[1].frame == 0  # 5 downloads as 0
    assert back[1].x == pytest.approx(items[1].x * 1e-7, abs=1e-5)  # float32 degrees


def test_unsupported_command_ends_the_upload_leaving_what_was_written(scenario):
    """As ArduPlane's: the refused item ends the upload; the items before it are stored over the
    previous mission, whose items after them stay (up to the new count)."""
    sim, gcs, _ = _sim(scenario)
    first = _mission(scenario)
    assert gcs.upload(first) == m.MAV_MISSION_ACCEPTED
    bad = _mission(scenario)
    bad[1] = m.MAVLink_mission_item_int_message(1, 1, 1, 6, 31000, 0, 1, 0, 0, 0, 0, bad[1].x, bad[1].y, 100, 0)
    assert gcs.upload(bad) == m.MAV_MISSION_UNSUPPORTED
    assert len(sim.autopilots[0].items) == 2
    assert any("no item of it written" in r for r in sim.servers[0].missions.rejected)
    moved = loiter_mission(scenario.origin, 1, (600.0, 350.0), 150.0, 80.0, waypoint_m=(300.0, 0.0))
    moved[2] = m.MAVLink_mission_item_int_message(1, 1, 2, 6, 31000, 0, 1, 0, 0, 0, 0, moved[2].x, moved[2].y, 80, 0)
    assert gcs.upload(moved) == m.MAV_MISSION_UNSUPPORTED
    back = gcs.download()
    assert (back[1].x, back[1].y, back[1].z) == (moved[1].x, moved[1].y, 80.0)  # the new waypoint
    assert (back[2].x, back[2].y, back[2].param3) == (first[2].x, first[2].y, 200.0)  # the old loiter after it
    assert any("items 1-1 of it written" in r for r in sim.servers[0].missions.rejected)


@pytest.mark.parametrize(
    ("x", "y", "result"),
    [(910_000_000, 0, m.MAV_MISSION_INVALID_PARAM5_X), (558_000_000, -1_810_000_000, m.MAV_MISSION_INVALID_PARAM6_Y)],
)
def test_coordinates_out_of_range(scenario, x, y, result):
    sim, gcs, _ = _sim(scenario)
    items = _mission(scenario)
    items[1] = m.MAVLink_mission_item_int_message(1, 1, 1, 6, 16, 0, 1, 0, 0, 0, 0, x, y, 100, 0)
    assert gcs.upload(items) == result
    assert sim.autopilots[0].items == ()


def test_out_of_order_duplicate_and_beyond_count(scenario):
    sim, gcs, _ = _sim(scenario)
    items = _mission(scenario)
    assert gcs.wait_booted()
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, 0))
    req = gcs.wait_type("MISSION_REQUEST")
    assert req.seq == 0
    gcs.send(items[2])  # ahead: seq 0 is requested again
    assert gcs.wait_type("MISSION_REQUEST").seq == 0
    gcs.send(items[0])
    assert gcs.wait_type("MISSION_REQUEST").seq == 1
    gcs.send(items[0])  # duplicate: ignored
    gcs.send(m.MAVLink_mission_item_int_message(1, 1, 7, 6, 16, 0, 1, 0, 0, 0, 0, 1, 1, 1, 0))
    ack = gcs.wait_type("MISSION_ACK")
    assert ack.type == m.MAV_MISSION_INVALID_SEQUENCE
    assert gcs.wait_type("MISSION_REQUEST").seq == 1  # the upload goes on
    gcs.send(items[1])
    assert gcs.wait_type("MISSION_REQUEST").seq == 2
    gcs.send(items[2])
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    gcs.send(items[2])  # the client lost the ACK and repeats the last item
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert len(sim.autopilots[0].items) == 2


def test_client_vanishing_mid_upload_times_out_and_keeps_mission(scenario):
    sim, gcs, _ = _sim(scenario)
    assert gcs.upload(_mission(scenario)) == m.MAV_MISSION_ACCEPTED
    before = sim.autopilots[0].items
    gcs.received.clear()
    gcs.send(m.MAVLink_mission_count_message(1, 1, 5, 0))
    gcs.wait_type("MISSION_REQUEST")
    gcs.send(_mission(scenario)[0])
    ack = gcs.wait_type("MISSION_ACK", timeout_s=20.0)
    assert ack is not None and ack.type == m.MAV_MISSION_OPERATION_CANCELLED
    repeats = [x for x in gcs.received if x.get_type() == "MISSION_REQUEST" and x.seq == 1]
    assert len(repeats) == 1 + sim.servers[0].missions.retries
    assert any(x.get_type() == "STATUSTEXT" and x.text == "Mission upload timeout" for x in gcs.received)
    assert sim.autopilots[0].items == before  # only home was sent, and a count of 5 cuts nothing
    sim.advance(2.0)  # the simulator keeps running
    assert sim.now_s > 10


@pytest.mark.parametrize("mission_type", [m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_unsupported(scenario, mission_type):
    sim, gcs, _ = _sim(scenario)
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, mission_type))
    ack = gcs.wait_type("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_UNSUPPORTED, mission_type)
    gcs.send(m.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_UNSUPPORTED


def test_uploads_refused_while_initialising_not_for_want_of_a_fix(scenario):
    """As measured on ArduPlane: NO_SPACE ("Only 0 items are supported") while the heartbeat says
    INITIALISING / BOOT, accepted right after, GPS fix or not; before the fix home and positions are 0."""
    sim, gcs, _ = _sim(scenario, gps_fix_delay_s=20.0)
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, 0))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_NO_SPACE
    assert any(x.get_type() == "STATUSTEXT" and x.text == "Only 0 items are supported" for x in gcs.received)
    hb = gcs.wait_type("HEARTBEAT")
    assert (hb.custom_mode, hb.system_status) == (16, m.MAV_STATE_BOOT)
    assert sim.now_s < sim.servers[0].init_s
    back = gcs.download()
    assert (back[0].x, back[0].y, back[0].z) == (0, 0, 0.0)
    pos = gcs.wait_type("GLOBAL_POSITION_INT")
    assert (pos.lat, pos.lon) == (0, 0)
    assert gcs.upload(_mission(scenario)) == m.MAV_MISSION_ACCEPTED  # booted: accepted before the fix
    assert sim.now_s < 5.0


def test_clear_all_and_set_current(scenario):
    sim, gcs, _ = _sim(scenario)
    assert gcs.upload(_mission(scenario)) == m.MAV_MISSION_ACCEPTED
    gcs.send(m.MAVLink_mission_set_current_message(1, 1, 2))
    cur = gcs.wait(lambda x: x.get_type() == "MISSION_CURRENT" and x.seq == 2)
    assert cur is not None and cur.total == 3
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, 0))
    assert gcs.wait_type("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert sim.autopilots[0].items == ()


def test_auto_flies_waypoint_then_loiters_within_ten_percent(scenario):
    sim, gcs, _ = _sim(scenario)
    assert gcs.upload(_mission(scenario, radius=200.0)) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(10) == m.MAV_RESULT_ACCEPTED
    reached = gcs.wait(lambda x: x.get_type() == "MISSION_ITEM_REACHED" and x.seq == 1, timeout_s=120.0)
    assert reached is not None
    sim.advance(150.0)
    dists = []
    for _ in range(120):
        sim.advance(1.0)
        p = sim.truth().aircraft_xyz_m[0]
        dists.append(math.hypot(p[0] - 250.0, p[1] - 350.0))
    assert 180.0 <= min(dists) and max(dists) <= 220.0
    assert sim.truth().modes[0] == "AUTO"


def test_mission_end_switches_to_rtl(scenario):
    sim, gcs, _ = _sim(scenario)
    items = _mission(scenario)[:2]
    assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
    gcs.set_mode(10)
    text = gcs.wait(lambda x: x.get_type() == "STATUSTEXT" and "Mission complete" in x.text, timeout_s=60.0)
    assert text is not None and sim.truth().modes[0] == "RTL"


def test_a_repeated_waypoint_is_not_chased_round_for_ever(scenario):
    """A leg of no length is passed at once (ArduPilot's line_path_proportion), so the aircraft never
    orbits a waypoint it cannot get within WP_RADIUS of; before, it circled it at ~120 m for good."""
    from gcs_planner.geo import enu_to_geodetic

    sim, gcs, _ = _sim(scenario)
    sim.autopilots[0].params.set("WP_RADIUS", 5)
    x0, y0 = (float(v) for v in sim.truth().aircraft_xyz_m[0, :2])
    psi = float(sim.state.psi_rad[0])
    # 120 m abeam to the left: passed by its finish line well outside WP_RADIUS
    wp = (x0 - 120.0 * math.sin(psi), y0 + 120.0 * math.cos(psi))
    lat, lon, _ = enu_to_geodetic(wp[0], wp[1], 0.0, lat0_deg=scenario.origin.lat_deg, lon0_deg=scenario.origin.lon_deg,
                                  alt0_m=scenario.origin.alt_m)
    x, y = round(float(lat) * 1e7), round(float(lon) * 1e7)
    frame = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [m.MAVLink_mission_item_int_message(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)]
    items += [m.MAVLink_mission_item_int_message(1, 1, s, frame, 16, 0, 1, 0, 0, 0, 0, x, y, 100.0, 0) for s in (1, 2)]
    items += loiter_mission(scenario.origin, 1, (x0 + 1500.0, y0 + 1500.0), 200.0, 100.0)[1:]
    items[-1].seq = 3
    assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(10) == m.MAV_RESULT_ACCEPTED
    # one lap at 25 m/s and a 140 m turn takes 35 s: item 2 must be done well within two
    reached = gcs.wait(lambda msg: msg.get_type() == "MISSION_ITEM_REACHED" and msg.seq == 2, timeout_s=70.0)
    assert reached is not None and sim.autopilots[0].current == 3
