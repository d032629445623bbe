"""The vehicle endpoint: heartbeat, telemetry, commands, parameters, modes, bad input."""

from __future__ import annotations

import math

import pytest

from gcs_planner.config import load_scenario
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.sitl_settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, loiter_mission


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def _sim(scenario, vehicles=1, **kw):
    sim = Simulation(scenario, SitlSettings(**kw), vehicles=vehicles, world=False)
    a, b = MemoryLink.pair()
    sim.attach(b)
    return sim, LockstepGcs(sim, a)


def test_heartbeat_initialising_then_mode_and_default_telemetry_rates(scenario):
    sim, gcs = _sim(scenario)
    first = gcs.wait_type("HEARTBEAT")
    assert (first.type, first.autopilot, first.custom_mode) == (m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 16)
    sim.advance(2.0)
    gcs.wait(lambda x: False, 0.0)
    gcs.received.clear()
    sim.advance(10.0)
    gcs.wait(lambda x: False, 0.0)
    counts = {}
    for x in gcs.received:
        counts[x.get_type()] = counts.get(x.get_type(), 0) + 1
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT"):
        assert 9 <= counts.get(name, 0) <= 11, name
    hb = [x for x in gcs.received if x.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == 12 and hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == m.MAV_STATE_ACTIVE


def test_request_data_stream_and_message_interval(scenario):
    sim, gcs = _sim(scenario)
    gcs.send(m.MAVLink_request_data_stream_message(1, 1, m.MAV_DATA_STREAM_POSITION, 10, 1))
    assert gcs.command_long(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 50_000) == m.MAV_RESULT_ACCEPTED
    assert gcs.command_long(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_VFR_HUD, -1) == m.MAV_RESULT_ACCEPTED
    sim.advance(1.0)
    gcs.wait(lambda x: False, 0.0)
    gcs.received.clear()
    sim.advance(2.0)
    gcs.wait(lambda x: False, 0.0)
    n = {k: sum(1 for x in gcs.received if x.get_type() == k) for k in ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD")}
    assert 19 <= n["GLOBAL_POSITION_INT"] <= 21
    assert 39 <= n["ATTITUDE"] <= 41
    assert n["VFR_HUD"] == 0


def test_unknown_command_unsupported_and_every_command_acked(scenario):
    sim, gcs = _sim(scenario)
    assert gcs.command_long(31999) == m.MAV_RESULT_UNSUPPORTED
    assert gcs.command_long(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == m.MAV_RESULT_ACCEPTED
    ver = next(x for x in gcs.received if x.get_type() == "AUTOPILOT_VERSION")
    assert ver.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ver.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert gcs.command_long(m.MAV_CMD_GET_HOME_POSITION) == m.MAV_RESULT_ACCEPTED
    home = [x for x in gcs.received if x.get_type() == "HOME_POSITION"][-1]
    lat, lon, _ = enu_to_geodetic(0.0, 180.0, 0.0, lat0_deg=scenario.origin.lat_deg, lon0_deg=scenario.origin.lon_deg, alt0_m=0.0)
    assert home.latitude == round(float(lat) * 1e7) and home.longitude == round(float(lon) * 1e7)


def test_params_list_read_set_and_unknown_silence(scenario):
    sim, gcs = _sim(scenario)
    gcs.send(m.MAVLink_param_request_list_message(1, 1))
    gcs.wait(lambda x: False, 0.5)
    values = {x.param_id: x for x in gcs.received if x.get_type() == "PARAM_VALUE"}
    for name in ("MAV_SYSID", "WP_LOITER_RAD", "NAVL1_PERIOD", "AIRSPEED_MIN", "AIRSPEED_MAX", "ARMING_SKIPCHK", "ROLL_LIMIT_DEG"):
        assert name in values
    assert values["MAV_SYSID"].param_value == 1.0 and values["MAV_SYSID"].param_type == m.MAV_PARAM_TYPE_INT16
    assert values["ROLL_LIMIT_DEG"].param_value == pytest.approx(math.degrees(math.atan(30.0**2 / (9.80665 * 200.0))), abs=0.01)
    assert len(values) == values["MAV_SYSID"].param_count
    gcs.received.clear()
    gcs.send(m.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1))  # the pre-4.8 name
    assert gcs.wait_type("PARAM_VALUE", 1.0) is None
    gcs.send(m.MAVLink_param_set_message(1, 1, b"WP_LOITER_RAD", -150.4, m.MAV_PARAM_TYPE_INT16))
    got = gcs.wait_type("PARAM_VALUE")
    assert (got.param_id, got.param_value) == ("WP_LOITER_RAD", -150.0)
    gcs.send(m.MAVLink_param_request_read_message(1, 1, b"", values["NAVL1_PERIOD"].param_index))
    assert gcs.wait_type("PARAM_VALUE").param_id == "NAVL1_PERIOD"
    # negative WP_LOITER_RAD: LOITER circles counter-clockwise
    assert gcs.set_mode(12) == m.MAV_RESULT_ACCEPTED
    sim.advance(60.0)
    t0 = sim.truth()
    sim.advance(1.0)
    t1 = sim.truth()
    c = sim.autopilots[0]._loiter.center_m
    a0 = math.atan2(t0.aircraft_xyz_m[0, 1] - c[1], t0.aircraft_xyz_m[0, 0] - c[0])
    a1 = math.atan2(t1.aircraft_xyz_m[0, 1] - c[1], t1.aircraft_xyz_m[0, 0] - c[0])
    assert math.remainder(a1 - a0, 2 * math.pi) > 0  # CCW


def test_ground_start_mode_while_disarmed_and_arming_in_auto_takes_off(scenario):
    sim, gcs = _sim(scenario, start="ground")
    items = loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0)
    items.insert(1, m.MAVLink_mission_item_int_message(1, 1, 1, 6, m.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 80.0, 0))
    for i, it in enumerate(items):
        it.seq = i
    assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(10) == m.MAV_RESULT_ACCEPTED  # accepted while disarmed
    sim.advance(5.0)
    assert sim.truth().aircraft_xyz_m[0, 2] == 0.0 and sim.truth().airspeed_m_s[0] == 0.0
    assert gcs.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert gcs.wait(lambda x: x.get_type() == "MISSION_ITEM_REACHED" and x.seq == 1, 120.0) is not None
    assert sim.truth().aircraft_xyz_m[0, 2] >= 75.0
    assert gcs.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 0) == m.MAV_RESULT_FAILED  # not in flight
    assert gcs.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == m.MAV_RESULT_ACCEPTED


def test_arming_needs_gps_fix_unless_checks_skipped(scenario):
    sim, gcs = _sim(scenario, start="ground", gps_fix_delay_s=30.0)
    assert gcs.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_FAILED
    gcs.send(m.MAVLink_param_set_message(1, 1, b"ARMING_SKIPCHK", 1, m.MAV_PARAM_TYPE_INT32))
    gcs.wait_type("PARAM_VALUE")
    assert gcs.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED


def _reposition_int(scenario, x, y, *, radius, ccw, flags, frame=6, command=m.MAV_CMD_DO_REPOSITION):
    lat, lon, _ = enu_to_geodetic(x, y, 0.0, lat0_deg=scenario.origin.lat_deg, lon0_deg=scenario.origin.lon_deg, alt0_m=0.0)
    return m.MAVLink_command_int_message(1, 1, frame, command, 0, 0, -1, flags, radius, 1.0 if ccw else 0.0,
                                         round(float(lat) * 1e7), round(float(lon) * 1e7), 120.0)


def test_guided_reposition_loiters_at_point_with_radius_and_direction(scenario):
    sim, gcs = _sim(scenario)
    long_form = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_REPOSITION, 0, -1, 1, 150, 1, 55.87, -4.28, 100)
    gcs.send(long_form)
    assert gcs.wait_type("COMMAND_ACK").result == m.MAV_RESULT_UNSUPPORTED  # COMMAND_INT only
    gcs.send(_reposition_int(scenario, 300.0, 400.0, radius=150.0, ccw=True, flags=0))
    assert gcs.wait_type("COMMAND_ACK").result == m.MAV_RESULT_FAILED  # no change-mode flag, not GUIDED
    gcs.send(_reposition_int(scenario, 300.0, 400.0, radius=150.0, ccw=True, flags=1))
    assert gcs.wait_type("COMMAND_ACK").result == m.MAV_RESULT_ACCEPTED
    assert sim.truth().modes[0] == "GUIDED"
    sim.advance(150.0)
    d, ang = [], []
    for _ in range(40):
        sim.advance(1.0)
        p = sim.truth().aircraft_xyz_m[0]
        d.append(math.hypot(p[0] - 300.0, p[1] - 400.0))
        ang.append(math.atan2(p[1] - 400.0, p[0] - 300.0))
    assert max(abs(x - 150.0) for x in d) < 15.0
    assert all(math.remainder(b - a, 2 * math.pi) > 0 for a, b in zip(ang, ang[1:]))
    assert sim.truth().aircraft_xyz_m[0, 2] == pytest.approx(120.0, abs=2.0)


def test_set_position_target_global_int_in_guided(scenario):
    sim, gcs = _sim(scenario)
    assert gcs.set_mode(15) == m.MAV_RESULT_ACCEPTED
    lat, lon, _ = enu_to_geodetic(100.0, 500.0, 0.0, lat0_deg=scenario.origin.lat_deg, lon0_deg=scenario.origin.lon_deg, alt0_m=0.0)
    gcs.send(m.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, 0b110111111000, round(float(lat) * 1e7), round(float(lon) * 1e7), 90.0, 0, 0, 0, 0, 0, 0, 0, 0))
    sim.advance(200.0)
    p = sim.truth().aircraft_xyz_m[0]
    assert abs(math.hypot(p[0] - 100.0, p[1] - 500.0) - 200.0) < 20.0


def test_unknown_mode_refused_and_rtl(scenario):
    sim, gcs = _sim(scenario)
    assert gcs.set_mode(99) == m.MAV_RESULT_FAILED
    assert gcs.command_long(m.MAV_CMD_NAV_RETURN_TO_LAUNCH) == m.MAV_RESULT_ACCEPTED
    hb = gcs.wait(lambda x: x.get_type() == "HEARTBEAT" and x.custom_mode == 11)
    assert hb is not None


def test_shared_link_routes_by_sysid(scenario):
    sim, gcs = _sim(scenario, vehicles=3)
    gcs.target = 2
    assert gcs.set_mode(11) == m.MAV_RESULT_ACCEPTED
    assert sim.truth().modes == ("LOITER", "RTL", "LOITER")
    gcs.send(m.MAVLink_command_long_message(0, 0, m.MAV_CMD_DO_SET_MODE, 0, 1, 10, 0, 0, 0, 0, 0))  # broadcast
    gcs.wait(lambda x: False, 0.1)
    acks = [x.get_srcSystem() for x in gcs.received if x.get_type() == "COMMAND_ACK" and x.command == m.MAV_CMD_DO_SET_MODE]
    assert sorted(acks[-3:]) == [1, 2, 3]


def test_bad_bytes_unknown_ids_and_garbage_do_not_stop_the_simulator(scenario):
    sim, gcs = _sim(scenario)
    link = gcs.link
    link.write(bytes(range(256)) * 4)
    frame = bytearray(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0).pack(link.mav))
    frame[-1] ^= 0x5A
    link.write(bytes(frame))  # CRC error: must not change the mode
    link.write(bytes([253, 2, 0, 0, 0, 255, 190, 0x34, 0x12, 0x00, 1, 2, 0, 0]))  # unknown id 0x1234
    link.send(m.MAVLink_system_time_message(0, 0))  # known but unhandled
    sim.advance(2.0)
    assert sim.truth().modes[0] == "LOITER"
    assert gcs.command_long(m.MAV_CMD_DO_SET_MODE, 1, 10) == m.MAV_RESULT_ACCEPTED
