"""The daemon commands the cameras of the built-in SITL: Gimbal v2 where there is a gimbal manager, ROI where not.

Lock-step over in-memory links (real MAVLink 2 frames), as tests/test_daemon_lockstep.py.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.app.daemon import Daemon, DaemonOptions
from gcs_planner.app.terminal import status_table
from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.gimbal import CameraControl
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.planning.camera import ground_aim
from gcs_planner.planning.gimbal import body_yaw_to_earth, vectors_from_pitch_yaw, wrap_deg
from gcs_planner.tracks.feed import TrackIngest
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.sim import Simulation
from sitl.testing import MemoryFeed

ROOT = Path(__file__).resolve().parents[1]




def _run(*, manager: bool, seconds: float = 14.0, options: DaemonOptions | None = None):
    config = load_config(ROOT / "configs" / "paper.yaml")
    scenario = config.scenario
    sim = Simulation(scenario, replace(config.runtime.sitl, start="airborne"), world=True, vehicles=2)
    feed = MemoryFeed()
    sim.add_feed(feed)
    for srv in sim.servers:
        srv.gimbal_manager = manager
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    fleet = Fleet([gcs], own_sysid=255)
    daemon = Daemon(scenario, fleet, feed, TrackIngest(scenario.origin, MultiTargetTracker()), options=options or DaemonOptions(),
                    clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s, runner=InlinePlanRunner())
    sent: list = []
    real_send = fleet.send

    def spy(i, msgs, **kw):
        sent.extend(msgs)
        real_send(i, msgs, **kw)

    fleet.send = spy  # type: ignore[method-assign]
    for _ in range(int(seconds * sim.settings.rate_hz)):
        sim.step()
        daemon.step()
    return scenario, sim, daemon, sent


@pytest.mark.slow
def test_gimbal_v2_commanded_and_the_mount_reaches_it() -> None:
    scenario, sim, daemon, sent = _run(manager=True)
    for _ in range(int(2.5 * sim.settings.rate_hz)):  # no new commands: the mounts settle on the last (90 deg/s)
        sim.step()
        daemon.fleet.poll(sim.now_s)  # what they report reaches the ground station
    pitchyaw = [m for m in sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    configure = [m for m in sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE]
    assert {m.target_system for m in configure} == set(sim.sysids())
    assert all((m.param1, m.param2) == (255, 190) for m in configure)  # explicit ids, not -2 (PX4 reads that as itself)
    # about twice a (simulated) second per aircraft once discovered
    per = {s: sum(1 for m in pitchyaw if m.target_system == s) for s in sim.sysids()}
    assert all(18 <= n <= 28 for n in per.values()), per
    for i, srv in enumerate(sim.servers):
        cc = daemon.cameras[srv.sysid]
        assert cc.method == "gimbal_v2" and srv.gimbal.primary == (255, 190)
        assert cc.commands_accepted >= cc.commands_sent - 2  # every ack ACCEPTED (the last in flight)
        # the mount reached the last command (earth-frame yaw held as the aircraft turns), within its slew
        pitch_cmd, yaw_cmd = cc.last_command
        heading = 90.0 - math.degrees(float(sim.state.psi_rad[i]))
        reached = srv.gimbal.attitude
        assert float(reached.pitch_deg[0]) == pytest.approx(pitch_cmd, abs=3.0)
        assert abs(float(wrap_deg(body_yaw_to_earth(reached.yaw_deg, heading)[0] - yaw_cmd))) < 10.0
        # and what the ground station shows is what the SITL reports
        assert cc.reached is not None and cc.reached.yaw_frame == "vehicle"
        assert cc.reached.pitch_deg == pytest.approx(float(reached.pitch_deg[0]), abs=3.0)
    rows = daemon.status()
    assert all(r.camera_method == "gimbal_v2" and r.camera.startswith("gimbal v2 p") for r in rows)
    assert "gimbal v2" in str(status_table(rows, tracks=0, plans=0).renderables[0].columns[-1]._cells)
    # the SITL's camera now looks along the mounts' boresights, not straight down
    bore = sim._camera_boresights()
    assert bore is not None and (bore[:, 2] > -0.999).any()


@pytest.mark.slow
def test_point_cameras_off_sends_no_camera_command() -> None:
    _, sim, daemon, sent = _run(manager=True, seconds=8.0, options=DaemonOptions(point_cameras=False))
    camera_cmds = {M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_CMD_DO_SET_ROI_LOCATION,
                   M.MAV_CMD_REQUEST_MESSAGE}
    assert not [m for m in sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.command in camera_cmds
                and (m.command != M.MAV_CMD_REQUEST_MESSAGE or int(m.param1) == M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION)]
    assert not [m for m in sent if m.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW"]
    assert daemon.cameras == {} and all(srv.gimbal.primary != (255, 190) for srv in sim.servers)
    assert all(r.camera_method == "" for r in daemon.status())


@pytest.mark.slow
def test_no_gimbal_manager_falls_back_to_roi_on_the_config_ground() -> None:
    scenario, sim, daemon, sent = _run(manager=False)
    assert not [m for m in sent if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    roi = [m for m in sent if m.get_type() == "COMMAND_INT" and m.command == M.MAV_CMD_DO_SET_ROI_LOCATION]
    assert roi and all(m.frame == M.MAV_FRAME_GLOBAL_INT for m in roi)
    assert all(m.z == pytest.approx(scenario.origin.alt_m) for m in roi)  # on the config's ground, above mean sea level
    for srv in sim.servers:
        assert daemon.cameras[srv.sysid].method == "roi"
        assert srv.gimbal.roi is not None and srv.gimbal.roi.z_m == pytest.approx(0.0, abs=0.5)
    assert all(r.camera_method == "roi" for r in daemon.status())


def test_discovery_falls_back_after_the_timeout_and_switches_on_a_late_answer() -> None:
    cc = CameraControl(target_system=3, probe_timeout_s=3.0)
    out = cc.start(0.0)
    assert out[0].command == M.MAV_CMD_REQUEST_MESSAGE and out[0].param1 == M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION
    assert len(cc.on_tick(1.0)) == 1 and len(cc.on_tick(2.0)) == 1 and cc.on_tick(2.5) == []
    cc.on_tick(3.0)
    assert cc.method == "roi"
    info = M.MAVLink_gimbal_manager_information_message(0, 0, 1, 0, 0, -math.pi / 2, 0, -math.pi, math.pi)
    info._header = type("H", (), {"srcSystem": 3, "srcComponent": 1})()  # as parsed from system 3
    cc.on_message(info, 4.0)
    assert cc.method == "gimbal_v2" and cc.device_id == 1


def test_refused_information_request_means_roi_at_once() -> None:
    cc = CameraControl(target_system=2)
    cc.start(0.0)
    ack = M.MAVLink_command_ack_message(M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_UNSUPPORTED, 0, 0, 255, 190)
    ack._header = type("H", (), {"srcSystem": 2, "srcComponent": 1})()
    cc.on_message(ack, 0.1)
    assert cc.method == "roi"


def test_denied_pointing_takes_control_again() -> None:
    cc = CameraControl(target_system=2)
    first = cc.point_gimbal(-30.0, 45.0, 0.0)
    assert [m.command for m in first] == [M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    assert first[1].param5 == M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK | M.GIMBAL_MANAGER_FLAGS_YAW_LOCK
    assert [m.command for m in cc.point_gimbal(-30.0, 45.0, 0.5)] == [M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    ack = M.MAVLink_command_ack_message(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_RESULT_DENIED, 0, 0, 255, 190)
    ack._header = type("H", (), {"srcSystem": 2, "srcComponent": 1})()
    cc.on_message(ack, 0.6)
    assert cc.last_ack == "DENIED"
    assert [m.command for m in cc.point_gimbal(-30.0, 45.0, 1.0)] == [M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]  # not before 5 s
    assert M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE in [m.command for m in cc.point_gimbal(-30.0, 45.0, 5.1)]


def test_ground_aim_meets_the_ground_along_the_boresight() -> None:
    uav = np.array([[0.0, 0.0, 100.0], [10.0, 0.0, 100.0], [0.0, 0.0, 100.0]])
    bore = np.vstack([vectors_from_pitch_yaw([-45.0, -90.0], [90.0, 0.0]), [[0.0, 1.0, 0.0]]])
    got = ground_aim(uav, bore, max_distance_m=800.0)
    assert got[0] == pytest.approx([100.0, 0.0], abs=1e-6)  # 45 deg down, east: 100 m east
    assert got[1] == pytest.approx([10.0, 0.0], abs=1e-6)  # straight down: below
    assert got[2] == pytest.approx([0.0, 800.0], abs=1e-6)  # level: the range along its azimuth
