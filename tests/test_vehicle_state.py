"""Vehicle telemetry state and the command state machine, on scripted messages."""

from __future__ import annotations

import math

import pytest

from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.mavlink.mission_protocol import RetryPolicy
from gcs_planner.mavlink.vehicle import CommandMachine, VehicleState, mode_name, set_mode_command


def _from(sysid: int, m: M.MAVLink_message) -> M.MAVLink_message:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return M.MAVLink(None).parse_buffer(m.pack(mav))[0]


def _hb(autopilot: int, custom_mode: int, armed: bool = False) -> M.MAVLink_message:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return _from(1, M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, autopilot, base, custom_mode, M.MAV_STATE_ACTIVE, 3))


def test_ardupilot_and_px4_mode_names() -> None:
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_name("ardupilot", flag, 10) == "AUTO"
    assert mode_name("ardupilot", flag, 16) == "INITIALISING"
    assert mode_name("px4", flag, (4 << 16) | (4 << 24)) == "AUTO.MISSION"
    assert set_mode_command("ardupilot", "AUTO")[1][:2] == (1.0, 10.0)
    assert set_mode_command("px4", "AUTO.MISSION")[1][:3] == (1.0, 4.0, 4.0)


def test_position_counts_only_after_fix() -> None:
    v = VehicleState(sysid=1)
    v.handle(_hb(M.MAV_AUTOPILOT_ARDUPILOTMEGA, 10, armed=True), 1.0)
    v.handle(_from(1, M.MAVLink_global_position_int_message(1000, 0, 0, 0, 0, 0, 0, 0, 0)), 1.1)
    snap = v.snapshot()
    assert snap.flavour == "ardupilot" and snap.fixed_wing and snap.armed and snap.mode == "AUTO"
    assert not snap.position_valid
    v.handle(_from(1, M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)), 1.2)
    v.handle(_from(1, M.MAVLink_global_position_int_message(2000, 558721000, -42882000, 100000, 100000, 1000, 2000, 0, 0)), 1.3)
    snap = v.snapshot()
    assert snap.position_valid
    assert snap.lat_deg == pytest.approx(55.8721) and snap.alt_rel_m == pytest.approx(100.0)
    # NED velocity: 10 m/s north, 20 m/s east -> ENU course atan2(north, east)
    assert snap.course_rad == pytest.approx(math.atan2(10.0, 20.0))
    assert snap.ground_speed_m_s == pytest.approx(math.hypot(10, 20))


def test_reboot_is_detected_from_boot_time() -> None:
    v = VehicleState(sysid=1)
    assert not v.handle(_from(1, M.MAVLink_global_position_int_message(600_000, 1, 1, 0, 0, 0, 0, 0, 0)), 1.0)
    v.handle(_from(1, M.MAVLink_mission_current_message(3, 0, 0, 0)), 1.0)
    assert v.handle(_from(1, M.MAVLink_global_position_int_message(1_500, 1, 1, 0, 0, 0, 0, 0, 0)), 2.0)
    snap = v.snapshot()
    assert snap.reboots == 1 and snap.mission_seq == -1


def test_command_ack_accepted_after_a_retry() -> None:
    cmd, params = set_mode_command("ardupilot", "AUTO")
    c = CommandMachine(cmd, params, target_system=1, policy=RetryPolicy(timeout_s=1.0, retries=2))
    first = c.start(0.0)[0]
    assert first.get_type() == "COMMAND_LONG" and first.confirmation == 0
    again = c.on_tick(1.01)[0]
    assert again.confirmation == 1
    c.on_message(_from(1, M.MAVLink_command_ack_message(cmd, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)), 1.2)
    assert c.result.ok


def test_command_denied_and_timeout() -> None:
    c = CommandMachine(M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0), target_system=1)
    c.start(0.0)
    c.on_message(_from(1, M.MAVLink_command_ack_message(M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)), 0.1)
    assert not c.done  # an ACK for another command does not count
    c.on_message(_from(1, M.MAVLink_command_ack_message(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_DENIED, 0, 0, 255, 190)), 0.2)
    assert c.done and not c.result.ok and c.result.reason == "MAV_RESULT_DENIED"
    t = CommandMachine(M.MAV_CMD_DO_REPOSITION, (-1, 1, 200, 0, 558721000, -42882000, 100), target_system=1, use_int=True,
                       policy=RetryPolicy(timeout_s=0.5, retries=1))
    assert t.start(0.0)[0].get_type() == "COMMAND_INT"
    t.on_tick(0.6)
    t.on_tick(1.2)
    assert t.result.reason == "timeout"
