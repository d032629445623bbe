"""The camera commanded on real autopilots, on the ground, through ``gcs-planner --connect``.

ArduPlane with a servo mount (``MNT1_TYPE`` 1, outputs 9 and 10 as tilt and pan: ArduPilot's
"Adding a Virtual Gimbal" set-up) is its own gimbal manager; PX4 with ``MNT_MODE_IN`` 4
(MAVLink gimbal protocol v2) and ``MNT_MODE_OUT`` 0 (AUX outputs) too.  Two targets on the
track feed sit 100 m north-east of the aircraft, 100 m below it (the config's origin is 100 m
below home), so the pointing is about 35 degrees down towards north-east.  The ground station's
tlog holds both directions: its commands, their acks, and the attitude the mount reports.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from autopilots import RunningAutopilot, start_arduplane, start_px4
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.planning.gimbal import pitch_yaw_from_quaternion, wrap_deg

pytestmark = [pytest.mark.autopilot, pytest.mark.integration, pytest.mark.slow]

_TARGETS_M = ((95.0, 105.0), (105.0, 95.0))  # ENU from the aircraft, on the config's ground
_BELOW_M = 100.0  # the config's origin (its ground) below the aircraft's home
_DURATION_S = 6.0  # status records at the start and at the end


def _config(path: Path, ap: RunningAutopilot) -> Path:
    """The aircraft over two targets; no search points, so that the cameras aim at the targets' centre exactly."""
    lat, lon, alt = ap.home
    path.write_text(f"""name: gimbal
origin: {{lat_deg: {lat}, lon_deg: {lon}, alt_m: {alt - _BELOW_M}}}
area: {{x_m: [-600, 600], y_m: [-600, 600]}}
city: {{buildings: []}}
airframe: {{speed_min_m_s: 15, speed_max_m_s: 28, turn_radius_min_m: 150, altitude_m: 200}}
camera: {{fov_deg: 60, range_max_m: 800, boresight: max_coverage, search_weight: 0}}
vehicles:
  - {{id: 1, sysid: {ap.sysid}, position_m: [0, 0], heading_deg: 0, speed_m_s: 22}}
targets:
  - {{id: 1, position_m: [300, 400]}}
planner: {{groups: 1, regroup_period_s: 60}}
""")
    return path


def _feed(port: int, origin: tuple[float, float, float], stop: threading.Event) -> None:
    """The two targets, one scan every 0.5 s, as a GMTI sensor sends them (README: GMTI track feed)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        scan = 0
        while not stop.is_set():
            lines = []
            for i, (x, y) in enumerate(_TARGETS_M, start=1):
                lat, lon, _ = enu_to_geodetic(x, y, 0.0, lat0_deg=origin[0], lon0_deg=origin[1], alt0_m=origin[2])
                lines.append({"v": 1, "kind": "detection", "t_s": 0.5 * scan, "scan": scan, "id": i, "lat_deg": round(float(lat), 7),
                              "lon_deg": round(float(lon), 7), "ve_m_s": 0.0, "vn_m_s": 0.0, "sigma_m": 5.0, "sigma_v_m_s": 0.5})
            lines.append({"v": 1, "kind": "scan", "t_s": 0.5 * scan, "scan": scan, "count": len(_TARGETS_M)})
            s.sendto(("\n".join(json.dumps(x) for x in lines) + "\n").encode(), ("127.0.0.1", port))
            scan += 1
            stop.wait(0.5)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _fly(ap: RunningAutopilot, tmp_path: Path) -> tuple[list[dict], list]:
    """Run the ground station as a user does; return its JSON log records and the tlog's messages."""
    t0 = time.monotonic()
    cfg = _config(tmp_path / "gimbal.yaml", ap)
    port = _free_udp_port()
    lat, lon, alt = ap.home
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(port, (lat, lon, alt - _BELOW_M), stop), daemon=True)
    feeder.start()
    tlog = tmp_path / "gcs.tlog"
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "gcs_planner.app.cli", "--connect", ap.connect, "--config", str(cfg),
             "--tracks", f"udp:127.0.0.1:{port}", "--duration", f"{_DURATION_S:g}", "--json-log", "--tlog", str(tlog)],
            capture_output=True, text=True, timeout=_DURATION_S + 30,
        )
    finally:
        stop.set()
        feeder.join(timeout=2)
    assert proc.returncode == 0, proc.stderr[-3000:] + "\n" + ap.tail()
    print(f"{ap.flavour}: gcs-planner ran {time.monotonic() - t0:.1f} s; SITL ready after {ap.gps_fix_s:.1f} s")
    records = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    msgs = []
    while (m := mlog.recv_match()) is not None:
        msgs.append(m)
    return records, msgs


def _expected_pointing() -> tuple[float, float]:
    """Pitch and earth-frame yaw towards the targets' middle (the cone holds both)."""
    x, y = np.mean(_TARGETS_M, axis=0)
    return math.degrees(math.atan2(-_BELOW_M, math.hypot(x, y))), math.degrees(math.atan2(x, y))


def _check(records: list[dict], msgs: list, ap: RunningAutopilot) -> dict[str, float]:
    pitch_want, yaw_want = _expected_pointing()
    found = [r for r in records if r.get("event") == "camera"]
    assert found and found[0]["method"] == "gimbal_v2", f"camera discovery: {found}"
    status = [r for r in records if r.get("event") == "status" and r.get("camera_method")]
    assert status and status[-1]["camera_method"] == "gimbal_v2", f"status records: {status}"
    ours = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255]
    pitchyaw = [m for m in ours if m.command == mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    assert len(pitchyaw) >= 10, f"{len(pitchyaw)} pointing commands in {_DURATION_S:g} s"
    last = pitchyaw[-1]
    assert last.param1 == pytest.approx(pitch_want, abs=2.0) and wrap_deg(last.param2 - yaw_want) == pytest.approx(0.0, abs=2.0), \
        (last.param1, last.param2, pitch_want, yaw_want)
    assert int(last.param5) & mavutil.mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK  # earth-frame yaw
    configure = [m for m in ours if m.command == mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE]
    assert configure and configure[0].param1 == 255, "control taken with the ground station's own ids"
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == ap.sysid
            and m.command in (mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE)]
    results = {(m.command, m.result) for m in acks}
    assert (mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0) in results, results
    pitchyaw_results = [m.result for m in acks if m.command == mavutil.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    assert len(pitchyaw_results) >= 5 and set(pitchyaw_results) == {0}, f"PITCHYAW acks: {pitchyaw_results}"
    # the mount's reported attitude, its yaw turned into the earth frame with the vehicle's heading
    heading = [m.heading for m in msgs if m.get_type() == "VFR_HUD" and m.get_srcSystem() == ap.sysid]
    att = [m for m in msgs if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS" and m.get_srcSystem() == ap.sysid]
    assert att and heading, "no GIMBAL_DEVICE_ATTITUDE_STATUS or VFR_HUD"
    a = att[-1]
    pitch, yaw = (float(v[0]) for v in pitch_yaw_from_quaternion(np.array([a.q])))
    flags = int(a.flags)
    earth_frame = bool(flags & mavutil.mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) or (
        not flags & mavutil.mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME and flags & mavutil.mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK)
    yaw_earth = yaw if earth_frame else yaw + heading[-1]
    return {"pitch": pitch, "yaw_earth": float(wrap_deg(yaw_earth)), "pitch_want": pitch_want, "yaw_want": yaw_want,
            "flags": flags, "commands": len(pitchyaw)}


def test_arduplane_mount_follows_gimbal_v2_commands(tmp_path: Path) -> None:
    mount = {"MNT1_TYPE": 1, "SERVO9_FUNCTION": 7, "SERVO10_FUNCTION": 6, "MNT1_PITCH_MIN": -90, "MNT1_PITCH_MAX": 0,
             "MNT1_YAW_MIN": -180, "MNT1_YAW_MAX": 180}
    ap = start_arduplane(tmp_path / "ap", params=mount)
    try:
        records, msgs = _fly(ap, tmp_path)
        got = _check(records, msgs, ap)
    finally:
        ap.stop()
    # ArduPilot reports roll/pitch from the horizon and yaw in the vehicle frame (flag 32)
    assert got["flags"] & mavutil.mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, got
    assert got["pitch"] == pytest.approx(got["pitch_want"], abs=3.0), got
    assert float(wrap_deg(got["yaw_earth"] - got["yaw_want"])) == pytest.approx(0.0, abs=5.0), got


def test_px4_gimbal_v2_commands_acknowledged(tmp_path: Path) -> None:
    ap = start_px4(tmp_path / "px4", params={"MNT_MODE_IN": 4, "MNT_MODE_OUT": 0})
    try:
        records, msgs = _fly(ap, tmp_path)
        got = _check(records, msgs, ap)
        status = [m for m in msgs if m.get_type() == "GIMBAL_MANAGER_STATUS" and m.get_srcSystem() == ap.sysid]
    finally:
        ap.stop()
    assert status and (status[-1].primary_control_sysid, status[-1].primary_control_compid) == (255, 190), status[-1:]
    # PX4 (AUX output) reports the setpoint it drives the outputs to: the commanded pitch
    assert got["pitch"] == pytest.approx(got["pitch_want"], abs=3.0), got
    assert float(wrap_deg(got["yaw_earth"] - got["yaw_want"])) == pytest.approx(0.0, abs=5.0), got
