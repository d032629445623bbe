"""Real clients over real loopback sockets: pymavlink, MAVSDK, MAVProxy, and the CLI."""

from __future__ import annotations

import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import MemoryLink, PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from sitl.settings import SitlSettings
from sitl.sim import Simulation, run
from sitl.testing import LockstepGcs, loiter_mission

pytestmark = pytest.mark.integration


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def test_pymavlink_client_upload_readback_auto_loiter(scenario):
    """Lock-step over a real UDP socket: the SITL listens, pymavlink's mavutil connects."""
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    sim.attach(server)
    port = server.address[1]
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:

        def wait(pred, timeout_s=10.0):
            end = sim.now_s + timeout_s
            while sim.now_s < end:
                msg = client.recv_match(blocking=False)
                while msg is not None:
                    if pred(msg):
                        return msg
                    msg = client.recv_match(blocking=False)
                sim.step()
            return None

        client.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        # past INITIALISING: before that uploads are refused with NO_SPACE, as ArduPlane refuses them
        hb = wait(lambda x: x.get_type() == "HEARTBEAT" and x.system_status != m.MAV_STATE_BOOT)
        assert (hb.type, hb.autopilot) == (m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.get_srcSystem() == 1
        items = loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0, waypoint_m=(100.0, 250.0))
        client.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            msg = wait(lambda x: x.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"))
            assert msg is not None
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == m.MAV_MISSION_ACCEPTED
                break
            client.mav.send(items[msg.seq])
        client.mav.mission_request_list_send(1, 1, 0)
        count = wait(lambda x: x.get_type() == "MISSION_COUNT")
        assert count.count == len(items)
        back = []
        for seq in range(count.count):
            client.mav.mission_request_int_send(1, 1, seq, 0)
            back.append(wait(lambda x, seq=seq: x.get_type() == "MISSION_ITEM_INT" and x.seq == seq))
        client.mav.mission_ack_send(1, 1, 0, 0)
        for sent, got in zip(items[1:], back[1:], strict=True):
            assert (got.command, got.x, got.y, got.param3) == (sent.command, sent.x, sent.y, sent.param3)
            assert got.frame == 3 and got.z == pytest.approx(sent.z, abs=0.01)
        client.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 10, 0, 0, 0, 0, 0)
        ack = wait(lambda x: x.get_type() == "COMMAND_ACK")
        assert (ack.command, ack.result) == (m.MAV_CMD_DO_SET_MODE, m.MAV_RESULT_ACCEPTED)
        hb = wait(lambda x: x.get_type() == "HEARTBEAT" and x.custom_mode == 10)
        assert hb is not None
        assert wait(lambda x: x.get_type() == "MISSION_ITEM_REACHED" and x.seq == 1, 120.0) is not None
        sim.advance(180.0)
        dists = []
        for _ in range(60):
            pos = wait(lambda x: x.get_type() == "GLOBAL_POSITION_INT")
            p = sim.truth().aircraft_xyz_m[0]
            dists.append(math.hypot(p[0] - 250.0, p[1] - 350.0))
        assert pos.relative_alt == pytest.approx(100_000, abs=2_000)
        assert max(abs(d - 200.0) for d in dists) <= 20.0
    finally:
        client.close()
        sim.close()


class _Runner:
    """Simulations paced in a background thread (for clients that run on wall time)."""

    def __init__(self, scenario) -> None:
        self.scenario = scenario
        self._running: list[tuple[Simulation, threading.Event, threading.Thread]] = []

    def make(self, settings: SitlSettings) -> tuple[Simulation, int]:
        sim = Simulation(self.scenario, settings, vehicles=1, world=False)
        port = _free_udp_port()
        sim.attach(PymavlinkLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1))
        return sim, port

    def go(self, sim: Simulation, speedup: float) -> None:
        stop = threading.Event()
        th = threading.Thread(target=run, kwargs={"sim": sim, "speedup": speedup, "stop": stop}, daemon=True)
        th.start()
        self._running.append((sim, stop, th))

    def close(self) -> None:
        for sim, stop, th in self._running:
            stop.set()
            th.join(5.0)
            sim.close()


@pytest.fixture()
def runner(scenario):
    r = _Runner(scenario)
    yield r
    r.close()


@pytest.mark.slow
def test_mavsdk_connect_telemetry_mission_raw_arm_start(scenario, runner):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    sim, port = runner.make(SitlSettings(start="ground"))
    md = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(md.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        runner.go(sim, speedup=5.0)
        system = md.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == 1
        tel, mission, action = Telemetry(system), MissionRaw(system), Action(system)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not abs(tel.position().latitude_deg) > 1.0:  # NaN until the first position
            time.sleep(0.1)
        assert tel.position().latitude_deg == pytest.approx(55.87, abs=0.01)
        while time.monotonic() < deadline and tel.flight_mode() != FlightMode.MANUAL:  # INITIALISING first
            time.sleep(0.1)
        assert tel.flight_mode() == FlightMode.MANUAL
        raw = loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0, waypoint_m=(300.0, 250.0))
        takeoff = m.MAVLink_mission_item_int_message(1, 1, 1, 6, m.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 60.0, 0)
        raw.insert(1, takeoff)
        items = [
            MissionItem(seq=i, frame=x.frame, command=x.command, current=int(i == 0), autocontinue=1, param1=x.param1, param2=x.param2,
                        param3=x.param3, param4=x.param4, x=x.x, y=x.y, z=x.z, mission_type=0)
            for i, x in enumerate(raw)
        ]
        mission.upload_mission(items)
        back = mission.download_mission()
        assert [b.command for b in back] == [16, 22, 16, 17]
        assert [(b.x, b.y) for b in back[2:]] == [(x.x, x.y) for x in raw[2:]]
        assert [b.frame for b in back[1:]] == [3, 3, 3]
        action.arm()
        mission.start_mission()
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not (tel.flight_mode() == FlightMode.MISSION and tel.position().relative_altitude_m > 20.0):
            time.sleep(0.2)
        assert tel.flight_mode() == FlightMode.MISSION
        assert tel.armed()
        assert sim.truth().aircraft_xyz_m[0, 2] > 20.0
    finally:
        md.destroy()


@pytest.mark.slow
def test_mavproxy_lists_waypoints_and_changes_mode(scenario, runner, tmp_path):
    sim, port = runner.make(SitlSettings())
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    assert LockstepGcs(sim, gcs).upload(loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0)) == 0
    runner.go(sim, speedup=2.0)
    text = _mavproxy(
        port,
        tmp_path,
        "repeat add 2 wp list; repeat add 2 mode AUTO",
        lambda t: "p3=200.0" in t and "DO_SET_MODE: ACCEPTED" in t and sim.truth().modes[0] == "AUTO",
        20.0,
    )
    assert "Requesting 2 waypoints" in text
    assert any(line.startswith("17 3 ") and "p3=200.0" in line for line in text.splitlines())
    assert "DO_SET_MODE: ACCEPTED" in text
    assert sim.truth().modes[0] == "AUTO"


def _mavproxy(port: int, tmp_path, commands: str, done, timeout_s: float) -> str:
    """Run MAVProxy against ``udp:127.0.0.1:PORT`` until ``done(text)`` or the timeout; its console output."""
    cmd = [sys.executable, "-m", "MAVProxy.mavproxy", "--master", f"udp:127.0.0.1:{port}", "--non-interactive",
           "--no-state", "--state-basedir", str(tmp_path), "--cmd", commands]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp_path, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline and not done("".join(lines)):
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    reader.join(2.0)
    return "".join(lines)


@pytest.mark.slow
def test_mavproxy_sees_fence_healthy_and_sysid_under_both_names(scenario, runner, tmp_path):
    """Issue 12: no "fence breach" on connecting; `param show SYSID*` finds SYSID_THISMAV; setting it sets MAV_SYSID.

    ``param_ftp`` is off only to skip MAVProxy's 12 s FTP attempt (the SITL has no MAVLink FTP);
    the parameters then come from PARAM_REQUEST_LIST as they do after that timeout.
    """
    sim, port = runner.make(SitlSettings())
    runner.go(sim, speedup=1.0)
    shows_set = re.compile(r"^MAV_SYSID\s+7\.0$", re.MULTILINE)
    shows_old = re.compile(r"^SYSID_THISMAV\s+[17]\.0$", re.MULTILINE)  # in the fetched list (1 until the set)
    text = _mavproxy(
        port,
        tmp_path,
        "set param_ftp 0; repeat add 1 param show SYSID*; repeat add 1 param set SYSID_THISMAV 7; repeat add 1 param show MAV_SYSID",
        lambda t: bool(shows_set.search(t) and shows_old.search(t)) and sim.now_s > 6.0,
        20.0,
    )
    assert "fence breach" not in text
    assert "fence present" in text  # MAVProxy's fence module did read SYS_STATUS
    assert shows_old.search(text), text
    assert shows_set.search(text), text
    assert sim.servers[0].params["MAV_SYSID"] == sim.servers[0].params["SYSID_THISMAV"] == 7.0


def _attach_memory(sim):
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    return gcs


def _readme_mavsdk_example() -> str:
    readme = open("README.md", encoding="utf-8").read()
    blocks = [b for b in re.findall(r"^```python\n(.*?)^```$", readme, re.MULTILINE | re.DOTALL) if "Mavsdk(" in b]
    assert len(blocks) == 1, "README should hold exactly one MAVSDK example"
    return blocks[0]


@pytest.mark.slow
def test_readme_mavsdk_example_runs_against_the_sitl(scenario, runner, tmp_path):
    """README's MAVSDK example, as printed there (only its port changed), against the SITL in a real process."""
    code = _readme_mavsdk_example()
    assert code.count("14550") == 3
    sim, port = runner.make(SitlSettings())
    assert LockstepGcs(sim, _attach_memory(sim)).upload(loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0)) == 0
    script = tmp_path / "example.py"
    script.write_text(code.replace("14550", str(port)), encoding="utf-8")
    runner.go(sim, speedup=2.0)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=30, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    assert re.fullmatch(r"sysid 1: 55\.87\d+ -4\.2\d+, \d+ m", lines[0]), lines
    items = [ln.split() for ln in lines[1:]]
    assert [(it[0], it[2]) for it in items] == [("0", "16"), ("1", "17")], lines  # home, then the loiter
    assert items[0][1] == "0" and items[1][1] == "3"  # home in frame 0: what MAVSDK's Mission plugin refuses
