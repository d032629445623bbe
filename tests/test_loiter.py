"""Loiter circles: the objective V, the paper's method and the optimiser."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from gcs_planner.errors import InputError
from gcs_planner.model import Airframe, Area, Building, Camera, Group
from gcs_planner.planning.city import random_buildings, sample_free_ground
from gcs_planner.planning.grouping import group_targets
from gcs_planner.planning.loiter import (
    LoiterSettings,
    circle_points,
    circle_visibility,
    mean_slant_range,
    optimise_circle,
    paper_circle,
    plan_circles,
)
from gcs_planner.planning.visibility import LineOfSight, boresight_towards, camera_visible

AIRFRAME = Airframe(speed_min_m_s=20, speed_max_m_s=30, turn_radius_min_m=200, altitude_m=100)
CAMERA = Camera(fov_deg=120, range_max_m=800)
AREA = Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700)
FAST = LoiterSettings(samples=36)  # a coarser objective keeps the property tests quick


def _box(x0: float, y0: float, x1: float, y1: float, h: float, name: str = "") -> Building:
    return Building(footprint_m=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], height_m=h, name=name)


def _group(gid: int, members: list[int], pos: np.ndarray) -> Group:
    c = pos[members].mean(axis=0)
    return Group(id=gid, target_ids=tuple(members), members=tuple(members), centroid_m=(float(c[0]), float(c[1])))


# --------------------------------------------------------------------------- objective


def test_circle_points_are_equally_spaced_on_the_circle() -> None:
    pts = circle_points(np.array([[10.0, -20.0], [0.0, 0.0]]), 200.0, 100.0, 72)
    assert pts.shape == (2, 72, 3)
    np.testing.assert_allclose(np.hypot(pts[0, :, 0] - 10, pts[0, :, 1] + 20), 200.0)
    np.testing.assert_allclose(pts[..., 2], 100.0)
    np.testing.assert_allclose(pts[1, 0], [200.0, 0.0, 100.0])
    chords = np.linalg.norm(np.diff(pts[1], axis=0), axis=1)
    np.testing.assert_allclose(chords, chords[0])


def test_visibility_is_the_mean_of_the_camera_model() -> None:
    buildings = [_box(-60, -100, -20, 100, 50), _box(30, 30, 60, 60, 25)]
    los = LineOfSight.from_buildings(buildings)
    rng = np.random.default_rng(0)
    tgt = rng.uniform(-15, 15, (20, 2))
    centers = np.array([[0.0, 0.0], [80.0, -30.0]])
    v = circle_visibility(centers, tgt, los=los, airframe=AIRFRAME, camera=CAMERA, samples=24)
    for c, vc in zip(centers, v, strict=True):
        pts = circle_points(c[None], 200, 100, 24)[0]
        aim = np.array([*tgt.mean(axis=0), 0.0])
        vis = camera_visible(los, pts, boresight_towards(pts, aim), np.column_stack([tgt, np.zeros(20)]), CAMERA)
        assert vc == pytest.approx(vis.mean())
    assert 0.0 < v.min() and v.max() < 1.0


def test_visibility_in_an_empty_city_is_one_within_range() -> None:
    los = LineOfSight.from_buildings([])
    v = circle_visibility(np.array([[0.0, 0.0], [5000.0, 0.0]]), np.zeros((1, 2)), los=los, airframe=AIRFRAME, camera=CAMERA)
    assert v.tolist() == [1.0, 0.0]


# --------------------------------------------------------------------------- Figure 4


@pytest.fixture(scope="module")
def figure4() -> tuple[list[Building], np.ndarray]:
    """Targets in a street, a tall wide building just west of them."""
    rng = np.random.default_rng(4)
    tgt = np.column_stack([rng.uniform(-10, 10, 30), rng.uniform(-60, 60, 30)])
    return [_box(-70, -150, -20, 150, 50, name="tower")], tgt


def test_figure4_optimiser_moves_away_from_the_tall_building(figure4) -> None:
    buildings, tgt = figure4
    los = LineOfSight.from_buildings(buildings)
    fa = Area(x_min_m=-400, x_max_m=400, y_min_m=-400, y_max_m=400)
    circle = optimise_circle(tgt, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=fa, rng=np.random.default_rng(0),
                             settings=LoiterSettings(report_paper=True))
    assert circle.visibility > circle.visibility_centroid + 0.05
    assert circle.center_m[0] > 30.0  # pushed east, away from the building
    assert circle.visibility_paper is not None and circle.visibility_paper >= circle.visibility_centroid
    assert circle.visibility >= circle.visibility_paper
    assert circle.center_paper_m is not None and circle.center_paper_m[0] > 0.0


def test_figure4_paper_method_moves_away_from_the_tall_building(figure4) -> None:
    buildings, tgt = figure4
    los = LineOfSight.from_buildings(buildings)
    fa = Area(x_min_m=-400, x_max_m=400, y_min_m=-400, y_max_m=400)
    center, v = paper_circle(tgt, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=fa)
    v_centroid = circle_visibility(tgt.mean(axis=0), tgt, los=los, airframe=AIRFRAME, camera=CAMERA)[0]
    assert center[0] > 0.0 and abs(center[1] - tgt[:, 1].mean()) < 1e-6  # straight east
    assert v > v_centroid
    assert v == pytest.approx(circle_visibility(np.array(center), tgt, los=los, airframe=AIRFRAME, camera=CAMERA)[0])


# --------------------------------------------------------------------------- invariants


@pytest.fixture(scope="module")
def small_city() -> tuple[tuple[Building, ...], LineOfSight]:
    buildings = random_buildings(AREA, count=60, height_m=(5, 50), size_m=(10, 60), street_m=8, rng=np.random.default_rng(9))
    return buildings, LineOfSight.from_buildings(buildings)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), margin=st.sampled_from([None, 0.0, 50.0]))
def test_optimised_circle_invariants(small_city, seed: int, n: int, margin: float | None) -> None:
    buildings, los = small_city
    rng = np.random.default_rng(seed)
    pos = sample_free_ground(buildings, AREA, n, rng=rng)
    s = replace(FAST, flight_margin_m=margin, report_paper=True)
    plan = plan_circles([_group(3, list(range(n)), pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=rng, buildings=buildings, settings=s)
    (c,) = plan.circles
    assert c.group == 3 and c.n_targets == n
    assert c.radius_m == AIRFRAME.turn_radius_min_m and c.altitude_m == AIRFRAME.altitude_m
    fa = AREA.grown(AIRFRAME.turn_radius_min_m if margin is None else margin)
    assert fa.contains(np.array([c.center_m]))[0]
    assert 0.0 <= c.visibility <= 1.0
    assert c.visibility >= c.visibility_centroid and c.visibility >= c.visibility_paper
    again = circle_visibility(np.array(c.center_m), pos, los=los, airframe=AIRFRAME, camera=CAMERA, samples=s.samples, aim_m=c.aim_m)
    assert again[0] == pytest.approx(c.visibility, abs=1e-12)
    np.testing.assert_allclose(c.aim_m, pos.mean(axis=0))


def _brute_slant(center: tuple[float, float], radius: float, altitude: float, targets: np.ndarray, k: int) -> float:
    """Mean UAV-target distance, point by point and target by target."""
    total = 0.0
    for step in range(k):
        ang = 2 * np.pi * step / k
        uav = np.array([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang), altitude])
        for t in targets:
            total += float(np.linalg.norm(uav - np.array([t[0], t[1], 0.0])))
    return total / (k * len(targets))


@settings(max_examples=40, deadline=None)
@given(
    center=st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
    radius=st.floats(1.0, 800.0),
    altitude=st.floats(1.0, 300.0),
    targets=st.lists(st.tuples(st.floats(-1000, 1000), st.floats(-1000, 1000)), min_size=1, max_size=12),
)
def test_mean_slant_range_is_bounded_by_the_closest_and_farthest_points(center, radius, altitude, targets) -> None:
    tgt = np.array(targets, float)
    s = mean_slant_range(center, radius, altitude, tgt, samples=24)
    d = np.linalg.norm(tgt - np.array(center), axis=1)
    nearest = np.sqrt((d - radius) ** 2 + altitude**2)  # each target's closest approach: a lower bound only
    farthest = np.sqrt((d + radius) ** 2 + altitude**2)
    assert s >= altitude * (1 - 1e-12)
    assert nearest.mean() * (1 - 1e-9) <= s <= farthest.mean() * (1 + 1e-9)
    assert s == pytest.approx(_brute_slant(center, radius, altitude, tgt, 24), rel=1e-9)


def test_mean_slant_range_of_a_target_under_the_centre_is_the_hypotenuse() -> None:
    # the case: a 400 m circle flown at 100 m over its targets reads far more than 100 m
    assert mean_slant_range((250.0, 350.0), 400.0, 100.0, np.array([[250.0, 350.0]])) == pytest.approx(np.hypot(400.0, 100.0))
    assert np.isnan(mean_slant_range((0.0, 0.0), 200.0, 100.0, np.zeros((0, 2))))


def test_circle_slant_range_is_the_brute_force_mean(small_city) -> None:
    buildings, los = small_city
    rng = np.random.default_rng(8)
    pos = sample_free_ground(buildings, AREA, 25, rng=rng)
    plan = plan_circles([_group(0, list(range(25)), pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA,
                        rng=rng, buildings=buildings, settings=FAST)
    (c,) = plan.circles
    assert c.mean_slant_range_m > AIRFRAME.altitude_m
    assert c.mean_slant_range_m == pytest.approx(_brute_slant(c.center_m, c.radius_m, c.altitude_m, pos, FAST.samples), rel=1e-9)


def test_seeded_plan_is_reproducible_and_recomputable(small_city) -> None:
    buildings, los = small_city
    rng = np.random.default_rng(21)
    pos = sample_free_ground(buildings, AREA, 150, rng=rng)
    grouping = group_targets(pos, 3, rng=rng)
    a, b = (
        plan_circles(grouping.groups, pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(5), buildings=buildings)
        for _ in range(2)
    )
    assert a == b
    assert len(a.circles) == 3
    for g, c in zip(grouping.groups, a.circles, strict=True):
        assert c.direction == "ccw"
        v = circle_visibility(np.array(c.center_m), pos[list(g.members)], los=los, airframe=AIRFRAME, camera=CAMERA)
        assert v[0] == pytest.approx(c.visibility, abs=1e-12)
        assert c.visibility >= c.visibility_centroid


def test_paper_method_setting_returns_the_paper_circle(small_city) -> None:
    buildings, los = small_city
    pos = sample_free_ground(buildings, AREA, 30, rng=np.random.default_rng(2))
    s = LoiterSettings(method="paper", direction="cw")
    plan = plan_circles([_group(0, list(range(30)), pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), settings=s)
    (c,) = plan.circles
    assert c.visibility == c.visibility_paper and c.center_m == c.center_paper_m
    assert c.direction == "cw"
    center, v = paper_circle(pos, los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=AREA.grown(200), settings=s)
    assert center == pytest.approx(c.center_m) and v == pytest.approx(c.visibility)


def test_one_target_in_the_open_gets_the_circle_centred_on_it() -> None:
    los = LineOfSight.from_buildings([])
    c = optimise_circle(np.array([[250.0, 350.0]]), los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=AREA.grown(200), rng=np.random.default_rng(0))
    assert c.visibility == 1.0
    assert c.center_m == (250.0, 350.0)  # every centre sees it; the nearest circle wins the tie


# --------------------------------------------------------------------------- groups, overlaps, bad input


def test_overlaps_are_reported_for_close_groups_only() -> None:
    los = LineOfSight.from_buildings([])
    pos = np.array([[100.0, 100.0], [110.0, 100.0], [150.0, 120.0], [160.0, 120.0], [450.0, 650.0], [460.0, 650.0]])
    groups = [_group(0, [0, 1], pos), _group(1, [2, 3], pos), _group(2, [4, 5], pos)]
    plan = plan_circles(groups, pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), settings=FAST)
    assert [o.groups for o in plan.overlaps] == [(0, 1)]
    (o,) = plan.overlaps
    c0, c1 = plan.circles[0].center_m, plan.circles[1].center_m
    assert o.distance_m == pytest.approx(np.hypot(c0[0] - c1[0], c0[1] - c1[1]))
    assert o.distance_m < 400.0


def test_empty_group_is_an_input_error() -> None:
    los = LineOfSight.from_buildings([])
    with pytest.raises(InputError, match="group 4 has no targets"):
        plan_circles([Group(id=4, target_ids=(), members=(), centroid_m=(0.0, 0.0))], np.zeros((0, 2)), los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="empty"):
        optimise_circle(np.zeros((0, 2)), los=los, airframe=AIRFRAME, camera=CAMERA, flight_area=AREA, rng=np.random.default_rng(0))


def test_nan_coordinates_are_an_input_error() -> None:
    los = LineOfSight.from_buildings([])
    pos = np.array([[1.0, 2.0], [np.nan, 3.0]])
    with pytest.raises(InputError, match=r"non-finite.*rows \[1\]"):
        plan_circles([_group(0, [0, 1], np.zeros((2, 2)))], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="non-finite"):
        circle_visibility(np.array([[np.inf, 0.0]]), np.zeros((1, 2)), los=los, airframe=AIRFRAME, camera=CAMERA)


def test_member_rows_out_of_range_are_an_input_error() -> None:
    los = LineOfSight.from_buildings([])
    with pytest.raises(InputError, match="outside"):
        plan_circles([Group(id=0, target_ids=(9,), members=(9,), centroid_m=(0.0, 0.0))], np.zeros((2, 2)), los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0))


def test_targets_inside_buildings_are_left_out_with_a_warning() -> None:
    buildings = [_box(200, 300, 240, 340, 20, name="city.buildings[0]")]
    los = LineOfSight.from_buildings(buildings)
    pos = np.array([[100.0, 100.0], [120.0, 110.0], [220.0, 320.0]])
    group = Group(id=0, target_ids=(7, 8, 9), members=(0, 1, 2), centroid_m=(0.0, 0.0))
    plan = plan_circles([group], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), buildings=buildings, settings=FAST)
    (c,) = plan.circles
    assert c.n_targets == 2
    assert any("inside buildings" in w and "9" in w for w in plan.warnings)
    v = circle_visibility(np.array(c.center_m), pos[:2], los=los, airframe=AIRFRAME, camera=CAMERA, samples=FAST.samples)
    assert v[0] == pytest.approx(c.visibility)


def test_group_entirely_inside_buildings_gets_a_defined_result() -> None:
    buildings = [_box(200, 300, 240, 340, 20)]
    los = LineOfSight.from_buildings(buildings)
    pos = np.array([[210.0, 310.0], [230.0, 330.0]])
    plan = plan_circles([_group(0, [0, 1], pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), buildings=buildings)
    (c,) = plan.circles
    assert c.visibility == 0.0 and c.n_targets == 0
    assert c.center_m == (220.0, 320.0)
    assert any("every target is inside a building" in w for w in plan.warnings)


def test_circle_is_kept_off_a_building_taller_than_the_flight_altitude() -> None:
    mast = _box(280, 340, 300, 360, 150, name="city.buildings[2]")  # 200 m east of the group
    los = LineOfSight.from_buildings([mast])
    pos = np.array([[80.0, 350.0], [90.0, 345.0], [85.0, 360.0]])
    plan = plan_circles([_group(0, [0, 1, 2], pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), buildings=[mast], settings=FAST)
    (c,) = plan.circles
    ring = Point(c.center_m).buffer(c.radius_m, quad_segs=256).exterior
    assert not ring.intersects(Polygon(mast.footprint_m))
    assert not plan.warnings


def test_unavoidable_tall_building_is_warned_by_name() -> None:
    # a tall block round a 100 m courtyard, reached by a 10 m slot: no 200 m circle clears it
    ring = [(-1000, -1000), (1500, -1000), (1500, 1700), (255, 1700), (255, 400), (300, 400), (300, 300),
            (200, 300), (200, 400), (245, 400), (245, 1700), (-1000, 1700)]
    huge = Building(footprint_m=ring, height_m=150, name="city.buildings[0]")
    los = LineOfSight.from_buildings([huge])
    pos = np.array([[250.0, 350.0], [260.0, 350.0]])
    plan = plan_circles([_group(0, [0, 1], pos)], pos, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA, rng=np.random.default_rng(0), buildings=[huge], settings=FAST)
    assert any("would hit" in w and "city.buildings[0]" in w for w in plan.warnings)


@pytest.mark.parametrize(
    "kwargs",
    [{"samples": 2}, {"method": "best"}, {"direction": "up"}, {"flight_margin_m": -1.0}, {"paper_step_m": 0.0}, {"finalists": 0}],
)
def test_bad_settings_are_input_errors(kwargs: dict) -> None:
    with pytest.raises(InputError):
        LoiterSettings(**kwargs)
