"""Point-mass dynamics and L1 guidance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.dynamics import Commands, FleetState, Limits, step
from sitl.guidance import bank_from_lateral_accel, l1_loiter, l1_waypoint

LIM = Limits(speed_min_m_s=20.0, speed_max_m_s=30.0, roll_max_rad=math.atan(900.0 / (9.80665 * 200.0)))


def _state(n=1, **kw):
    base = dict(x_m=np.zeros(n), y_m=np.zeros(n), alt_m=np.full(n, 100.0), psi_rad=np.zeros(n), airspeed_m_s=np.full(n, 30.0),
                roll_rad=np.zeros(n), climb_m_s=np.zeros(n), on_ground=np.zeros(n, bool))
    base.update(kw)
    return FleetState(**base)


def _cmd(n=1, roll=0.0, speed=30.0, climb=0.0, throttle=False):
    return Commands(roll_rad=np.full(n, roll), airspeed_m_s=np.full(n, speed), climb_m_s=np.full(n, climb), throttle=np.full(n, throttle))


def test_full_bank_at_max_speed_turns_at_the_minimum_radius():
    s = _state()
    pts = []
    for k in range(50 * 120):
        s = step(s, _cmd(roll=10.0), LIM, np.zeros(2), 0.02)
        if k > 50 * 10:
            pts.append((s.x_m[0], s.y_m[0]))
    p = np.array(pts)
    centre = p.mean(axis=0)
    r = np.linalg.norm(p - centre, axis=1)
    assert r.mean() == pytest.approx(200.0, rel=0.02)
    assert abs(s.roll_rad[0]) <= LIM.roll_max_rad + 1e-12


def test_roll_rate_limited_and_speed_limits():
    s = _state(airspeed_m_s=np.array([25.0]))
    s1 = step(s, _cmd(roll=1.0, speed=100.0), LIM, np.zeros(2), 0.02)
    assert s1.roll_rad[0] == pytest.approx(LIM.roll_rate_max_rad_s * 0.02)
    for _ in range(2000):
        s = step(s, _cmd(speed=100.0), LIM, np.zeros(2), 0.02)
    assert s.airspeed_m_s[0] == pytest.approx(30.0)


def test_wind_drifts_ground_track_and_ground_roll_lifts_off():
    s = step(_state(), _cmd(), LIM, np.array([0.0, 5.0]), 1.0)
    assert s.y_m[0] == pytest.approx(5.0)
    g = _state(alt_m=np.zeros(1), airspeed_m_s=np.zeros(1), on_ground=np.ones(1, bool))
    assert step(g, _cmd(), LIM, np.array([5.0, 0.0]), 1.0).x_m[0] == 0.0
    for _ in range(500):
        g = step(g, _cmd(climb=3.0, throttle=True), LIM, np.zeros(2), 0.02)
    assert not g.on_ground[0] and g.alt_m[0] > 0.0


def test_l1_loiter_captures_circle_within_ten_percent_vectorised():
    """24 aircraft at once, random starts (seeded), both directions, radii 200-400 m."""
    rng = np.random.default_rng(5)
    n = 24
    direction = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    radius = rng.uniform(200.0, 400.0, n)
    s = _state(n, x_m=rng.uniform(-800, 800, n), y_m=rng.uniform(-800, 800, n), psi_rad=rng.uniform(-np.pi, np.pi, n),
               airspeed_m_s=np.full(n, 25.0))
    period, damping, centre = np.full(n, 17.0), np.full(n, 0.75), np.zeros((n, 2))
    lat = np.zeros(n)
    dists, angles = [], []
    for k in range(50 * 240):
        if k % 5 == 0:
            pos = np.column_stack([s.x_m, s.y_m])
            vel = 25.0 * np.column_stack([np.cos(s.psi_rad), np.sin(s.psi_rad)])
            lat = l1_loiter(pos, vel, centre, radius, direction, period, damping)
        roll = bank_from_lateral_accel(lat, LIM.roll_max_rad)
        s = step(s, Commands(roll_rad=roll, airspeed_m_s=np.full(n, 25.0), climb_m_s=np.zeros(n), throttle=np.zeros(n, bool)),
                 LIM, np.zeros(2), 0.02)
        if k > 50 * 180 and k % 10 == 0:
            dists.append(np.hypot(s.x_m, s.y_m))
            angles.append(np.arctan2(s.y_m, s.x_m))
    d = np.array(dists)
    assert (np.abs(d - radius) <= 0.1 * radius).all()
    a = np.array(angles)
    turn = np.sum(np.mod(np.diff(a, axis=0) + np.pi, 2 * np.pi) - np.pi, axis=0)
    np.testing.assert_array_equal(np.sign(turn), -direction)  # +1 is clockwise (negative in ENU)


def test_l1_waypoint_converges_to_the_track():
    s = _state(y_m=np.array([150.0]), psi_rad=np.array([0.5]), airspeed_m_s=np.array([25.0]))
    lat = np.zeros(1)
    for k in range(50 * 60):
        if k % 5 == 0:
            pos = np.array([[s.x_m[0], s.y_m[0]]])
            vel = np.array([[25.0 * math.cos(s.psi_rad[0]), 25.0 * math.sin(s.psi_rad[0])]])
            lat = l1_waypoint(pos, vel, np.array([[0.0, 0.0]]), np.array([[5000.0, 0.0]]), np.array([17.0]), np.array([0.75]))
        s = step(s, _cmd(roll=float(bank_from_lateral_accel(lat, LIM.roll_max_rad)[0]), speed=25.0), LIM, np.zeros(2), 0.02)
    assert abs(s.y_m[0]) < 5.0 and abs(math.remainder(s.psi_rad[0], 2 * math.pi)) < 0.05
