"""Altitudes mean what the config says: ``origin.alt_m + altitude`` above mean sea level.

The missions fly in MAV_FRAME_GLOBAL_INT, so an aircraft whose home is 40 m above the
config's origin still flies the planned height above the origin (a frame relative to
home would put it 40 m too high).  The built-in SITL reads the frames as ArduPilot does
(0, 2 and 5 absolute, 3 and 6 above home) and can start with its home above the origin
(``sitl.home_above_origin_m``).
"""

from __future__ import annotations

import socket
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.app.mission_record import MissionRecord
from gcs_planner.app.runtime import build_daemon
from gcs_planner.config.loader import load_config, load_scenario
from gcs_planner.errors import SitlError
from gcs_planner.mavlink.link import MavMessage, MemoryLink, PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.model import Origin
from gcs_planner.settings import LinkSettings
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, loiter_mission

ROOT = Path(__file__).resolve().parents[1]
HOME_ABOVE_ORIGIN_M = 40.0
ORIGIN_ALT_M = 25.0  # not 0, so that "above mean sea level" and "above the origin" differ


def _scenario():
    s = load_scenario(ROOT / "configs" / "paper.yaml")
    o = s.origin
    return replace(s, origin=Origin(lat_deg=o.lat_deg, lon_deg=o.lon_deg, alt_m=ORIGIN_ALT_M))


def _lockstep(scenario, **kw) -> tuple[Simulation, LockstepGcs]:
    sim = Simulation(scenario, SitlSettings(home_above_origin_m=HOME_ABOVE_ORIGIN_M, **kw), vehicles=1, world=False)
    gcs_end, veh_end = MemoryLink.pair()
    sim.attach(veh_end)
    return sim, LockstepGcs(sim, gcs_end)


def test_sitl_reads_frames_as_ardupilot_with_home_above_the_origin() -> None:
    sim, _ = _lockstep(_scenario())
    ap = sim.autopilots[0]
    home_amsl = ORIGIN_ALT_M + HOME_ABOVE_ORIGIN_M
    assert ap.home_amsl_m == home_amsl
    for frame in (m.MAV_FRAME_GLOBAL, m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_MISSION):  # absolute, AP_Mission's reading
        assert ap.height_m(ORIGIN_ALT_M + 100.0, frame) == pytest.approx(100.0 - HOME_ABOVE_ORIGIN_M)
    for frame in (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                  m.MAV_FRAME_GLOBAL_TERRAIN_ALT, m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):  # above home / the flat ground
        assert ap.height_m(100.0, frame) == 100.0


def test_sitl_reports_home_and_positions_above_its_raised_home() -> None:
    sim, gcs = _lockstep(_scenario())
    home = gcs.wait_type("HOME_POSITION", 5.0)
    assert home is not None and home.altitude == round((ORIGIN_ALT_M + HOME_ABOVE_ORIGIN_M) * 1000)
    pos = gcs.wait_type("GLOBAL_POSITION_INT", 5.0)
    assert pos is not None
    planned = sim.vehicles[0].alt_m  # configured above the origin, and started there
    assert pos.alt == pytest.approx((ORIGIN_ALT_M + planned) * 1000, abs=300)
    assert pos.relative_alt == pytest.approx((planned - HOME_ABOVE_ORIGIN_M) * 1000, abs=300)
    truth = sim.truth()
    assert truth.aircraft_xyz_m[0, 2] == pytest.approx(planned, abs=0.3)  # ground truth stays above the origin


@pytest.mark.slow
def test_sitl_flies_an_absolute_loiter_at_its_altitude_and_a_relative_one_above_home() -> None:
    scenario = _scenario()
    sim, gcs = _lockstep(scenario)
    for frame, z, height in ((m.MAV_FRAME_GLOBAL_INT, ORIGIN_ALT_M + 120.0, 120.0 - HOME_ABOVE_ORIGIN_M),
                             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 120.0, 120.0)):
        items = loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, z)
        items[-1] = m.MAVLink_mission_item_int_message(1, 1, 1, frame, 17, 0, 1, 0, 0, 200.0, 0, items[-1].x, items[-1].y, z, 0)
        assert gcs.upload(items) == m.MAV_MISSION_ACCEPTED
        assert gcs.set_mode(10) == m.MAV_RESULT_ACCEPTED  # AUTO
        gcs.send(m.MAVLink_mission_set_current_message(1, 1, 1))  # (re)start the loiter, as ArduPlane needs
        gcs.wait(lambda msg: False, 60.0)  # climb or descend, and settle
        pos = gcs.wait_type("GLOBAL_POSITION_INT", 2.0)
        assert pos is not None
        assert pos.relative_alt == pytest.approx(height * 1000, abs=1500), frame
        assert pos.alt == pytest.approx((ORIGIN_ALT_M + HOME_ABOVE_ORIGIN_M + height) * 1000, abs=1500), frame


def test_an_airborne_start_below_the_raised_home_is_refused() -> None:
    scenario = _scenario()
    with pytest.raises(SitlError, match="home_above_origin_m"):
        Simulation(scenario, SitlSettings(home_above_origin_m=500.0), vehicles=1, world=False)


# --------------------------------------------------------------------- end to end


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Tap:
    """The ground station's real UDP link, keeping what the aircraft reports of its position and home."""

    def __init__(self, link: PymavlinkLink) -> None:
        self.link = link
        self.positions: list[MavMessage] = []
        self.homes: list[MavMessage] = []

    def send(self, msg: MavMessage) -> None:
        self.link.send(msg)

    def write(self, data: bytes) -> None:
        self.link.write(data)

    def recv(self, timeout_s: float = 0.0) -> MavMessage | None:
        msg = self.link.recv(timeout_s)
        if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
            self.positions.append(msg)
        elif msg is not None and msg.get_type() == "HOME_POSITION":
            self.homes.append(msg)
        return msg

    def close(self) -> None:
        self.link.close()


@pytest.mark.slow
@pytest.mark.integration
def test_daemon_flies_origin_alt_plus_altitude_from_a_home_40_m_above_the_origin() -> None:
    """Take-off from a home 40 m above the origin, over real UDP, in lock-step: on its circle
    the aircraft reports GLOBAL_POSITION_INT.alt = origin.alt_m + the planned altitude and
    relative_alt 40 m less, the same height above the origin as from a home at the origin."""
    config = load_config(ROOT / "configs" / "paper.yaml")
    scenario = _scenario()
    scenario = replace(scenario, vehicles=scenario.vehicles[:1], planner=replace(scenario.planner, regroup_period_s=1000.0))
    planned = scenario.airframe.altitude_m
    sim = Simulation(scenario, SitlSettings(start="ground", home_above_origin_m=HOME_ABOVE_ORIGIN_M), world=False)
    port = _free_port()
    sim.attach(PymavlinkLink(f"udpin:127.0.0.1:{port}", source_system=sim.sysids()[0], source_component=1))
    tap = _Tap(PymavlinkLink(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190))
    runtime = replace(config.runtime, link=LinkSettings(sysid=255, heartbeat_timeout_s=5.0))
    daemon = build_daemon(scenario, runtime, links=[tap], takeoff=True, clock=lambda: sim.now_s,
                          protocol_clock=lambda: sim.now_s, record=MissionRecord(None), runner=InlinePlanRunner())
    try:
        jobs = []  # every mission the daemon uploaded (the first with the takeoff; then its radius corrections)
        for _ in range(int(150.0 * sim.settings.rate_hz)):
            sim.step()
            daemon.step()
            for r in daemon.fleet.vehicles.values():
                if r.job is not None and (not jobs or jobs[-1] is not r.job):
                    jobs.append(r.job)
        rec = daemon.fleet.vehicles[sim.sysids()[0]]
        assert rec.last_upload.startswith("ok"), rec.last_upload
        assert jobs and jobs[0].items[1].command == m.MAV_CMD_NAV_TAKEOFF
        for job in jobs:  # after ArduPilot's home item, every item absolute at origin.alt_m + the planned altitude
            assert all(it.frame == m.MAV_FRAME_GLOBAL_INT and it.z == ORIGIN_ALT_M + planned for it in job.items[1:])
        assert sim.truth().modes[0] == "AUTO"
        assert tap.homes and tap.homes[-1].altitude == round((ORIGIN_ALT_M + HOME_ABOVE_ORIGIN_M) * 1000)
        cx, cy, r, *_ = rec.circle
        last = [p for p in tap.positions if p.time_boot_ms >= tap.positions[-1].time_boot_ms - 30_000]  # the last 30 s
        lat0, lon0 = scenario.origin.lat_deg, scenario.origin.lon_deg
        from gcs_planner.geo import geodetic_to_enu

        e, n, _ = geodetic_to_enu(np.array([p.lat for p in last]) * 1e-7, np.array([p.lon for p in last]) * 1e-7,
                                  np.zeros(len(last)), lat0_deg=lat0, lon0_deg=lon0, alt0_m=ORIGIN_ALT_M)
        assert np.all(np.abs(np.hypot(e - cx, n - cy) - r) < 0.15 * r), "on its circle"
        alt = np.array([p.alt for p in last]) * 1e-3
        rel = np.array([p.relative_alt for p in last]) * 1e-3
        # the SITL's altitude hold settles to within centimetres in level flight; 1.5 m covers
        # the climb's last metres and the millimetre rounding of the message
        assert np.all(np.abs(alt - (ORIGIN_ALT_M + planned)) < 1.5), (alt.min(), alt.max())
        assert np.all(np.abs(rel - (planned - HOME_ABOVE_ORIGIN_M)) < 1.5), (rel.min(), rel.max())
    finally:
        daemon.close(grace_s=0.5)
        sim.close()


def test_daemon_warns_once_when_the_planned_altitude_is_barely_above_a_home(caplog: pytest.LogCaptureFixture) -> None:
    """A home 95 m above the origin and a plan 100 m above it: the takeoff would climb 5 m, less
    than the 10 m at which the daemon counts an aircraft airborne. One WARNING line says so."""
    from gcs_planner.app.daemon import Daemon, DaemonOptions
    from gcs_planner.mavlink.fleet import Fleet
    from gcs_planner.tracks.feed import TrackIngest
    from gcs_planner.tracks.tracker import MultiTargetTracker

    scenario = _scenario()
    scenario = replace(scenario, vehicles=scenario.vehicles[:1], planner=replace(scenario.planner, regroup_period_s=5.0))
    sim = Simulation(scenario, SitlSettings(start="ground", home_above_origin_m=95.0), world=False)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=sim.sysids()[0])
    sim.attach(vehicle)
    fleet = Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0)
    daemon = Daemon(scenario, fleet, None, TrackIngest(scenario.origin, MultiTargetTracker()), options=DaemonOptions(takeoff=True),
                    clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s, record=MissionRecord(None), runner=InlinePlanRunner())
    caplog.set_level("WARNING", logger="gcs_planner.app.daemon")
    for _ in range(int(20.0 * sim.settings.rate_hz)):
        sim.step()
        daemon.step()
    assert daemon.plans >= 2
    lines = [r.getMessage() for r in caplog.records if "above its home" in r.getMessage()]
    assert lines == [f"sys 1: the planned altitude {ORIGIN_ALT_M + 100:.1f} m above mean sea level (origin.alt_m 25 + 100 m) "
                     f"is 5.0 m above its home at {ORIGIN_ALT_M + 95:.1f} m: check origin.alt_m and the planned altitude"], lines
