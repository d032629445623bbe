"""A mission that becomes current late starts at the first waypoint still ahead.

Planning, upload and verification take seconds (at the demo's 20x, or on a
slow radio at 1x): the aircraft has flown on meanwhile, and an autopilot made
to fly to the first transition waypoint turns back for it.  The mission job
makes current the item :func:`first_item_ahead` picks from the aircraft's
position at that moment.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mav_enums import MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.mavlink.mission_job import MissionJob
from gcs_planner.mavlink.mission_protocol import RetryPolicy
from gcs_planner.model import Origin
from gcs_planner.planning.missions import MissionItem, build_mission, first_item_ahead, to_degE7
from gcs_planner.planning.transition import CircleSpec, plan_transition
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, loiter_mission

ORIGIN = Origin(lat_deg=55.8721, lon_deg=-4.2882, alt_m=0.0)
# the demo run that showed the problem: plan 3, vehicle 1 (plans/plan-0003.json)
POSE = (-144.784, 201.7385, -1.2145)
OLD_CIRCLE = (229.919, 341.547, -400.0)  # plan 2's shared circle, counter-clockwise
CIRCLE = CircleSpec(center_m=(293.339, 367.71), radius_m=240.0, altitude_m=100.0, direction="ccw")


def _wp_items(points: list[tuple[float, float]], *, loiter: tuple[float, float] = (0.0, 0.0)) -> list[MissionItem]:
    """Home, NAV_WAYPOINTs at ``points``, NAV_LOITER_UNLIM at ``loiter`` (through the real converter)."""
    pts = np.array([*points, loiter], float)
    lat, lon, _ = enu_to_geodetic(pts[:, 0], pts[:, 1], np.zeros(len(pts)), lat0_deg=ORIGIN.lat_deg, lon0_deg=ORIGIN.lon_deg, alt0_m=0.0)
    xs, ys = to_degE7(lat, lon)
    items = [MissionItem(seq=0, frame=0, command=MAV_CMD_NAV_WAYPOINT)]
    for i in range(len(points)):
        items.append(MissionItem(seq=i + 1, frame=6, command=MAV_CMD_NAV_WAYPOINT, x=int(xs[i]), y=int(ys[i]), z=100.0))
    items.append(MissionItem(seq=len(items), frame=6, command=MAV_CMD_NAV_LOITER_UNLIM, param3=-240.0, x=int(xs[-1]), y=int(ys[-1]), z=100.0))
    return items


LINE = [(100.0, 0.0), (200.0, 0.0), (300.0, 0.0), (400.0, 0.0), (500.0, 0.0)]


@pytest.mark.parametrize(
    "x_m, expected",
    [(0.0, 1), (100.0, 2), (150.0, 2), (380.0, 4), (400.0, 5), (500.0, 6), (900.0, 6)],
)
def test_waypoints_behind_the_nose_are_passed_over_and_the_loiter_never(x_m: float, expected: int) -> None:
    items = _wp_items(LINE, loiter=(800.0, 300.0))
    assert first_item_ahead(items, ORIGIN, (x_m, 0.0), 0.0, turn_radius_m=50.0) == expected


def test_waypoints_inside_a_turning_circle_are_passed_over() -> None:
    items = _wp_items([(60.0, 60.0), (150.0, 160.0), (300.0, 200.0)], loiter=(800.0, 300.0))
    # (60, 60) is ahead of the nose but 60 m from the left turning circle's centre (0, 100): a loop away
    assert first_item_ahead(items, ORIGIN, (0.0, 0.0), 0.0, turn_radius_m=100.0) == 2
    assert first_item_ahead(items, ORIGIN, (0.0, 0.0), 0.0, turn_radius_m=20.0) == 1


def test_waypoints_whose_leg_the_aircraft_is_past_are_passed_over() -> None:
    # heading back west along the path: item 2 (200, 0) is ahead of the nose, but the aircraft is past the
    # finish line of its leg (100, 0) -> (200, 0); item 1 has no known leg into it and is ahead: the answer
    items = _wp_items(LINE, loiter=(800.0, 300.0))
    assert first_item_ahead(items, ORIGIN, (250.0, 0.0), math.pi, turn_radius_m=20.0) == 1
    # the same aircraft 40 m short of item 2's finish line flies to item 1 as well (item 1 is ahead)
    assert first_item_ahead(items, ORIGIN, (160.0, 0.0), math.pi, turn_radius_m=20.0) == 1
    # flying north, just north of the path's end: every waypoint is behind, so the loiter item is made current
    assert first_item_ahead(items, ORIGIN, (520.0, 5.0), math.pi / 2, turn_radius_m=20.0) == 6


def test_missions_not_of_our_shape_are_left_alone() -> None:
    items = _wp_items(LINE, loiter=(800.0, 300.0))
    takeoff = [items[0], replace(items[1], command=MAV_CMD_NAV_TAKEOFF), *items[2:]]
    assert first_item_ahead(takeoff, ORIGIN, (450.0, 0.0), 0.0, turn_radius_m=50.0) == 1
    no_loiter = items[:-1]
    assert first_item_ahead(no_loiter, ORIGIN, (450.0, 0.0), 0.0, turn_radius_m=50.0) == 1
    only_loiter = [items[0], replace(items[-1], seq=1)]
    assert first_item_ahead(only_loiter, ORIGIN, (450.0, 0.0), 0.0, turn_radius_m=50.0) == 1


def _fly_late_mission(delay_s: float, *, ahead: bool) -> tuple[list[float], float, int]:
    """Plan onto the circle from POSE, fly on for ``delay_s``, then upload and start with a MissionJob.

    Returns the distances to the circle (1 s apart) from the moment the job
    ends, the time the job took, and the item it made current.
    """
    base = load_scenario("configs/paper.yaml")
    v = replace(base.vehicles[0], position_m=POSE[:2], course_rad=POSE[2])
    scenario = replace(base, vehicles=(v,))
    tr = plan_transition(replace(v, speed_m_s=25.0), CIRCLE, scenario.airframe)
    items = list(build_mission(tr, CIRCLE, scenario.origin, "ardupilot"))
    sim = Simulation(scenario, SitlSettings(), world=False)
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    # the aircraft flies the previous plan's circle (POSE is on it), in AUTO
    lock = LockstepGcs(sim, gcs)
    assert lock.upload(loiter_mission(scenario.origin, 1, OLD_CIRCLE[:2], OLD_CIRCLE[2], 100.0)) == M.MAV_MISSION_ACCEPTED
    assert lock.set_mode(10) == M.MAV_RESULT_ACCEPTED
    sim.advance(delay_s)  # planning and upload time: the aircraft flies on

    def pick() -> int:
        x, y = float(sim.state.x_m[0]), float(sim.state.y_m[0])
        a = scenario.airframe
        return first_item_ahead(items, scenario.origin, (x, y), float(sim.state.psi_rad[0]),
                                turn_radius_m=a.turn_radius_min_m * (25.0 / a.speed_max_m_s) ** 2)

    job = MissionJob(items, target_system=1, verify=True, policy=RetryPolicy(), pick_first=pick if ahead else None)
    t0 = sim.now_s
    for out in job.start(sim.now_s):
        gcs.send(out)
    while not job.done and sim.now_s < t0 + 30.0:
        sim.step()
        while (msg := gcs.recv(0.0)) is not None:
            for out in job.on_message(msg, sim.now_s):
                gcs.send(out)
        for out in job.on_tick(sim.now_s):
            gcs.send(out)
    assert job.result is not None and job.result.ok, job.result
    took = sim.now_s - t0
    dists = []
    for _ in range(60):
        sim.advance(1.0)
        x, y = float(sim.state.x_m[0]), float(sim.state.y_m[0])
        dists.append(math.hypot(x - CIRCLE.center_m[0], y - CIRCLE.center_m[1]) - CIRCLE.radius_m)
    return dists, took, job.result.first_seq


@pytest.mark.integration
@pytest.mark.parametrize("delay_s", [8.0, 16.0])
def test_mission_started_late_joins_the_circle_without_turning_back(delay_s: float) -> None:
    dists, _, first = _fly_late_mission(delay_s, ahead=True)
    assert first > 1  # the first waypoints were behind the aircraft
    # it closes on the circle from the start and stays on it: no loop back to a waypoint behind it
    # (without the pick it crosses the circle, flies 220 m out to item 1 and back: ~40 s lost)
    assert max(dists) <= dists[0] + 10.0, [round(d) for d in dists]
    joined = next(i for i, d in enumerate(dists) if abs(d) < 15.0)
    assert joined <= 25, [round(d) for d in dists]
    assert max(abs(d) for d in dists[joined:]) < 25.0, [round(d) for d in dists]
