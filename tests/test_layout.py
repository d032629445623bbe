"""Fleet layouts: the fleet objective F, the shared circle, the choice and its hysteresis."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_scenario, scenario_from_mapping
from gcs_planner.errors import InputError
from gcs_planner.mav_enums import MAV_CMD_NAV_LOITER_UNLIM
from gcs_planner.model import Airframe, Area, Building, Camera
from gcs_planner.planning.city import random_buildings, sample_free_ground, search_grid
from gcs_planner.planning.geofence import fence_contains
from gcs_planner.planning.layout import (
    SHARED_GROUP,
    choose_layout,
    ground_cover,
    groups_visibility,
    shared_circle,
    shared_visibility,
)
from gcs_planner.planning.loiter import LoiterCircle, LoiterSettings, circle_points
from gcs_planner.planning.missions import loiter_changed, loiter_key
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.planning.visibility import LineOfSight, boresight_towards, camera_visible

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"
AIRFRAME = Airframe(speed_min_m_s=20, speed_max_m_s=30, turn_radius_min_m=200, altitude_m=100)
CAMERA = Camera(fov_deg=120, range_max_m=800)
AREA = Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700)
FLIGHT = AREA.grown(200)


def _circle(center, radius=200.0, aim=None, group=0) -> LoiterCircle:
    aim = center if aim is None else aim
    return LoiterCircle(
        group=group, center_m=tuple(center), radius_m=radius, altitude_m=100.0, direction="ccw", visibility=0.0,
        visibility_centroid=0.0, visibility_paper=None, center_paper_m=None, mean_slant_range_m=0.0, aim_m=tuple(aim),
        n_targets=1, evaluations=0,
    )


@pytest.fixture(scope="module")
def city():
    rng = np.random.default_rng(4)
    buildings = random_buildings(AREA, count=40, height_m=(5, 50), size_m=(10, 60), street_m=8, rng=rng)
    los = LineOfSight.from_buildings(buildings)
    targets = sample_free_ground(buildings, AREA, 120, rng=rng)
    return buildings, los, targets


def _brute_shared(center, radius, targets, n, los, k):
    """F by the camera model, vehicle by vehicle, phase by phase (no shortcuts)."""
    aim = np.array([*targets.mean(axis=0), 0.0])
    tgt = np.column_stack([targets, np.zeros(len(targets))])
    seen = np.zeros((k, len(targets)), bool)
    for step in range(k):
        ang = 2 * np.pi * (step + np.arange(n) * k / n) / k
        uav = np.column_stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang), np.full(n, 100.0)])
        seen[step] = camera_visible(los, uav, boresight_towards(uav, aim), tgt, CAMERA).any(axis=0)
    return seen.mean()


def test_shared_visibility_is_the_camera_model_over_evenly_spaced_vehicles(city) -> None:
    _, los, targets = city
    for n in (1, 2, 3):
        f = shared_visibility(np.array([[250.0, 350.0]]), np.array([380.0]), targets, n, los=los, altitude_m=100.0,
                              camera=CAMERA, samples=36)
        assert f[0] == pytest.approx(_brute_shared((250.0, 350.0), 380.0, targets, n, los, 36), abs=1e-12)


def test_more_vehicles_never_see_less(city) -> None:
    _, los, targets = city
    c = np.array([[250.0, 350.0], [100.0, 500.0]])
    r = np.array([300.0, 450.0])
    f = [shared_visibility(c, r, targets, n, los=los, altitude_m=100.0, camera=CAMERA, samples=24) for n in (1, 2, 3, 4, 6)]
    for lo, hi in zip(f, f[1:]):
        assert (hi >= lo - 1e-12).all()  # 24 phases: 1 | 2 | 4 and 3 | 6 nest; 2 -> 3 is not a refinement
    assert (f[-1] >= f[0]).all() and (f[-1] <= 1.0).all()


def test_groups_visibility_is_one_minus_the_product_of_misses(city) -> None:
    _, los, targets = city
    circles = [_circle((100.0, 200.0), aim=(120.0, 220.0)), _circle((380.0, 520.0), aim=(350.0, 500.0), group=1)]
    tgt = np.column_stack([targets, np.zeros(len(targets))])
    miss = np.ones(len(targets))
    for c in circles:
        pts = circle_points(np.array([c.center_m]), c.radius_m, 100.0, 36)[0]
        p = camera_visible(los, pts, boresight_towards(pts, np.array([*c.aim_m, 0.0])), tgt, CAMERA).mean(axis=0)
        miss *= 1 - p
    assert groups_visibility(circles, targets, los=los, camera=CAMERA, samples=36) == pytest.approx(1 - miss.mean())
    one = groups_visibility(circles[:1], targets, los=los, camera=CAMERA, samples=36)
    assert one <= groups_visibility(circles, targets, los=los, camera=CAMERA, samples=36)


def test_shared_circle_invariants(city) -> None:
    buildings, los, targets = city
    s = LoiterSettings()
    c = shared_circle(targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT, settings=s)
    assert c.group == SHARED_GROUP
    assert AIRFRAME.turn_radius_min_m <= c.radius_m <= s.shared_radius_max_m
    assert FLIGHT.contains(np.array([c.center_m]))[0]
    again = shared_visibility(np.array([c.center_m]), np.array([c.radius_m]), targets, 3, los=los, altitude_m=100.0,
                              camera=CAMERA, samples=s.shared_samples, aim_m=c.aim_m)[0]
    assert c.visibility == pytest.approx(again, abs=1e-12)
    assert c.visibility >= c.visibility_centroid - 1e-12  # never below the minimum-radius circle on the centroid
    assert shared_circle(targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT, settings=s) == c


def test_ground_cover_is_the_line_of_sight_from_evenly_spaced_vehicles(city) -> None:
    buildings, los, _ = city
    ground = search_grid(buildings, AREA, 50.0)
    pts = np.column_stack([ground, np.zeros(len(ground))])
    k, n, center, radius = 12, 3, (250.0, 350.0), 300.0
    seen = np.zeros((k, len(ground)), bool)
    for step in range(k):  # brute force: each vehicle, each phase, each point, by the segment test
        ang = 2 * np.pi * (step + np.arange(n) * k / n) / k
        uav = np.column_stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang), np.full(n, 100.0)])
        for u in uav:
            near = np.linalg.norm(pts - u, axis=1) <= CAMERA.range_max_m
            seen[step] |= near & ~los.blocked(np.broadcast_to(u, pts.shape), pts)
    g = ground_cover(np.array([center]), np.array([radius]), ground, n, los=los, altitude_m=100.0,
                     range_m=CAMERA.range_max_m, samples=k)
    assert g[0] == pytest.approx(seen.mean(), abs=1e-12)
    assert 0.5 < g[0] < 1.0  # the city hides some of its ground
    far = ground_cover(np.array([center]), np.array([radius]), ground, n, los=los, altitude_m=100.0, range_m=1.0, samples=k)
    assert far[0] == 0.0


def test_shared_circle_with_ground_cover_reports_its_f_and_sees_more_ground(city) -> None:
    buildings, los, targets = city
    ground = search_grid(buildings, AREA, 25.0)
    plain_s, cover_s = LoiterSettings(), LoiterSettings(shared_ground_weight=0.6)
    kw = dict(los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT)
    plain = shared_circle(targets, 3, **kw, settings=plain_s)
    assert shared_circle(targets, 3, **kw, settings=plain_s, ground_m=ground) == plain  # weight 0: the ground is unused
    cover = shared_circle(targets, 3, **kw, settings=cover_s, ground_m=ground)
    f = shared_visibility(np.array([cover.center_m]), np.array([cover.radius_m]), targets, 3, los=los, altitude_m=100.0,
                          camera=CAMERA, samples=cover_s.shared_samples, aim_m=cover.aim_m)[0]
    assert cover.visibility == pytest.approx(f, abs=1e-12)  # the visibility is F, whatever was maximised
    g = [ground_cover(np.array([c.center_m]), np.array([c.radius_m]), ground, 3, los=los, altitude_m=100.0,
                      range_m=CAMERA.range_max_m)[0] for c in (plain, cover)]
    assert g[1] >= g[0] - 1e-12
    blend = [0.4 * c.visibility + 0.6 * gg for c, gg in zip((plain, cover), g)]
    assert blend[1] >= blend[0] - 0.01  # the search's objective, up to the screening's subsampling
    assert shared_circle(targets, 3, **kw, settings=cover_s, ground_m=ground) == cover  # deterministic


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4))
def test_shared_circle_never_below_the_grid_start(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    buildings = random_buildings(AREA, count=25, height_m=(5, 50), size_m=(10, 60), street_m=8, rng=rng)
    los = LineOfSight.from_buildings(buildings)
    targets = sample_free_ground(buildings, AREA, int(rng.integers(1, 80)), rng=rng)
    s = LoiterSettings(shared_samples=12)
    c = shared_circle(targets, n, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT, settings=s)
    assert 0.0 <= c.visibility_centroid <= c.visibility <= 1.0
    assert AIRFRAME.turn_radius_min_m <= c.radius_m <= s.shared_radius_max_m


def test_shared_circle_keeps_off_tall_buildings() -> None:
    tower = Building(footprint_m=[(420, 330), (460, 330), (460, 370), (420, 370)], height_m=150.0)
    los = LineOfSight.from_buildings([tower])
    rng = np.random.default_rng(2)
    targets = rng.uniform([150, 250], [350, 450], (60, 2))
    free = shared_circle(targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT)
    kept = shared_circle(targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT, obstacles=[tower])
    corners = np.array(tower.footprint_m, float)
    d = np.linalg.norm(corners - np.array(kept.center_m), axis=1)
    assert d.max() < kept.radius_m or d.min() > kept.radius_m  # the ring does not cross the tower
    assert kept.visibility <= free.visibility + 1e-12


def test_choose_layout_modes_and_hysteresis(city) -> None:
    _, los, targets = city
    groups = (_circle((120.0, 150.0), aim=(120.0, 150.0)), _circle((380.0, 550.0), aim=(380.0, 550.0), group=1),
              _circle((250.0, 350.0), aim=(250.0, 350.0), group=2))
    kw = dict(los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT)
    forced = choose_layout(groups, targets, 3, settings=LoiterSettings(layout="groups"), **kw)
    assert forced.kind == "groups" and forced.circles == groups and forced.visibility_shared is None
    shared = choose_layout(groups, targets, 3, settings=LoiterSettings(layout="shared"), **kw)
    assert shared.kind == "shared" and len(shared.circles) == 1 and shared.visibility_groups is None
    auto = choose_layout(groups, targets, 3, settings=LoiterSettings(), **kw)
    assert auto.visibility_groups is not None and auto.visibility_shared is not None
    assert auto.kind == ("shared" if auto.visibility_shared > auto.visibility_groups else "groups")
    best = max(auto.visibility_groups, auto.visibility_shared)
    # a previous shared circle slightly worse than the best is kept; a much worse one is not
    near = replace(shared.circles[0], center_m=(shared.circles[0].center_m[0] + 10.0, shared.circles[0].center_m[1]))
    kept = choose_layout(groups, targets, 3, settings=LoiterSettings(shared_hysteresis=0.05), previous_shared=near, **kw)
    assert kept.kept and kept.kind == "shared" and kept.circles[0].center_m == near.center_m
    assert kept.visibility_shared >= best - 0.05
    far = replace(near, center_m=(1500.0, 1500.0))
    moved = choose_layout(groups, targets, 3, settings=LoiterSettings(shared_hysteresis=0.05), previous_shared=far, **kw)
    assert not moved.kept and moved.circles[0].center_m != far.center_m
    strict = choose_layout(groups, targets, 3, settings=LoiterSettings(shared_hysteresis=0.0), previous_shared=near, **kw)
    assert not strict.kept or strict.visibility_shared >= best  # kept only when at least as good


def _brute_slant(center, radius, targets, k, altitude=100.0):
    """Mean UAV-target distance over the circle's k points and the targets, pair by pair."""
    d = []
    for step in range(k):
        ang = 2 * np.pi * step / k
        uav = np.array([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang), altitude])
        d += [np.linalg.norm(uav - np.array([t[0], t[1], 0.0])) for t in targets]
    return float(np.mean(d))


def test_shared_circle_slant_range_is_over_its_points_not_the_closest_approach(city) -> None:
    _, los, targets = city
    s = LoiterSettings()
    c = shared_circle(targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT, settings=s)
    # a stand-off ring round the targets: most of them are inside it, so the old closest-approach
    # figure was the altitude, 100 m; a UAV on the ring is never that close to a target inside it
    inside = np.linalg.norm(targets - np.array(c.center_m), axis=1) < c.radius_m
    assert inside.mean() > 0.5
    assert c.mean_slant_range_m > np.sqrt((c.radius_m - np.linalg.norm(targets[inside] - np.array(c.center_m), axis=1).max()) ** 2
                                          + AIRFRAME.altitude_m**2)
    assert c.mean_slant_range_m == pytest.approx(_brute_slant(c.center_m, c.radius_m, targets, s.samples), rel=1e-9)


def test_a_kept_shared_circle_gets_the_slant_range_of_the_new_targets(city) -> None:
    _, los, targets = city
    prev = replace(_circle((250.0, 350.0), radius=400.0, group=SHARED_GROUP), mean_slant_range_m=0.0)  # as a flown circle adopted
    out = choose_layout((_circle((250.0, 350.0)),), targets, 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT,
                        settings=LoiterSettings(layout="shared", shared_hysteresis=1.0), previous_shared=prev)
    assert out.kept
    assert out.circles[0].mean_slant_range_m == pytest.approx(_brute_slant((250.0, 350.0), 400.0, targets, 72), rel=1e-9)


def test_bad_inputs_are_input_errors(city) -> None:
    _, los, targets = city
    with pytest.raises(InputError, match="at least one target"):
        shared_circle(np.zeros((0, 2)), 3, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=FLIGHT)
    with pytest.raises(InputError, match="non-finite"):
        groups_visibility([_circle((0.0, 0.0))], np.array([[np.nan, 1.0]]), los=los, camera=CAMERA)
    with pytest.raises(InputError, match="at least one vehicle"):
        shared_visibility(np.zeros((1, 2)), np.array([200.0]), targets, 0, los=los, altitude_m=100.0, camera=CAMERA)
    with pytest.raises(InputError, match="layout"):
        LoiterSettings(layout="ring")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- in the pipeline


def test_shared_plan_spaces_every_vehicle_round_one_circle() -> None:
    s = load_scenario(PAPER)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert plan.layout == "shared"
    [c] = plan.circles
    a = sorted(plan.assignment.assignments, key=lambda x: x.slot)
    assert [x.slot for x in a] == [0, 1, 2] and {x.n_sharing for x in a} == {3} and {x.group_id for x in a} == {SHARED_GROUP}
    for vid, items in plan.missions.items():
        [loiter] = [it for it in items if it.command == MAV_CMD_NAV_LOITER_UNLIM]
        assert abs(loiter.param3) == pytest.approx(c.radius_m, abs=1.0)
    # the next plan keeps the circle (hysteresis), so no aircraft would get a new mission
    nxt = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(2), clock=lambda: 0.0, previous=plan)
    assert nxt.layout == "shared" and nxt.circles[0].center_m == c.center_m and nxt.circles[0].radius_m == c.radius_m
    assert not loiter_changed(loiter_key(c), loiter_key(nxt.circles[0]), 15.0)


@pytest.mark.parametrize("layout", ["shared", "groups"])
def test_plan_slant_ranges_are_the_brute_force_means(layout: str) -> None:
    s = load_scenario(PAPER)
    s = replace(s, planner=replace(s.planner, loiter=replace(s.planner.loiter, layout=layout)))
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert plan.layout == layout
    members = {g.id: list(g.members) for g in plan.grouping.groups}
    for c in plan.circles:
        xy = plan.tracks.positions_m if c.group == SHARED_GROUP else plan.tracks.positions_m[members[c.group]]
        assert c.mean_slant_range_m >= c.altitude_m
        assert c.mean_slant_range_m == pytest.approx(
            _brute_slant(c.center_m, c.radius_m, xy, s.planner.loiter.samples, c.altitude_m), rel=1e-9)


def test_circles_moved_into_the_fence_get_the_slant_range_of_where_they_are() -> None:
    doc = yaml.safe_load(PAPER.read_text())
    doc["planner"]["geofence"] = {"polygon_m": [[0, 0], [500, 0], [500, 700], [0, 700]], "margin_m": 0}
    doc["planner"]["loiter"] = {"layout": "groups"}
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    free = build_plan(s.targets, s.vehicles, replace(s, geofence=None), rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert sum(a.center_m != b.center_m for a, b in zip(plan.circles, free.circles, strict=True)) >= 2  # circles moved
    members = {g.id: list(g.members) for g in plan.grouping.groups}
    for c in plan.circles:
        brute = _brute_slant(c.center_m, c.radius_m, plan.tracks.positions_m[members[c.group]], s.planner.loiter.samples,
                             c.altitude_m)
        assert c.mean_slant_range_m == pytest.approx(brute, rel=1e-9)


def test_plan_without_targets_has_no_slant_range() -> None:
    from gcs_planner.model import Tracks
    from gcs_planner.exports.plan_json import plan_to_json

    s = load_scenario(PAPER)
    plan = build_plan(Tracks.empty(), s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    [c] = plan_to_json(plan, s)["circles"]
    assert c["group"] == -1 and c["mean_slant_range_m"] is None  # not 0.0, which no aircraft at 100 m can have


def test_paper_preset_flies_one_circle_per_group() -> None:
    doc = yaml.safe_load(PAPER.read_text())
    doc["planner"]["preset"] = "paper"
    s = scenario_from_mapping(doc, source="test")
    assert s.planner.loiter.layout == "groups"
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0)
    assert plan.layout == "groups" and len(plan.circles) == 3


def test_a_shared_circle_too_big_for_the_fence_falls_back_to_groups() -> None:
    doc = yaml.safe_load(PAPER.read_text())
    doc["planner"]["geofence"] = {"polygon_m": [[-150, -150], [650, -150], [650, 850], [-150, 850]], "margin_m": 10}
    doc["planner"]["loiter"] = {"layout": "shared", "shared_radius_max_m": 600}
    s = scenario_from_mapping(doc, source="test")
    s = replace(s, planner=replace(s.planner, loiter=replace(s.planner.loiter, shared_radius_step_m=400.0)))
    ctx = PlanningContext.from_scenario(s)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0, context=ctx)
    if plan.layout == "shared":  # the search found a ring that fits: it must really fit
        assert fence_contains(s.geofence, np.array([plan.circles[0].center_m]), radius_m=plan.circles[0].radius_m)[0]
    else:
        assert any("shared circle does not fit" in w for w in plan.warnings) and len(plan.circles) == 3


def test_loiter_changed_is_the_daemons_rule() -> None:
    key = (10.0, 20.0, 300.0, "ccw")
    assert loiter_changed(None, key, 15.0)
    assert not loiter_changed(key, (20.0, 25.0, 300.3, "ccw"), 15.0)
    assert loiter_changed(key, (30.0, 20.0, 300.0, "ccw"), 15.0)
    assert loiter_changed(key, (10.0, 20.0, 301.0, "ccw"), 15.0)
    assert loiter_changed(key, (10.0, 20.0, 300.0, "cw"), 15.0)


def test_layout_config_keys_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_planner.app.cli import main

    doc = yaml.safe_load(PAPER.read_text())
    doc["planner"]["loiter"] = {"layout": "ring", "shared_hysteresis": 2}
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    assert main(["plan", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "planner.loiter.layout" in err and "planner.loiter.shared_hysteresis" in err
