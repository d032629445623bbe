"""The fleet: discovery, telemetry set-up with its fallback, lost vehicles (scripted vehicle end)."""

from __future__ import annotations

from gcs_planner.fleet import Fleet
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M


def _hb(mav: M.MAVLink, vtype: int = M.MAV_TYPE_FIXED_WING, autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA) -> bytes:
    return M.MAVLink_heartbeat_message(vtype, autopilot, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10, 4, 3).pack(mav)


def _drain(link: MemoryLink) -> list[M.MAVLink_message]:
    out = []
    while (msg := link.recv(0.0)) is not None:
        out.append(msg)
    return out


def test_set_message_interval_refused_falls_back_to_request_data_stream() -> None:
    gcs, veh = MemoryLink.pair(b_system=1)
    fleet = Fleet([gcs], download_on_discovery=False)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    veh.write(_hb(mav))
    events = fleet.poll(0.0)
    assert [e.kind for e in events] == ["discovered"]
    sent = _drain(veh)
    cmd = next(m for m in sent if m.get_type() == "COMMAND_LONG")
    assert cmd.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and cmd.param1 == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert cmd.param2 == 200_000  # 5 Hz
    veh.write(M.MAVLink_command_ack_message(cmd.command, M.MAV_RESULT_UNSUPPORTED, 0, 0, 255, 190).pack(mav))
    fleet.poll(0.1)
    sent = _drain(veh)
    rds = [m for m in sent if m.get_type() == "REQUEST_DATA_STREAM"]
    assert len(rds) == 1 and rds[0].req_stream_id == M.MAV_DATA_STREAM_ALL and rds[0].start_stop == 1


def test_set_message_interval_accepted_asks_for_every_stream() -> None:
    gcs, veh = MemoryLink.pair(b_system=1)
    fleet = Fleet([gcs], download_on_discovery=False)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    veh.write(_hb(mav))
    fleet.poll(0.0)
    asked = []
    for step in range(10):
        for m in _drain(veh):
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                asked.append(int(m.param1))
                veh.write(M.MAVLink_command_ack_message(m.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190).pack(mav))
        fleet.poll(0.1 * step)
    assert M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in asked and M.MAVLINK_MSG_ID_MISSION_CURRENT in asked


def test_ground_stations_and_cameras_are_not_vehicles_and_silence_means_lost() -> None:
    gcs, veh = MemoryLink.pair(b_system=1)
    fleet = Fleet([gcs], heartbeat_timeout_s=2.0, download_on_discovery=False)
    other_gcs = M.MAVLink(None, srcSystem=200, srcComponent=190)
    veh.write(_hb(other_gcs, vtype=M.MAV_TYPE_GCS, autopilot=M.MAV_AUTOPILOT_INVALID))
    plane = M.MAVLink(None, srcSystem=1, srcComponent=1)
    veh.write(_hb(plane))
    fleet.poll(0.0)
    assert set(fleet.vehicles) == {1} and 200 in fleet.others
    assert [e.kind for e in fleet.tick(1.0)] == []
    assert [e.kind for e in fleet.tick(2.5)] == ["lost"]
    veh.write(_hb(plane))
    assert "recovered" in [e.kind for e in fleet.poll(3.0)]
    # our own heartbeat goes out on every link
    assert any(m.get_type() == "HEARTBEAT" and m.type == M.MAV_TYPE_GCS for m in _drain(veh))
