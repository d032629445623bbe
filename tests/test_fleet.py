"""The fleet: discovery, telemetry set-up with its fallback, lost vehicles (scripted vehicle end)."""

from __future__ import annotations

import pytest

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.mavlink.fleet import Fleet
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


def test_one_message_refused_does_not_abandon_the_others() -> None:
    """PX4 1.16 answers MAV_RESULT_FAILED for MISSION_CURRENT (not one of its streams) and accepts the rest."""
    gcs, veh = MemoryLink.pair(b_system=1)
    fleet = Fleet([gcs], download_on_discovery=False)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    veh.write(_hb(mav, autopilot=M.MAV_AUTOPILOT_PX4))
    fleet.poll(0.0)
    asked, rds = [], []
    for step in range(12):
        for m in _drain(veh):
            if m.get_type() == "REQUEST_DATA_STREAM":
                rds.append(m)
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                asked.append(int(m.param1))
                failed = int(m.param1) == M.MAVLINK_MSG_ID_MISSION_CURRENT
                result = M.MAV_RESULT_FAILED if failed else M.MAV_RESULT_ACCEPTED
                veh.write(M.MAVLink_command_ack_message(m.command, result, 0, 0, 255, 190).pack(mav))
        fleet.poll(0.1 * step)
    assert asked.index(M.MAVLINK_MSG_ID_MISSION_CURRENT) < asked.index(M.MAVLINK_MSG_ID_VFR_HUD)
    assert M.MAVLINK_MSG_ID_SYS_STATUS in asked
    assert rds == []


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


@pytest.mark.slow
@pytest.mark.integration
def test_a_silent_link_is_named_after_5_s_then_every_30_s_until_heard(caplog) -> None:
    """Lock-step on the daemon's protocol clock (a fake one) over a real UDP socket."""
    import logging
    import socket
    import time
    from pathlib import Path

    from gcs_planner.config.loader import load_scenario
    from gcs_planner.app.daemon import Daemon
    from gcs_planner.mavlink.link import PymavlinkLink
    from gcs_planner.tracks.feed import TrackIngest
    from gcs_planner.tracks.tracker import MultiTargetTracker

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "configs" / "paper.yaml")
    def free_port() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    quiet = PymavlinkLink(f"udpin:127.0.0.1:{free_port()}")
    heard = PymavlinkLink(f"udpin:127.0.0.1:{free_port()}")
    name = quiet.connection
    t = [100.0]
    daemon = Daemon(scenario, Fleet([quiet, heard]), None, TrackIngest(scenario.origin, MultiTargetTracker()),
                    clock=lambda: t[0], protocol_clock=lambda: t[0], runner=InlinePlanRunner())
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    caplog.set_level(logging.WARNING, logger="gcs_planner.mavlink.fleet")

    def notes() -> list[str]:
        return [r.getMessage() for r in caplog.records if "no MAVLink heard" in r.getMessage()]

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as radio:
        try:
            ticks = [1000]  # the clock in 0.1 s ticks, exact

            def step_to(t_end: float, *, send_to_heard: bool, send_to_quiet: bool = False) -> None:
                while ticks[0] / 10 < t_end - 1e-9:
                    t[0] = ticks[0] / 10
                    for link, send in ((heard, send_to_heard), (quiet, send_to_quiet)):
                        if send:
                            radio.sendto(_hb(mav), link.address)
                    if send_to_heard or send_to_quiet:
                        time.sleep(0.002)  # loopback delivery
                    daemon.step()
                    ticks[0] += 1

            step_to(104.9, send_to_heard=True)
            assert notes() == []
            step_to(105.05, send_to_heard=True)
            assert notes() == [f"link {name}: no MAVLink heard for 5 s (is the aircraft or radio on, the address and port right?)"]
            step_to(134.9, send_to_heard=True)
            assert len(notes()) == 1
            step_to(135.05, send_to_heard=True)
            assert len(notes()) == 2 and notes()[1].startswith(f"link {name}: no MAVLink heard for 35 s")
            assert all(heard.connection not in n for n in notes())
            step_to(136.0, send_to_heard=True, send_to_quiet=True)  # heard at last: no more notes
            assert daemon.fleet.last_heard_s[0] is not None
            step_to(145.0, send_to_heard=True, send_to_quiet=True)
            assert len(notes()) == 2
            # both go silent after having had traffic: a link-level note too, from each one's last frame
            step_to(150.05, send_to_heard=False)
            assert notes()[2:] == [f"link {name}: no MAVLink heard for 5 s (it had traffic before)",
                                   f"link {heard.connection}: no MAVLink heard for 5 s (it had traffic before)"]
        finally:
            daemon.fleet.close()


class _FailingLink(MemoryLink):
    """A memory link whose socket calls fail while ``failing`` is set (a dead radio, an ICMP refusal)."""

    failing = False

    def recv(self, timeout_s: float = 0.0):  # type: ignore[override]
        if self.failing:
            raise ConnectionRefusedError(111, "Connection refused")
        return super().recv(timeout_s)

    def send(self, msg) -> None:  # type: ignore[override]
        if self.failing:
            raise ConnectionRefusedError(111, "Connection refused")
        super().send(msg)


def test_a_failing_link_is_reported_once_not_on_every_pass_and_its_recovery_noted(caplog) -> None:
    gcs, veh = MemoryLink.pair(b_system=1)
    bad = _FailingLink.__new__(_FailingLink)
    bad.__dict__.update(gcs.__dict__)
    bad.failing = True
    fleet = Fleet([bad], download_on_discovery=False)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    with caplog.at_level("INFO", logger="gcs_planner.mavlink.fleet"):
        for step in range(200):
            fleet.poll(0.01 * step)
            fleet.tick(0.01 * step)
        warnings = [r for r in caplog.records if r.levelname == "WARNING" and "failed" in r.getMessage()]
        assert [r.getMessage() for r in warnings] == [
            "link 0: receive failed: [Errno 111] Connection refused",
            "link 0: send failed: [Errno 111] Connection refused",
        ]
        bad.failing = False
        veh.write(_hb(mav))
        assert [e.kind for e in fleet.poll(2.5)] == ["discovered"]
    assert any(r.getMessage() == "link 0: receive works again" for r in caplog.records)
    assert fleet.link_errors == {}  # sending worked again too (the telemetry set-up)
