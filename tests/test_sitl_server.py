"""The vehicle endpoint: heartbeat, telemetry, commands, parameters, modes, bad input."""

from __future__ import annotations

import math

import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
from sitl.settings import SitlSettings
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
    gcs.send(m.MAVLink_param_request_read_message(1, 1, b"ARSPD_FBW_MIN", -1))  # a pre-4.8 name without an alias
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


def test_sysid_thismav_alias_listed_read_and_set_with_mav_sysid(scenario):
    """ArduPlane 4.8 renamed SYSID_THISMAV to MAV_SYSID: both names answer, one value."""
    sim, gcs = _sim(scenario)
    gcs.send(m.MAVLink_param_request_list_message(1, 1))
    gcs.wait(lambda x: False, 0.5)
    listed = [x for x in gcs.received if x.get_type() == "PARAM_VALUE"]
    by_name = {x.param_id: x for x in listed}
    assert len(by_name) == len(listed)  # each name once
    assert {x.param_count for x in listed} == {len(listed)}  # param_count counts the alias
    assert sorted(x.param_index for x in listed) == list(range(len(listed)))
    old, new = by_name["SYSID_THISMAV"], by_name["MAV_SYSID"]
    assert (old.param_value, old.param_type) == (new.param_value, new.param_type) == (1.0, m.MAV_PARAM_TYPE_INT16)
    gcs.received.clear()
    gcs.send(m.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1))
    got = gcs.wait_type("PARAM_VALUE")
    assert (got.param_id, got.param_value, got.param_index) == ("SYSID_THISMAV", 1.0, old.param_index)
    gcs.send(m.MAVLink_param_request_read_message(1, 1, b"", old.param_index))
    assert gcs.wait_type("PARAM_VALUE").param_id == "SYSID_THISMAV"
    for name, value in ((b"SYSID_THISMAV", 7.0), (b"MAV_SYSID", 9.0)):  # setting either changes both
        gcs.received.clear()
        gcs.send(m.MAVLink_param_set_message(1, 1, name, value, m.MAV_PARAM_TYPE_INT16))
        gcs.wait(lambda x: False, 0.2)
        echoed = [(x.param_id, x.param_value) for x in gcs.received if x.get_type() == "PARAM_VALUE"]
        other = "MAV_SYSID" if name == b"SYSID_THISMAV" else "SYSID_THISMAV"
        assert echoed == [(name.decode(), value), (other, value)]
        for read in (b"MAV_SYSID", b"SYSID_THISMAV"):
            gcs.received.clear()
            gcs.send(m.MAVLink_param_request_read_message(1, 1, read, -1))
            assert gcs.wait_type("PARAM_VALUE").param_value == value


def test_param_store_alias_resolves_to_its_parameter_and_clashes_refused():
    from sitl.params import ParamSpec, ParamStore

    changed = []
    ps = ParamStore(
        [ParamSpec(name="MAV_SYSID", param_type=4, default=1, min_value=1, max_value=255, aliases=("SYSID_THISMAV",)),
         ParamSpec(name="WP_RADIUS", param_type=4, default=90)],
        on_change=lambda name, value: changed.append((name, value)),
    )
    assert ps.names() == ["MAV_SYSID", "WP_RADIUS", "SYSID_THISMAV"] and len(ps) == 3
    assert ps.set("SYSID_THISMAV", 300.4) == 255.0  # clamped to MAV_SYSID's range
    assert changed == [("MAV_SYSID", 255.0)] and ps["MAV_SYSID"] == ps["SYSID_THISMAV"] == 255.0
    assert ps.names_of("SYSID_THISMAV") == ps.names_of("MAV_SYSID") == ["MAV_SYSID", "SYSID_THISMAV"]
    with pytest.raises(ValueError, match="twice"):
        ParamStore([ParamSpec(name="A", param_type=4, default=0, aliases=("B",)), ParamSpec(name="B", param_type=4, default=0)])


def _last_sys_status(gcs):
    gcs.wait(lambda x: False, 0.0)
    return [x for x in gcs.received if x.get_type() == "SYS_STATUS"][-1]


def test_sys_status_sensor_bits_as_arduplane(scenario):
    """Geofence present and healthy (MAVProxy reads a missing health bit as a breach), sensors healthy, control bits by mode."""
    sim, gcs = _sim(scenario, start="ground", gps_fix_delay_s=5.0)
    hw = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
          | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | m.MAV_SYS_STATUS_AHRS)
    nav = m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    att = m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    fence, gps, prearm = m.MAV_SYS_STATUS_GEOFENCE, m.MAV_SYS_STATUS_SENSOR_GPS, m.MAV_SYS_STATUS_PREARM_CHECK
    sim.advance(2.0)
    s = _last_sys_status(gcs)  # MANUAL on the ground, no fix yet
    assert s.onboard_control_sensors_present & (hw | fence | gps | prearm | nav | att) == hw | fence | gps | prearm | nav | att
    assert s.onboard_control_sensors_enabled & hw == hw and s.onboard_control_sensors_health & hw == hw
    assert s.onboard_control_sensors_health & fence and not s.onboard_control_sensors_enabled & fence
    assert s.onboard_control_sensors_enabled & gps and not s.onboard_control_sensors_health & gps
    assert s.onboard_control_sensors_enabled & prearm and not s.onboard_control_sensors_health & prearm
    assert s.onboard_control_sensors_enabled & (nav | att) == 0
    for x in gcs.received:  # enabled and healthy bits are always among the present ones (logging's health aside)
        if x.get_type() == "SYS_STATUS":
            assert x.onboard_control_sensors_enabled & ~x.onboard_control_sensors_present == 0
            assert x.onboard_control_sensors_health & ~x.onboard_control_sensors_present & ~m.MAV_SYS_STATUS_LOGGING == 0
    sim.advance(5.0)
    s = _last_sys_status(gcs)  # the fix: GPS and pre-arm healthy
    assert s.onboard_control_sensors_health & (gps | prearm | fence) == gps | prearm | fence
    assert gcs.set_mode(5) == m.MAV_RESULT_ACCEPTED  # FBWA: stabilised, no position control
    sim.advance(1.5)
    s = _last_sys_status(gcs)
    assert s.onboard_control_sensors_enabled & (nav | att) == att and s.onboard_control_sensors_health & att == att
    assert gcs.set_mode(12) == m.MAV_RESULT_ACCEPTED  # LOITER: position control too
    sim.advance(1.5)
    s = _last_sys_status(gcs)
    assert s.onboard_control_sensors_enabled & (nav | att) == nav | att
    assert s.onboard_control_sensors_health & (nav | att | fence) == nav | att | fence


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
