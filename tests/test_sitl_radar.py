"""The GMTI radar emulator (sitl.radar): orbit, shadows, MDV, pd, noise, false alarms, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.model import Area, Building
from gcs_planner.planning.line_of_sight import LineOfSight
from sitl.radar import GmtiRadar, orbit_position
from sitl.settings import GmtiSettings

AREA = Area(x_min_m=0.0, x_max_m=500.0, y_min_m=0.0, y_max_m=700.0)
RADAR = GmtiSettings(model="radar")
CLEAN = replace(RADAR, pd=1.0, false_alarms_per_km2=0.0)  # every detectable target, nothing else


def _never(o: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.zeros(len(o), bool)


def _radar(s: GmtiSettings = CLEAN, los=_never) -> GmtiRadar:
    return GmtiRadar(settings=s, area=AREA, los=los)


def _radial(radar: GmtiRadar, t_s: float, xy: np.ndarray, speed_m_s: float) -> np.ndarray:
    """(m, 2) velocities straight away from the platform, horizontally."""
    d = np.asarray(xy, float).reshape(-1, 2) - radar.platform(t_s)[:2]
    return speed_m_s * d / np.linalg.norm(d, axis=1, keepdims=True)


# ------------------------------------------------------------------ the platform


@pytest.mark.parametrize("orbit", ["racetrack", "circle"])
def test_orbit_is_flown_at_speed_and_altitude_about_the_stand_off_point(orbit: str) -> None:
    s = replace(RADAR, orbit=orbit)
    t = np.arange(0.0, 3000.0, 0.5)
    pos, vel = orbit_position(s, AREA, t)
    assert np.allclose(np.linalg.norm(vel, axis=1), s.platform_speed_m_s)
    assert np.allclose(pos[:, 2], s.platform_alt_m)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert step.max() <= s.platform_speed_m_s * 0.5 + 1e-6  # continuous: no jump between the pieces
    centre = np.array(AREA.center_m) + [0.0, -s.standoff_m]  # bearing 180: south of the area
    r = s.orbit_radius_m
    north_off = pos[:, 1] - centre[1]
    assert north_off.max() <= r + 1e-6 and north_off.min() >= -r - 1e-6
    assert (pos[:, 1] < AREA.y_min_m).all()  # always stand-off, never over the area
    if orbit == "circle":
        assert np.allclose(np.linalg.norm(pos[:, :2] - centre, axis=1), r)


# ------------------------------------------------------------------ what can be detected


def _wall_city() -> LineOfSight:
    # a 400 m wide, 20 m deep, 60 m tall block; the target stands 10 m north of it, the radar is south
    wall = Building(footprint_m=np.array([[50.0, 300.0], [450.0, 300.0], [450.0, 320.0], [50.0, 320.0]]), height_m=60.0, name="wall")
    return LineOfSight.from_buildings([wall], backend="numpy")


@settings(max_examples=60, deadline=None)
@given(t_s=st.floats(0.0, 3000.0), speed=st.floats(3.0, 20.0), dx=st.floats(-100.0, 100.0))
def test_target_behind_a_tall_building_is_never_detected(t_s: float, speed: float, dx: float) -> None:
    radar = _radar(los=_wall_city().blocked)
    behind = np.array([[250.0 + dx, 330.0]])
    front = np.array([[250.0 + dx, 290.0]])
    rng = np.random.default_rng(0)
    assert len(radar.dwell(t_s, behind, _radial(radar, t_s, behind, speed), rng)) == 0
    # the same target on the radar's side of the wall is seen (the shadow, not the geometry, hides it)
    assert len(radar.dwell(t_s, front, _radial(radar, t_s, front, speed), rng)) == 1


@settings(max_examples=100, deadline=None)
@given(
    t_s=st.floats(0.0, 3000.0),
    x=st.floats(0.0, 500.0),
    y=st.floats(0.0, 700.0),
    speed=st.floats(0.0, 20.0),
    heading=st.floats(0.0, 2 * math.pi),
)
def test_stopped_tangential_and_slow_targets_are_never_detected(t_s: float, x: float, y: float, speed: float, heading: float) -> None:
    radar = _radar()
    xy = np.array([[x, y], [x, y], [x, y]])
    radial = _radial(radar, t_s, xy[:1], 1.0)[0]
    tangential = speed * np.array([-radial[1], radial[0]])
    slow = min(speed, CLEAN.mdv_m_s) * np.array([math.cos(heading), math.sin(heading)])  # |v| <= MDV: |v . u| <= MDV
    vel = np.array([[0.0, 0.0], tangential, slow])
    assert not radar.detectable(t_s, xy, vel).any()
    assert len(radar.dwell(t_s, xy, vel, np.random.default_rng(1))) == 0


def test_radially_fast_target_is_detected_at_about_pd() -> None:
    s = replace(CLEAN, pd=0.7)
    radar = _radar(s)
    n = 4000
    xy = np.tile([[250.0, 350.0]], (n, 1))
    vel = _radial(radar, 12.0, xy, -8.0)  # approaching
    d = radar.dwell(12.0, xy, vel, np.random.default_rng(3))
    sd = math.sqrt(n * s.pd * (1 - s.pd))
    assert abs(len(d) - n * s.pd) < 4.5 * sd
    assert (d.range_rate_m_s < -s.mdv_m_s).mean() > 0.99  # approaching: negative range rate


# ------------------------------------------------------------------ measurement


def test_noise_in_range_azimuth_and_range_rate_matches_the_sigmas() -> None:
    s = replace(CLEAN, sigma_range_m=12.0, sigma_azimuth_mrad=2.0, sigma_range_rate_m_s=0.7)
    radar = _radar(s)
    t = 40.0
    n = 20000
    xy = np.tile([[300.0, 500.0]], (n, 1))
    vel = _radial(radar, t, xy, 6.0)
    d = radar.dwell(t, xy, vel, np.random.default_rng(7))
    assert len(d) == n
    sensor = radar.platform(t)
    true = np.array([300.0, 500.0, 0.0]) - sensor
    rel = d.positions_m - sensor[:2]
    slant = np.sqrt((rel**2).sum(axis=1) + sensor[2] ** 2)
    az = np.arctan2(rel[:, 0], rel[:, 1])
    e_r = slant - np.linalg.norm(true)
    e_az = (az - math.atan2(true[0], true[1]) + math.pi) % (2 * math.pi) - math.pi
    e_rr = d.range_rate_m_s - 6.0 * np.linalg.norm(true[:2]) / np.linalg.norm(true)
    tol = 4.5 / math.sqrt(2 * n)  # relative standard error of a sample sd, times 4.5
    for err, sigma in ((e_r, 12.0), (e_az, 2e-3), (e_rr, 0.7)):
        assert abs(err.mean()) < 4.5 * sigma / math.sqrt(n)
        assert abs(err.std() / sigma - 1.0) < tol
    # the reported covariance is the scatter's: long across the line of sight
    emp = np.cov(d.positions_m.T)
    assert np.allclose(d.position_cov_m2.mean(axis=0), emp, rtol=0.05, atol=0.05 * np.trace(emp))
    assert np.allclose(d.range_rate_sigma_m_s, 0.7)


def test_false_alarm_counts_match_the_density_and_carry_range_rates_above_the_mdv() -> None:
    s = replace(RADAR, false_alarms_per_km2=20.0)
    radar = _radar(s)
    rng = np.random.default_rng(11)
    dwells = [radar.dwell(5.0 * k, np.zeros((0, 2)), np.zeros((0, 2)), rng) for k in range(400)]
    counts = np.array([len(d) for d in dwells])
    mean = 20.0 * 0.5 * 0.7  # per km^2 times the area's 0.35 km^2
    assert abs(counts.mean() - mean) < 4.5 * math.sqrt(mean / len(counts))
    assert abs(counts.var() / mean - 1.0) < 0.25  # Poisson: variance = mean
    pos = np.vstack([d.positions_m for d in dwells])
    rr = np.concatenate([d.range_rate_m_s for d in dwells])
    assert AREA.contains(pos).all()
    assert (np.abs(rr) >= s.mdv_m_s).all() and (np.abs(rr) <= s.false_alarm_speed_max_m_s).all()
    assert 0.4 < (rr > 0).mean() < 0.6


def test_a_dwell_has_no_ids_nor_velocities_and_is_shuffled() -> None:
    radar = _radar(replace(RADAR, false_alarms_per_km2=10.0))
    rng = np.random.default_rng(5)
    xy = rng.uniform([0, 0], [500, 700], (200, 2))
    t = 20.0
    vel = _radial(radar, t, xy, 5.0) * np.where(np.arange(200) < 100, 1.0, -1.0)[:, None]  # receding, then approaching
    d = radar.dwell(t, xy, vel, rng)
    assert (d.track_ids == 0).all() and np.isnan(d.velocities_m_s).all()
    assert np.allclose(d.sensor_m, radar.platform(t))
    assert d.t_s == t and len(d) > 150
    signs = np.sign(d.range_rate_m_s[: len(d) // 2])
    assert 0.2 < (signs > 0).mean() < 0.8  # the order does not give the targets away


def test_deterministic_for_a_seed() -> None:
    radar = _radar(RADAR)
    rng0 = np.random.default_rng(9)
    xy = rng0.uniform([0, 0], [500, 700], (100, 2))
    vel = rng0.normal(0.0, 6.0, (100, 2))
    a = radar.dwell(15.0, xy, vel, np.random.default_rng(42))
    b = radar.dwell(15.0, xy, vel, np.random.default_rng(42))
    c = radar.dwell(15.0, xy, vel, np.random.default_rng(43))
    for f in ("positions_m", "position_cov_m2", "range_rate_m_s", "sensor_m"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert len(a) != len(c) or not np.array_equal(a.positions_m, c.positions_m)
