"""Line of sight (every backend) and the camera model."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.errors import InputError
from gcs_planner.model import Area, Building, Camera
from gcs_planner.planning.city import random_buildings
from gcs_planner.planning.visibility import (
    END_CLEARANCE_M,
    LineOfSight,
    boresight_max_coverage,
    boresight_towards,
    camera_visible,
    embree_available,
    in_camera_cone,
)

BACKENDS = [b for b in ("embree", "numpy", "trimesh") if b != "embree" or embree_available()]
needs_embree = pytest.mark.skipif(not embree_available(), reason="embreex is not installed")


def _box(x0: float, y0: float, x1: float, y1: float, h: float, name: str = "") -> Building:
    return Building(footprint_m=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], height_m=h, name=name)


BOX = _box(40, -10, 60, 10, 30)  # 20 x 20 m, 30 m tall, centred on (50, 0)
L_SHAPE = Building(
    footprint_m=[(0, 0), (30, 0), (30, 10), (10, 10), (10, 30), (0, 30)], height_m=20, name="L"
)


@pytest.fixture(scope="module", params=BACKENDS)
def box_los(request: pytest.FixtureRequest) -> LineOfSight:
    return LineOfSight.from_buildings([BOX], backend=request.param)


def _blocked(los: LineOfSight, observer: list[float], target: list[float]) -> bool:
    return bool(los.blocked(np.array([observer], float), np.array([target], float))[0])


# --------------------------------------------------------------------------- hand-built cases


def test_box_between_observer_and_target_blocks(box_los: LineOfSight) -> None:
    assert _blocked(box_los, [100, 0, 20], [0, 0, 0])
    assert _blocked(box_los, [0, 0, 0], [100, 0, 20])  # either way round


def test_box_beside_the_segment_does_not_block(box_los: LineOfSight) -> None:
    assert not _blocked(box_los, [100, 20, 20], [0, 20, 0])
    assert not _blocked(box_los, [100, -15, 5], [0, -15, 5])


def test_segment_over_the_roof_is_clear_and_just_under_it_is_blocked(box_los: LineOfSight) -> None:
    assert not _blocked(box_los, [100, 0, 31], [0, 0, 31])
    assert _blocked(box_los, [100, 0, 29], [0, 0, 29])


def test_segment_ending_just_short_of_a_wall_is_clear(box_los: LineOfSight) -> None:
    assert not _blocked(box_los, [0, 0, 10], [39.5, 0, 10])
    assert not _blocked(box_los, [39.99, 0, 10], [0, 0, 10])
    assert _blocked(box_los, [0, 0, 10], [40.5, 0, 10])  # ... and one entering it is not


def test_target_on_a_roof_is_seen_from_above(box_los: LineOfSight) -> None:
    roof = [50, 0, 30]
    assert not _blocked(box_los, [50, 0, 100], roof)
    assert not _blocked(box_los, [300, 100, 100], roof)
    # from below the roof on the far side, the building is in the way
    assert _blocked(box_los, [-100, 0, 10], [55, 0, 30])


def test_target_at_the_foot_of_a_wall(box_los: LineOfSight) -> None:
    foot = [40, 0, 0]
    assert not _blocked(box_los, [-100, 0, 100], foot)  # seen from its own side
    assert _blocked(box_los, [200, 0, 100], foot)  # hidden from the other side


def test_building_taller_than_the_observer(box_los: LineOfSight) -> None:
    tall = LineOfSight.from_buildings([_box(40, -10, 60, 10, 150)], backend=box_los.backend)
    assert _blocked(tall, [200, 0, 100], [0, 0, 0])
    assert not _blocked(tall, [200, 50, 100], [0, 50, 0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_concave_footprint_notch_is_open(backend: str) -> None:
    los = LineOfSight.from_buildings([L_SHAPE], backend=backend)
    # through the notch (x, y in 10..30): clear; through the arm: blocked
    assert not _blocked(los, [25, 40, 5], [25, 12, 5])
    assert not _blocked(los, [12, 25, 5], [40, 25, 5])
    assert _blocked(los, [5, 40, 5], [5, -5, 5])
    assert _blocked(los, [40, 5, 5], [-5, 5, 5])


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_city_blocks_nothing(backend: str) -> None:
    los = LineOfSight.from_buildings([], backend=backend)
    o = np.array([[0.0, 0, 100], [10, 0, 100]])
    t = np.array([[100.0, 0, 0], [0, 0, 0]])
    assert los.blocked(o, t).tolist() == [False, False]
    assert los.height_max_m == 0.0


def test_zero_length_segment_is_clear(box_los: LineOfSight) -> None:
    assert not _blocked(box_los, [50, 0, 5], [50, 0, 5])


# --------------------------------------------------------------------------- backend agreement


def _random_segments(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.column_stack([rng.uniform(-50, 550, m), rng.uniform(-50, 750, m), rng.uniform(0, 60, m)])
    o = np.column_stack([rng.uniform(-50, 550, m), rng.uniform(-50, 750, m), rng.uniform(0, 120, m)])
    return o, t


@pytest.fixture(scope="module")
def random_city() -> tuple[Building, ...]:
    area = Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700)
    return random_buildings(area, count=80, height_m=(5, 50), size_m=(10, 50), street_m=8, rng=np.random.default_rng(5))


@needs_embree
def test_embree_and_numpy_agree_on_random_segments(random_city: tuple[Building, ...]) -> None:
    o, t = _random_segments(np.random.default_rng(1), 40_000)
    a = LineOfSight.from_buildings(random_city, backend="embree").blocked(o, t)
    b = LineOfSight.from_buildings(random_city, backend="numpy").blocked(o, t)
    assert 0.2 < b.mean() < 0.8  # the sample is not trivially clear or blocked
    assert (a == b).mean() >= 0.999


def test_trimesh_and_numpy_agree_on_random_segments(random_city: tuple[Building, ...]) -> None:
    o, t = _random_segments(np.random.default_rng(2), 1500)
    a = LineOfSight.from_buildings(random_city, backend="trimesh").blocked(o, t)
    b = LineOfSight.from_buildings(random_city, backend="numpy").blocked(o, t)
    assert (a == b).mean() >= 0.999


@needs_embree
def test_concave_city_backends_agree() -> None:
    rng = np.random.default_rng(3)
    buildings = [
        Building(footprint_m=np.array(L_SHAPE.footprint_m) + [60 * i, 60 * j], height_m=float(rng.uniform(5, 40)))
        for i in range(4)
        for j in range(4)
    ]
    m = 20_000
    t = np.column_stack([rng.uniform(-20, 260, m), rng.uniform(-20, 260, m), np.zeros(m)])
    o = np.column_stack([rng.uniform(-20, 260, m), rng.uniform(-20, 260, m), np.full(m, 60.0)])
    a = LineOfSight.from_buildings(buildings, backend="embree").blocked(o, t)
    b = LineOfSight.from_buildings(buildings, backend="numpy").blocked(o, t)
    assert (a == b).mean() >= 0.999


def test_grazing_segments_are_clear_in_the_exact_backend() -> None:
    los = LineOfSight.from_buildings([BOX], backend="numpy")
    # along a wall's plane, over the roof's plane, through a vertical edge only
    o = np.array([[0.0, 10, 10], [0, 0, 30], [40, -10, 50]])
    t = np.array([[100.0, 10, 10], [100, 0, 30], [40, -10, 0]])
    assert not los.blocked(o, t).any()


def test_end_clearance_is_below_a_centimetre() -> None:
    assert 0 < END_CLEARANCE_M < 0.01


@pytest.mark.parametrize("backend", BACKENDS)
def test_blocked_pairs_equals_blocked_on_every_pair(backend: str, random_city: tuple[Building, ...]) -> None:
    rng = np.random.default_rng(4)
    los = LineOfSight.from_buildings(random_city, backend=backend)
    uav = np.column_stack([rng.uniform(0, 500, 12), rng.uniform(0, 700, 12), np.full(12, 100.0)])
    tgt = np.column_stack([rng.uniform(0, 500, 9), rng.uniform(0, 700, 9), np.zeros(9)])
    pairs = los.blocked_pairs(uav, tgt)
    flat = los.blocked(np.repeat(uav, 9, axis=0), np.tile(tgt, (12, 1))).reshape(12, 9)
    assert (pairs == flat).mean() >= 0.99  # float32 rounding of the pair form may flip a grazing pair
    mask = rng.random((12, 9)) < 0.5
    masked = los.blocked_pairs(uav, tgt, mask=mask)
    assert not masked[~mask].any()
    assert (masked[mask] == pairs[mask]).all()


# --------------------------------------------------------------------------- meshes and errors


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "numpy"])
def test_loaded_mesh_blocks(backend: str) -> None:
    box = trimesh.creation.box(extents=[20, 20, 30])
    box.apply_translation([50, 0, 15])
    los = LineOfSight.from_buildings([], mesh=box, backend=backend)
    assert _blocked(los, [100, 0, 20], [0, 0, 0])
    assert not _blocked(los, [100, 30, 20], [0, 30, 0])


def test_numpy_backend_refuses_a_mesh() -> None:
    with pytest.raises(InputError, match="footprints only"):
        LineOfSight.from_buildings([], mesh=trimesh.creation.box(), backend="numpy")


def test_auto_backend_is_resolved() -> None:
    los = LineOfSight.from_buildings([BOX])
    assert los.backend == ("embree" if embree_available() else "numpy")


def test_unknown_backend_is_an_input_error() -> None:
    with pytest.raises(InputError, match="backend"):
        LineOfSight.from_buildings([BOX], backend="optix")


def test_nan_and_bad_shapes_are_input_errors(box_los: LineOfSight) -> None:
    with pytest.raises(InputError, match="non-finite"):
        box_los.blocked(np.array([[np.nan, 0, 0]]), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"\(M, 3\)"):
        box_los.blocked(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError, match="non-finite"):
        box_los.blocked_pairs(np.zeros((1, 3)), np.array([[0, np.inf, 0]]))


# --------------------------------------------------------------------------- camera

CAMERA = Camera(fov_deg=90.0, range_max_m=300.0)


def test_camera_sees_what_is_in_range_in_the_cone_and_unblocked() -> None:
    los = LineOfSight.from_buildings([BOX])
    uav = np.array([[0.0, 0.0, 100.0]])
    down = np.array([[0.0, 0.0, -1.0]])
    targets = np.array(
        [
            [0.0, 0.0, 0.0],  # straight below: visible
            [99.0, 0.0, 0.0],  # 44.7 deg off axis: visible
            [101.0, 0.0, 0.0],  # 45.3 deg: outside the 90 deg cone
            [0.0, -80.0, 0.0],  # inside the cone, clear
            [80.0, 0.0, 0.0],  # in the cone but behind the box
        ]
    )
    vis = camera_visible(los, uav, down, targets, CAMERA)
    assert vis.tolist() == [[True, True, False, True, False]]
    far = camera_visible(los, np.array([[0.0, 0.0, 310.0]]), down, targets[:1], CAMERA)
    assert not far.any()  # beyond range_max


def test_cone_edge_is_inclusive() -> None:
    uav = np.array([[0.0, 0.0, 100.0]])
    down = np.array([[0.0, 0.0, -1.0]])
    edge = np.array([[100.0, 0.0, 0.0]])  # exactly 45 deg off axis
    assert in_camera_cone(uav, down, edge, CAMERA).all()
    assert in_camera_cone(uav, down, np.array([[0.0, 0.0, -200.0]]), CAMERA).all()  # exactly range_max


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    fov=st.floats(10.0, 180.0),
    range_max=st.floats(50.0, 900.0),
)
def test_camera_visible_is_cone_and_range_and_clear_line_of_sight(seed: int, fov: float, range_max: float) -> None:
    rng = np.random.default_rng(seed)
    los = LineOfSight.from_buildings([BOX, L_SHAPE])
    cam = Camera(fov_deg=fov, range_max_m=range_max)
    uav = np.column_stack([rng.uniform(-100, 200, 7), rng.uniform(-100, 200, 7), rng.uniform(40, 150, 7)])
    bore = boresight_towards(uav, rng.uniform(-50, 150, 3) * [1, 1, 0])
    tgt = np.column_stack([rng.uniform(-100, 200, 11), rng.uniform(-100, 200, 11), np.zeros(11)])
    vis = camera_visible(los, uav, bore, tgt, cam)
    rel = tgt[None] - uav[:, None]
    dist = np.linalg.norm(rel, axis=2)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ank,ak->an", rel, bore) / dist, -1, 1)))
    blocked = los.blocked(np.repeat(uav, 11, axis=0), np.tile(tgt, (7, 1))).reshape(7, 11)
    expected = (dist <= range_max) & (angle <= fov / 2 + 1e-6) & ~blocked
    clear_cut = np.abs(angle - fov / 2) > 1e-6  # off the cone's edge, where rounding decides
    assert (vis == expected)[clear_cut].all()


def test_boresight_towards_gives_unit_vectors_and_straight_down_on_the_aim() -> None:
    uav = np.array([[0.0, 0.0, 100.0], [30.0, 40.0, 0.0]])
    b = boresight_towards(uav, [30.0, 40.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0)
    np.testing.assert_allclose(b[0], np.array([30.0, 40.0, -100.0]) / np.linalg.norm([30, 40, 100]))
    np.testing.assert_allclose(b[1], [0.0, 0.0, -1.0])


def test_camera_rejects_bad_input() -> None:
    los = LineOfSight.from_buildings([])
    with pytest.raises(InputError, match="zero length"):
        camera_visible(los, np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), CAMERA)
    with pytest.raises(InputError, match="non-finite"):
        camera_visible(los, np.zeros((1, 3)), np.array([[0, 0, -1.0]]), np.array([[np.nan, 0, 0]]), CAMERA)
    with pytest.raises(InputError, match="must match"):
        camera_visible(los, np.zeros((2, 3)), np.array([[0, 0, -1.0]]), np.ones((1, 3)), CAMERA)


def _held(uav: np.ndarray, bore: np.ndarray, tgt: np.ndarray, cam: Camera) -> np.ndarray:
    return in_camera_cone(uav, bore, tgt, cam).sum(axis=1)


def test_max_coverage_picks_the_larger_cluster() -> None:
    cam = Camera(fov_deg=30.0, range_max_m=1000.0)
    uav = np.array([[0.0, 0.0, 100.0]])
    big = np.column_stack([np.full(6, 200.0) + np.arange(6), np.zeros(6), np.zeros(6)])
    small = np.array([[-200.0, 0.0, 0.0], [-201.0, 1.0, 0.0]])
    tgt = np.vstack([small, big])
    bore = boresight_max_coverage(uav, tgt, cam)
    assert _held(uav, bore, tgt, cam)[0] == 6
    centroid_bore = boresight_towards(uav, tgt.mean(axis=0))
    assert _held(uav, centroid_bore, tgt, cam)[0] < 6


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), fov=st.floats(20.0, 120.0))
def test_max_coverage_never_holds_fewer_than_the_centroid_policy(seed: int, fov: float) -> None:
    rng = np.random.default_rng(seed)
    cam = Camera(fov_deg=fov, range_max_m=2000.0)
    uav = np.column_stack([rng.uniform(-300, 300, 5), rng.uniform(-300, 300, 5), np.full(5, 100.0)])
    tgt = np.column_stack([rng.uniform(-200, 200, 20), rng.uniform(-200, 200, 20), np.zeros(20)])
    bore = boresight_max_coverage(uav, tgt, cam)
    np.testing.assert_allclose(np.linalg.norm(bore, axis=1), 1.0)
    assert (_held(uav, bore, tgt, cam) >= _held(uav, boresight_towards(uav, tgt.mean(axis=0)), tgt, cam)).all()


def test_max_coverage_counts_only_clear_targets_when_given_line_of_sight() -> None:
    cam = Camera(fov_deg=20.0, range_max_m=1000.0)
    los = LineOfSight.from_buildings([_box(60, -30, 80, 30, 90)])
    uav = np.array([[0.0, 0.0, 100.0]])
    hidden = np.column_stack([np.full(5, 150.0), np.linspace(-5, 5, 5), np.zeros(5)])  # behind the tall box
    open_ = np.column_stack([np.full(3, -150.0), np.linspace(-5, 5, 3), np.zeros(3)])
    tgt = np.vstack([hidden, open_])
    bore = boresight_max_coverage(uav, tgt, cam, los=los)
    vis = camera_visible(los, uav, bore, tgt, cam)
    assert vis[0, 5:].all()
