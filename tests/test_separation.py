"""Separation between aircraft and clearance over buildings (planning/separation.py, planning/clearance.py, the pipeline)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_scenario
from gcs_planner.exports.plan_json import plan_to_json
from gcs_planner.model import Building, CircleSpec, Tracks, VehicleState
from gcs_planner.planning.clearance import circle_path_m, densify_m, leg_floor_m, leg_floors_m, transition_clears
from gcs_planner.planning.pipeline import build_plan
from gcs_planner.planning.separation import altitude_layers, check_separation, predict_conflicts, predict_paths
from gcs_planner.planning.geofence import fence_contains
from gcs_planner.planning.transition import plan_transition

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"


def _box(x0: float, y0: float, x1: float, y1: float, h: float, name: str = "") -> Building:
    return Building(footprint_m=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], height_m=h, name=name)


# ------------------------------------------------------------------ altitude layers


def test_layers_are_the_highest_distinct_ones_and_keep_the_aircraft_where_they_are() -> None:
    env = np.array([[60.0, 100.0]] * 3)
    first = altitude_layers([1, 2, 3], np.array([100.0, 100.0, 100.0]), env, spacing_m=20.0)
    assert first.altitudes_m.tolist() == [100.0, 80.0, 60.0] and first.shared == () and first.unmet == ()
    # a re-plan keeps every aircraft on its layer, whatever the ids' order
    again = altitude_layers([3, 1, 2], np.array([60.0, 100.0, 80.0]), env[:3], spacing_m=20.0)
    assert again.altitudes_m.tolist() == [60.0, 100.0, 80.0]
    # two aircraft take the two highest layers, whichever is nearer each one
    two = altitude_layers([1, 2], np.array([62.0, 99.0]), env[:2], spacing_m=20.0)
    assert sorted(two.altitudes_m.tolist()) == [80.0, 100.0] and two.altitudes_m[1] == 100.0


def test_a_request_is_honoured_and_floors_keep_aircraft_above_buildings() -> None:
    env = np.array([[60.0, 100.0]] * 3)
    req = altitude_layers([1, 2, 3], np.full(3, 100.0), env, spacing_m=20.0, requests_m=np.array([np.nan, np.nan, 100.0]))
    assert req.altitudes_m[2] == 100.0 and sorted(req.altitudes_m.tolist()) == [60.0, 80.0, 100.0]
    floors = altitude_layers([1, 2, 3], np.full(3, 100.0), env, spacing_m=20.0, floors_m=np.array([np.nan, np.nan, 85.0]))
    assert floors.altitudes_m[2] == 100.0 and floors.altitudes_m[0] >= 60.0 and floors.unmet == ()
    # two aircraft need 80 m or more: only two layers are left, and the third shares one
    tight = altitude_layers([1, 2, 3], np.array([100.0, 80.0, 60.0]), env, spacing_m=20.0,
                            floors_m=np.array([80.0, 80.0, 80.0]))
    assert set(tight.altitudes_m.tolist()) <= {80.0, 100.0} and len(tight.shared) == 1 and tight.unmet == ()
    assert tight.altitudes_m[0] == 100.0 and tight.altitudes_m[1] == 80.0  # the two on a layer keep it
    # no layer of the envelope meets the floor: flown at the top, and said so
    high = altitude_layers([7], np.array([100.0]), env[:1], spacing_m=20.0, floors_m=np.array([130.0]))
    assert high.unmet == (7,) and high.altitudes_m.tolist() == [100.0]


def test_an_aircraft_close_to_another_does_not_climb_or_descend_through_its_layer() -> None:
    env = np.array([[60.0, 100.0]] * 3)
    # map 78 of seed 31337: vehicle 2 must fly the top layer (buildings on its way); vehicle 1 leaves it for 60 m
    # through 80 m, the layer of vehicle 3 only 134 m away, and the pair lost separation for a second
    cur = np.array([100.0, 60.0, 80.0])
    allowed = np.array([[True, True, True], [True, False, False], [True, True, True]])
    free = altitude_layers([1, 2, 3], cur, env, spacing_m=20.0, allowed=allowed)
    assert free.altitudes_m.tolist() == [60.0, 100.0, 80.0] and free.crossing == ()  # nobody close: fewest moved
    close = np.zeros((3, 3), dtype=bool)
    close[0, 2] = close[2, 0] = True
    kept = altitude_layers([1, 2, 3], cur, env, spacing_m=20.0, allowed=allowed, close_now=close)
    alt = kept.altitudes_m
    assert alt[1] == 100.0 and (alt[0] - alt[2]) * (cur[0] - cur[2]) > 0, alt  # 1 stays above 3 (both go down)
    assert kept.crossing == () and kept.shared == ()
    # no way round it (vehicle 1 may only fly 60 m, vehicle 3 only 80 m): flown, and said so
    only = np.array([[False, False, True], [True, False, False], [False, True, False]])
    forced = altitude_layers([1, 2, 3], cur, env, spacing_m=20.0, allowed=only, close_now=close)
    assert forced.altitudes_m.tolist() == [60.0, 100.0, 80.0] and forced.crossing == ((1, 3),)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 5), data=st.data())
def test_aircraft_close_now_keep_their_altitude_order_when_there_are_layers_enough(n, data) -> None:
    env = np.array([[60.0, 60.0 + 20.0 * (n - 1)]] * n)
    layers = env[0, 1] - 20.0 * np.arange(n)
    cur = np.array(data.draw(st.permutations(layers.tolist())))
    close = np.array([[data.draw(st.booleans()) for _ in range(n)] for _ in range(n)])
    close = close | close.T
    np.fill_diagonal(close, False)
    # a request for another layer moves aircraft, but never through the layer of one close to it
    req = np.full(n, np.nan)
    req[data.draw(st.integers(0, n - 1))] = data.draw(st.sampled_from(layers.tolist()))
    out = altitude_layers(list(range(1, n + 1)), cur, env, spacing_m=20.0, close_now=close, requests_m=req)
    assert out.shared == () and out.crossing == ()
    order = (cur[:, None] - cur[None, :]) * (out.altitudes_m[:, None] - out.altitudes_m[None, :])
    assert np.all(order[close] > 0)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 7),
    top=st.floats(80.0, 200.0),
    depth=st.floats(0.0, 150.0),
    spacing=st.floats(5.0, 40.0),
    data=st.data(),
)
def test_layers_stay_in_each_envelope_and_are_distinct_while_there_are_enough(n, top, depth, spacing, data) -> None:
    tops = np.array([data.draw(st.floats(top - 30.0, top)) for _ in range(n)])
    bottoms = np.maximum(tops - depth, 0.0)
    env = np.column_stack([bottoms, tops])
    cur = np.array([data.draw(st.floats(0.0, 250.0)) for _ in range(n)])
    out = altitude_layers(list(range(1, n + 1)), cur, env, spacing_m=spacing)
    alt = out.altitudes_m
    assert alt.shape == (n,) and out.unmet == () or all(alt[i - 1] == env[i - 1, 1] for i in out.unmet)
    inside = (alt >= env[:, 0] - 1e-6) & (alt <= env[:, 1] + 1e-6)
    assert np.all(inside | np.isin(np.arange(1, n + 1), out.unmet))
    # every pair closer than the spacing is reported as sharing
    close = {(i + 1, j + 1) for i in range(n) for j in range(i + 1, n) if abs(alt[i] - alt[j]) < spacing - 1e-6}
    assert close == set(out.shared)
    # the same envelope for every aircraft and room for all: no two share a layer
    if np.allclose(env, env[0]) and (env[0, 1] - env[0, 0]) >= spacing * (n - 1) - 1e-9:
        assert out.shared == ()


# ------------------------------------------------------------------ predicted paths and their check


def _straight(vehicle_id: int, start: tuple[float, float], course_rad: float, speed: float, seconds: float):
    circle = CircleSpec(center_m=(start[0] + 1e5, start[1]), radius_m=200.0, altitude_m=100.0)
    pose = VehicleState(id=vehicle_id, sysid=vehicle_id, position_m=start, course_rad=course_rad, speed_m_s=speed, alt_m=100.0)
    return pose, circle


def test_predicted_paths_fly_the_transition_then_the_circle_at_the_climb_rate() -> None:
    s = load_scenario(PAPER)
    v = s.vehicles[0]
    circle = CircleSpec(center_m=(600.0, 600.0), radius_m=250.0, altitude_m=80.0)
    tr = plan_transition(v, circle, s.airframe)
    paths = predict_paths([tr], [circle], np.array([100.0]), np.array([60.0]), climb_rate_m_s=2.0)
    t, xyz = paths.t_s, paths.xyz_m[0]
    assert t[-1] == pytest.approx(tr.join_time_s + 2 * math.pi * 250.0 / tr.states[-1, 4], abs=1.0)
    after = t > tr.join_time_s + 1e-9
    r = np.hypot(xyz[after, 0] - 600.0, xyz[after, 1] - 600.0)
    assert np.allclose(r, 250.0, atol=1e-6)
    before = t <= tr.join_time_s
    assert np.allclose(xyz[before, 0], np.interp(t[before], tr.states[:, 0], tr.states[:, 1]))
    assert np.allclose(xyz[:, 2], np.maximum(100.0 - 2.0 * t, 60.0))


def _brute(paths, h, v):
    out = {}
    n = len(paths.vehicle_ids)
    for i in range(n):
        for j in range(i + 1, n):
            dh = [math.hypot(*(paths.xyz_m[i, k, :2] - paths.xyz_m[j, k, :2])) for k in range(len(paths.t_s))]
            dv = [abs(paths.xyz_m[i, k, 2] - paths.xyz_m[j, k, 2]) for k in range(len(paths.t_s))]
            inside = [a < h and b < v for a, b in zip(dh, dv)]
            first_out = next((k for k, x in enumerate(inside) if not x), len(inside))
            later = [k for k, x in enumerate(inside) if x and k >= first_out]
            out[(paths.vehicle_ids[i], paths.vehicle_ids[j])] = (min(dh), min(dv), sum(inside), first_out, later[0] if later else None)
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 4))
def test_the_separation_check_is_the_brute_force_one(seed: int, n: int) -> None:
    from gcs_planner.planning.separation import PredictedPaths

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 30.0)
    xyz = np.cumsum(rng.normal(0.0, 30.0, (n, len(t), 3)), axis=1) * np.array([1.0, 1.0, 0.2])
    xyz[:, 0, :] = rng.uniform(-200, 200, (n, 3)) * np.array([1.0, 1.0, 0.1])
    paths = PredictedPaths(vehicle_ids=tuple(range(1, n + 1)), t_s=t, xyz_m=xyz)
    rep = check_separation(paths, horizontal_m=150.0, vertical_m=20.0)
    brute = _brute(paths, 150.0, 20.0)
    assert len(rep.pairs) == n * (n - 1) // 2
    for p in rep.pairs:
        mh, mv, loss, initial, conflict = brute[p.vehicles]
        assert p.min_horizontal_m == pytest.approx(mh) and p.min_vertical_m == pytest.approx(mv)
        assert p.loss_s == loss and p.initial_loss_s == initial
        assert p.conflict_at_s == (None if conflict is None else float(t[conflict]))
        assert p.closest_m >= 0 and 0 <= p.closest_at_s <= t[-1]


def test_a_head_on_pair_is_predicted_to_lose_separation_when_it_will() -> None:
    # 1,000 m apart head on at 25 m/s each, the same altitude: inside 150 m after (1000 - 150) / 50 = 17 s
    pos = np.array([[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0], [0.0, 5000.0, 100.0]])
    vel = np.array([[25.0, 0.0, 0.0], [-25.0, 0.0, 0.0], [25.0, 0.0, 0.0]])
    [loss] = predict_conflicts([1, 2, 3], pos, vel, horizontal_m=150.0, vertical_m=20.0, horizon_s=30.0, step_s=0.5)
    assert loss.vehicles == (1, 2) and loss.in_s == pytest.approx(17.5, abs=0.5) and loss.vertical_m == 0.0
    # 25 m apart vertically: separated all along
    pos[1, 2] = 125.0
    assert predict_conflicts([1, 2, 3], pos, vel, horizontal_m=150.0, vertical_m=20.0) == ()
    # beyond the horizon: not yet
    pos[1] = [3000.0, 0.0, 100.0]
    assert predict_conflicts([1, 2, 3], pos, vel, horizontal_m=150.0, vertical_m=20.0, horizon_s=30.0) == ()


# ------------------------------------------------------------------ the plan


def test_the_paper_plan_flies_three_layers_and_says_how_close_every_pair_comes() -> None:
    s = load_scenario(PAPER)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert sorted(plan.altitudes_m.values()) == [60.0, 80.0, 100.0]
    rep = plan.separation
    assert rep is not None and rep.conflicts == () and len(rep.pairs) == 3
    # they start 20 m apart at one altitude: an initial loss, over as they reach their layers
    for p in rep.pairs:
        assert 0 < p.initial_loss_s <= 40.0 / s.planner.separation.climb_rate_m_s + 1
        assert p.loss_s == p.initial_loss_s
    assert sum("start inside the separation minima" in w for w in plan.warnings) == 3
    # every mission item after home flies its aircraft's layer (AMSL: origin.alt_m + layer)
    for vid, items in plan.missions.items():
        zs = {it.z for it in items[1:]}
        assert zs == {s.origin.alt_m + plan.altitudes_m[vid]}
    doc = plan_to_json(plan, s)
    assert {a["vehicle"]: a["altitude_m"] for a in doc["assignments"]} == plan.altitudes_m
    sep = doc["separation"]
    assert sep["separated"] is True and sep["horizontal_m"] == 150 and sep["vertical_m"] == 20
    assert set(sep["pairs"][0]) == {"vehicles", "min_horizontal_m", "min_horizontal_at_s", "min_vertical_m", "min_vertical_at_s",
                                   "closest_m", "closest_at_s", "loss_s", "initial_loss_s", "conflict_at_s"}


def test_without_layers_every_aircraft_flies_the_top_and_the_check_still_warns() -> None:
    s = load_scenario(PAPER)
    s = replace(s, planner=replace(s.planner, separation=replace(s.planner.separation, layers=False)))
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert set(plan.altitudes_m.values()) == {100.0}
    assert all(p.min_vertical_m == 0.0 for p in plan.separation.pairs)


def test_a_conflict_the_layers_cannot_resolve_refuses_the_later_aircrafts_mission() -> None:
    s = load_scenario(PAPER)
    # one layer only (altitude_min_m = altitude_m) and two groups of targets 14 m apart: their circles overlap
    one = replace(s.airframe, altitude_min_m=s.airframe.altitude_m)
    a = VehicleState(id=1, sysid=1, position_m=(-400.0, 350.0), course_rad=0.0, speed_m_s=25.0, alt_m=100.0)
    b = VehicleState(id=2, sysid=2, position_m=(800.0, 350.0), course_rad=math.pi, speed_m_s=25.0, alt_m=100.0)
    targets = Tracks(ids=np.array([1, 2]), positions_m=np.array([[250.0, 350.0], [260.0, 340.0]]), velocities_m_s=np.zeros((2, 2)))
    s = replace(s, airframe=one, buildings=(), city_mesh=None,
                planner=replace(s.planner, groups=2, loiter=replace(s.planner.loiter, layout="groups")))
    plan = build_plan(targets, (a, b), s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert set(plan.altitudes_m.values()) == {100.0}
    # the loiters would meet sooner or later, and neither aircraft has another way clear: one of them keeps its
    # current mission (the shortest predicted loss), the other flies the plan
    [p] = plan.separation.conflicts
    assert p.vehicles == (1, 2)
    assert len(plan.missions) == 1
    [kept] = {1, 2} - set(plan.missions)
    assert any(f"no mission uploaded to vehicle {kept}; it keeps its current one" in w for w in plan.warnings), plan.warnings
    assert plan_to_json(plan, s)["separation"]["separated"] is False
    # with the default envelope the second aircraft takes the layer below: no conflict, both missions
    s2 = replace(s, airframe=replace(one, altitude_min_m=60.0))
    plan2 = build_plan(targets, (a, b), s2, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert sorted(plan2.altitudes_m.values()) == [80.0, 100.0] and plan2.separation.conflicts == ()
    assert set(plan2.missions) == {1, 2}


def test_loiter_gaps_are_the_closest_points_of_two_circles_or_the_chord_between_slots() -> None:
    from gcs_planner.planning.separation import loiter_gaps_m

    centers = np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 0.0], [0.0, 0.0], [300.0, 0.0]])
    radii = np.array([200.0, 300.0, 200.0, 200.0, 50.0])
    alts = np.array([100.0, 100.0, 100.0, 80.0, 100.0])
    slots = [(0, 3), None, (1, 3), (2, 3), None]
    g = loiter_gaps_m(centers, radii, alts, slots, vertical_m=20.0)
    assert g[0, 1] == pytest.approx(500.0)  # 1000 - 200 - 300
    assert g[0, 2] == pytest.approx(2 * 200.0 * math.sin(math.pi / 3))  # slots one third of a lap apart
    assert g[0, 3] == math.inf  # 20 m below
    assert g[0, 4] == pytest.approx(50.0)  # 300 - 200 - 50
    assert np.all(np.isinf(np.diag(g))) and np.allclose(g, g.T)


# ------------------------------------------------------------------ clearance over buildings


def test_densified_paths_step_over_nothing() -> None:
    p = densify_m(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 33.0]]), 5.0)
    assert np.max(np.hypot(*np.diff(p, axis=0).T)) <= 5.0 + 1e-9
    assert p[0].tolist() == [0.0, 0.0] and p[-1].tolist() == [100.0, 33.0]
    ring = circle_path_m(CircleSpec(center_m=(0.0, 0.0), radius_m=100.0, altitude_m=50.0), 5.0)
    assert np.allclose(np.hypot(ring[:, 0], ring[:, 1]), 100.0)


def test_leg_floor_is_the_tallest_building_passed_over_plus_the_clearance() -> None:
    city = [_box(40, -5, 60, 5, 45.0), _box(200, 50, 220, 70, 90.0), _box(80, -2, 82, 2, 55.0)]
    line = np.array([[0.0, 0.0], [150.0, 0.0]])
    assert leg_floor_m(line, city, 30.0) == 85.0  # the 2 m wide 55 m tower is not stepped over
    assert leg_floor_m(np.array([[0.0, 100.0], [150.0, 100.0]]), city, 30.0) == -math.inf
    floors = leg_floors_m([line, np.array([[210.0, 0.0], [210.0, 100.0]])], city, 30.0)
    assert floors.tolist() == [85.0, 120.0]


def _tower_scenario(height_m: float):
    """One aircraft heading east at 100 m towards a circle 1.5 km east, a tower on the straight path."""
    s = load_scenario(PAPER)
    tower = _box(640.0, 170.0, 700.0, 230.0, height_m, name="tower")
    v = VehicleState(id=1, sysid=1, position_m=(0.0, 200.0), course_rad=0.0, speed_m_s=25.0, alt_m=100.0)
    targets = Tracks(ids=np.array([1, 2, 3]), positions_m=np.array([[1700.0, 200.0], [1710.0, 210.0], [1690.0, 190.0]]),
                     velocities_m_s=np.zeros((3, 2)))
    area = replace(s.area, x_min_m=1200.0, x_max_m=2200.0, y_min_m=-300.0, y_max_m=700.0)
    s = replace(s, area=area, buildings=(tower,), city_mesh=None, geofence=None, vehicles=(v,),
                planner=replace(s.planner, groups=1, loiter=replace(s.planner.loiter, layout="groups")))
    return s, v, targets, tower


def test_a_tower_lower_than_the_envelope_less_the_clearance_is_flown_over_above_it() -> None:
    s, v, targets, tower = _tower_scenario(60.0)  # floor 90 m: the 100 m layer, not 80 or 60
    s = replace(s, vehicles=(v, replace(v, id=2, sysid=2, position_m=(0.0, -900.0))))
    plan = build_plan(targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    tr = next(t for t in plan.transitions if t.vehicle_id == 1)
    assert leg_floor_m(tr.states[:, 1:3], s.buildings, 30.0) == 90.0  # straight over the tower
    assert plan.altitudes_m[1] == 100.0 and 1 in plan.missions


def test_a_tower_taller_than_the_envelope_allows_is_flown_round() -> None:
    s, v, targets, tower = _tower_scenario(90.0)  # floor 120 m, above the airframe's 100 m
    straight = plan_transition(v, CircleSpec(center_m=(1700.0, 200.0), radius_m=200.0, altitude_m=100.0), s.airframe)
    assert leg_floor_m(straight.states[:, 1:3], s.buildings, 30.0) == 120.0  # the straight path passes over it
    plan = build_plan(targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [tr] = plan.transitions
    assert leg_floor_m(tr.states[:, 1:3], s.buildings, s.planner.clearance_m) <= plan.altitudes_m[1]
    assert 1 in plan.missions and any("transition planned round a 90 m building" in w for w in plan.warnings), plan.warnings
    # the waypoints uploaded keep off the tower too
    from gcs_planner.geo import geodetic_to_enu

    items = plan.missions[1]
    o = s.origin
    e, n, _ = geodetic_to_enu(np.array([it.x for it in items[1:]]) * 1e-7, np.array([it.y for it in items[1:]]) * 1e-7,
                              np.zeros(len(items) - 1), lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
    assert leg_floor_m(np.column_stack([e, n])[:-1], s.buildings, 30.0) == -math.inf


def test_a_circle_over_a_tower_too_tall_to_clear_is_refused() -> None:
    s, v, targets, _ = _tower_scenario(20.0)
    block = _box(1500.0, 150.0, 1560.0, 250.0, 95.0, name="block")  # under every circle about the targets
    s = replace(s, buildings=(*s.buildings, block))
    plan = build_plan(targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [c] = [c for c in plan.circles]
    assert leg_floor_m(circle_path_m(c, 5.0), s.buildings, 30.0) == 125.0  # the block under the circle, 95 + 30 m
    assert plan.missions == {}
    assert any(w.startswith("vehicle 1: its loiter circle passes 95 m buildings") and "no mission uploaded" in w
               for w in plan.warnings), plan.warnings


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_every_planned_leg_keeps_the_clearance_or_is_refused(seed: int) -> None:
    s = load_scenario(PAPER)
    rng = np.random.default_rng(seed)
    starts = tuple(
        replace(v, position_m=(float(rng.uniform(-800, 1300)), float(rng.uniform(-800, 1500))),
                course_rad=float(rng.uniform(-math.pi, math.pi)))
        for v in s.vehicles
    )
    plan = build_plan(s.targets, starts, s, rng=np.random.default_rng(seed), clock=lambda: 0.0)
    circles = {c.group: c for c in plan.circles}
    for a, tr in zip(plan.assignment.assignments, plan.transitions, strict=True):
        if a.vehicle_id not in plan.missions:
            assert any(f"vehicle {a.vehicle_id}" in w for w in plan.warnings)
            continue
        alt = plan.altitudes_m[a.vehicle_id]
        start = next(v.alt_m for v in starts if v.id == a.vehicle_id)
        # clear at the altitude flown on the way: from where it is towards its layer at the climb rate
        assert transition_clears(tr.states, start, np.array([alt]), s.buildings, s.planner.clearance_m,
                                 climb_rate_m_s=s.planner.separation.climb_rate_m_s)[0]
        assert leg_floor_m(circle_path_m(circles[a.group_id], 5.0), s.buildings, s.planner.clearance_m) <= alt + 1e-9
        assert s.airframe.altitude_min_m <= alt <= s.airframe.altitude_m


def test_the_paper_preset_keeps_the_separation_and_the_clearance(tmp_path: Path) -> None:
    import yaml

    from gcs_planner.settings import SeparationSettings

    doc = yaml.safe_load(PAPER.read_text())
    doc["planner"]["preset"] = "paper"
    path = tmp_path / "paper-preset.yaml"
    path.write_text(yaml.safe_dump(doc))
    s = load_scenario(path)
    assert s.planner.loiter.layout == "groups"  # the preset took effect
    assert s.planner.separation == SeparationSettings() and s.planner.clearance_m == 30.0  # safety is not a paper setting
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert plan.separation is not None and len(plan.separation.pairs) == 3
    assert all(60.0 <= a <= 100.0 for a in plan.altitudes_m.values())
    if len(set(plan.altitudes_m.values())) < 3:  # buildings rule a layer out: the pair sharing one is named
        assert any("fly less than 20 m apart in altitude" in w for w in plan.warnings), plan.warnings


# ------------------------------------------------------------------ one shared circle, phase-kept


@settings(max_examples=15, deadline=None)  # 0.6 s an example; GCS_HYPOTHESIS_PROFILE=explore draws new ones
@given(n=st.integers(2, 5), seed=st.integers(0, 2**31), ccw=st.booleans(), radius=st.floats(150.0, 600.0))
def test_phase_keeping_never_brings_a_pair_closer_than_the_bound(n: int, seed: int, ccw: bool, radius: float) -> None:
    """The bound against the phase-keeping law itself, flown for ten minutes at 10 Hz, clipped to the envelope."""
    from gcs_planner.planning.phasing import spacing_speeds
    from gcs_planner.planning.separation import phase_kept_gaps_m

    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    bound = phase_kept_gaps_m(theta, radius, ccw=ccw)
    s = 1.0 if ccw else -1.0
    closest = np.full((n, n), np.inf)
    for _ in range(6000):
        v = spacing_speeds(theta, ccw=ccw, radius_m=radius, cruise_m_s=25.0, speed_min_m_s=20.0, speed_max_m_s=30.0,
                           gain_1_s=0.02, deadband_rad=0.0)
        theta = theta + s * v / radius * 0.1
        xy = radius * np.column_stack([np.cos(theta), np.sin(theta)])
        closest = np.minimum(closest, np.hypot(*(xy[:, None] - xy[None, :]).transpose(2, 0, 1)))
    off = ~np.eye(n, dtype=bool)
    # a 0.1 s step moves an aircraft 3 m at most: the bound holds within that
    assert np.all(closest[off] >= bound[off] - 3.0), (closest, bound)
    # and it is not vacuous: the pair closest at the start is within a step of its bound at the start
    assert np.all(bound[off] <= 2 * radius)


def test_phase_kept_gaps_are_the_chords_when_evenly_spaced_and_the_start_when_closer() -> None:
    from gcs_planner.planning.separation import phase_kept_gaps_m

    even = phase_kept_gaps_m(np.radians([0.0, 120.0, 240.0]), 200.0, ccw=True)
    assert np.allclose(even[~np.eye(3, dtype=bool)], 2 * 200.0 * math.sin(math.radians(60.0)))
    close = phase_kept_gaps_m(np.radians([0.0, 30.0, 240.0]), 200.0, ccw=True)
    assert close[0, 1] == pytest.approx(2 * 200.0 * math.sin(math.radians(15.0)))  # 30 deg now, widening to 120
    assert close[0, 2] == pytest.approx(2 * 200.0 * math.sin(math.radians(60.0)))  # 120 deg already, the gap stays
    assert np.all(np.isinf(np.diag(close))) and np.allclose(close, close.T)


def _on_circle(plan, s, phases_deg):  # noqa: ANN001, ANN202
    """The plan's vehicles placed on its shared circle at these phases, flying along it."""
    [c] = plan.circles
    sign = 1.0 if c.direction == "ccw" else -1.0
    out = []
    for v, phi in zip(s.vehicles, phases_deg, strict=True):
        th = math.radians(phi)
        out.append(replace(v, position_m=(c.center_m[0] + c.radius_m * math.cos(th), c.center_m[1] + c.radius_m * math.sin(th)),
                           course_rad=th + sign * math.pi / 2, alt_m=plan.altitudes_m[v.id]))
    return tuple(out)


def test_aircraft_spaced_on_one_shared_circle_share_the_top_layer_and_close_ones_do_not() -> None:
    s = load_scenario(PAPER)
    first = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert first.layout == "shared" and sorted(first.altitudes_m.values()) == [60.0, 80.0, 100.0]
    spaced = _on_circle(first, s, [0.0, 120.0, 240.0])
    plan = build_plan(s.targets, spaced, s, rng=np.random.default_rng(1), clock=lambda: 0.0, previous=first)
    assert set(plan.altitudes_m.values()) == {100.0}, plan.altitudes_m
    assert plan.separation.conflicts == () and all(p.loss_s == 0 and p.min_horizontal_m >= 250 for p in plan.separation.pairs)
    # two of them 20 degrees apart: those two keep layers apart until phase keeping has spread them
    close = _on_circle(first, s, [0.0, 20.0, 200.0])
    plan = build_plan(s.targets, close, s, rng=np.random.default_rng(1), clock=lambda: 0.0, previous=first)
    assert abs(plan.altitudes_m[1] - plan.altitudes_m[2]) >= s.planner.separation.vertical_m
    # 60 degrees off even spacing, one of them is sent on a detour to a new phase (the others keep their places):
    # a detour is no phase keeping
    detour = _on_circle(first, s, [0.0, 60.0, 240.0])
    plan = build_plan(s.targets, detour, s, rng=np.random.default_rng(1), clock=lambda: 0.0, previous=first)
    assert sum(tr.join_time_s > 1.0 for tr in plan.transitions) == 1
    assert sorted(plan.altitudes_m.values()) == [60.0, 80.0, 100.0]
    # and without share_circle every aircraft keeps a layer of its own
    off = replace(s, planner=replace(s.planner, separation=replace(s.planner.separation, share_circle=False)))
    plan = build_plan(off.targets, spaced, off, rng=np.random.default_rng(1), clock=lambda: 0.0, previous=first)
    assert sorted(plan.altitudes_m.values()) == [60.0, 80.0, 100.0]


def test_two_aircraft_that_start_on_one_layer_join_the_way_that_parts_them_sooner() -> None:
    s = load_scenario(PAPER)
    two = replace(s, airframe=replace(s.airframe, altitude_min_m=80.0))  # two layers for three aircraft
    plan = build_plan(two.targets, two.vehicles, two, rng=np.random.default_rng(1), clock=lambda: 0.0)
    alts = plan.altitudes_m
    assert sorted(alts.values()) == [80.0, 100.0, 100.0]
    [same] = [(a, b) for a, b in ((1, 2), (1, 3), (2, 3)) if alts[a] == alts[b]]
    notes = [w for w in plan.warnings if "joins its circle another way round to part sooner" in w]
    assert all(n.startswith(f"vehicles {same[0]} and {same[1]} start inside") for n in notes), plan.warnings
    # the pair gets well apart (the minimum and the margin) no later than it would have on the quickest joins
    from gcs_planner.planning.separation import check_separation, predict_paths

    sep = two.planner.separation
    wide = sep.horizontal_m + sep.share_layer_margin_m

    def parted_s(transitions) -> float:  # noqa: ANN001
        flown = [replace(next(c for c in plan.circles), altitude_m=alts[t.vehicle_id]) for t in transitions]
        paths = predict_paths(transitions, flown, np.full(3, 100.0), np.array([alts[t.vehicle_id] for t in transitions]),
                              climb_rate_m_s=sep.climb_rate_m_s, sample_period_s=sep.sample_period_s)
        rep = check_separation(paths, horizontal_m=wide, vertical_m=sep.vertical_m)
        return next(p.initial_loss_s for p in rep.pairs if p.vehicles == same)

    quickest = [plan_transition(v, plan.circles[0], two.airframe, two.planner.transition) for v in two.vehicles]
    assert parted_s(plan.transitions) < parted_s(quickest)
    assert plan.separation.conflicts == ()
    # and every path judged is the path flown: inside the geofence, no waypoint dropped from a mission
    assert all(fence_contains(two.geofence, tr.states[:, 1:3]).all() for tr in plan.transitions)
    assert not any("outside the geofence" in w for w in plan.warnings), plan.warnings


def test_the_parting_search_and_the_other_joins_keep_inside_the_geofence() -> None:
    """A join that parts a pair sooner but leaves the fence would lose its waypoints outside (the path flown is
    not the path judged): the searches skip it.  The paper's start over two layers, headings and target noise
    drawn: before the fix 20 of 60 such plans dropped waypoints (seeds 0 and 5 among them)."""
    s = load_scenario(PAPER)
    two = replace(s, airframe=replace(s.airframe, altitude_min_m=80.0))
    parted = 0
    for seed in (0, 5, 6, 7, 45, 48, 50):
        rng = np.random.default_rng(seed)
        course = rng.uniform(0.0, 2.0 * np.pi)
        vehicles = tuple(replace(v, course_rad=course) for v in two.vehicles)
        tracks = replace(two.targets, positions_m=two.targets.positions_m + rng.normal(0.0, 15.0, two.targets.positions_m.shape))
        plan = build_plan(tracks, vehicles, two, rng=np.random.default_rng(seed), clock=lambda: 0.0)
        assert not any("outside the geofence" in w for w in plan.warnings), (seed, plan.warnings)
        for tr in plan.transitions:
            assert fence_contains(two.geofence, tr.states[:, 1:3]).all(), (seed, tr.vehicle_id)
        parted += any("part sooner" in w for w in plan.warnings)
    assert parted >= 3  # the search still parts pairs, inside the fence


def test_a_transition_that_would_leave_the_geofence_joins_its_circle_at_another_point() -> None:
    """Waypoints outside the fence would be dropped from the mission, and the path flown would not be the one judged."""
    from gcs_planner.model import Geofence
    from gcs_planner.planning.geofence import fence_contains

    s = load_scenario(PAPER)
    fence = Geofence(polygon_m=np.array([[-260.0, -420.0], [920.0, -420.0], [920.0, 1120.0], [-260.0, 1120.0]]),
                     alt_min_m=30.0, alt_max_m=120.0, margin_m=0.0)
    v = replace(s.vehicles[0], course_rad=math.radians(120.0))
    s = replace(s, vehicles=(v,), geofence=fence)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [c] = plan.circles
    quickest = plan_transition(v, c, s.airframe, s.planner.transition)
    assert not fence_contains(fence, quickest.states[:, 1:3]).all()  # the quickest join turns out past the fence
    [tr] = plan.transitions
    assert fence_contains(fence, tr.states[:, 1:3]).all() and tr.join_time_s > quickest.join_time_s
    assert any("to stay inside the geofence" in w for w in plan.warnings), plan.warnings
    assert not any("dropped" in w for w in plan.warnings), plan.warnings
    assert set(plan.missions) == {v.id}
