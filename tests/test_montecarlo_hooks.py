"""The small hooks the Monte Carlo added: joint camera pointing and direct bank demands in the SITL."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs_planner.config.loader import load_config
from gcs_planner.model import Camera
from gcs_planner.planning.visibility import boresight_max_coverage, in_camera_cone
from sitl.sim import Simulation

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"


def _union(uav, bore, tgt, cam):
    return int(in_camera_cone(uav, bore, tgt, cam).any(axis=0).sum())


def test_joint_pointing_holds_at_least_as_many_targets_as_independent_pointing():
    rng = np.random.default_rng(4)
    cam = Camera(fov_deg=60, range_max_m=800)
    wins = 0
    for _ in range(20):
        uav = np.column_stack([rng.uniform(0, 500, (3, 2)), np.full(3, 100.0)])
        tgt = np.column_stack([rng.uniform(0, 500, (150, 2)), np.zeros(150)])
        alone = _union(uav, boresight_max_coverage(uav, tgt, cam), tgt, cam)
        joint = _union(uav, boresight_max_coverage(uav, tgt, cam, joint=True), tgt, cam)
        assert joint >= alone
        wins += joint > alone
    assert wins >= 10


def test_joint_pointing_splits_two_clusters_between_two_cameras():
    cam = Camera(fov_deg=30, range_max_m=2000)
    uav = np.array([[0.0, 0.0, 100.0], [1.0, 0.0, 100.0]])
    big = np.column_stack([np.full(10, 300.0), np.linspace(-5, 5, 10), np.zeros(10)])
    small = np.column_stack([np.full(6, -300.0), np.linspace(-5, 5, 6), np.zeros(6)])
    tgt = np.vstack([big, small])
    alone = boresight_max_coverage(uav, tgt, cam)
    assert _union(uav, alone, tgt, cam) == 10  # both stare at the bigger cluster
    joint = boresight_max_coverage(uav, tgt, cam, joint=True)
    assert _union(uav, joint, tgt, cam) == 16


def test_commanded_bank_turns_the_aircraft_and_radius_limit_holds():
    c = load_config(CONFIG)
    sim = Simulation(c.scenario, c.runtime.sitl, world=False, limit_turn_radius=True)
    psi0 = sim.state.psi_rad.copy()
    sim.command_roll(np.array([-1.0, np.nan, 1.0]))  # left, autopilot, right (beyond every limit)
    sim.advance(5.0)
    turned = np.mod(sim.state.psi_rad - psi0 + np.pi, 2 * np.pi) - np.pi
    assert turned[0] > 0.2 and turned[2] < -0.2  # CCW for a left bank
    v = sim.state.airspeed_m_s
    radius = (v * v / (9.80665 * np.tan(np.abs(sim.state.roll_rad))))[[0, 2]]
    assert (radius >= 0.999 * c.scenario.airframe.turn_radius_min_m).all()
