"""The folded camera model: the SITL's nadir camera, the one visibility judge,
the one pointing of the demo and the Monte Carlo, and the one free-ground test."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.model import Area, Camera
from gcs_planner.planning.camera import (
    boresight_max_coverage,
    boresight_towards,
    camera_visible,
    judge_visible,
    point_cameras,
)
from gcs_planner.errors import InputError
from gcs_planner.planning.city import FreeGround, random_buildings, sample_free_ground, search_grid
from gcs_planner.planning.line_of_sight import LineOfSight

AREA = Area(x_min_m=0.0, x_max_m=500.0, y_min_m=0.0, y_max_m=700.0)
CAMERA = Camera(fov_deg=90.0, range_max_m=400.0)


@pytest.fixture(scope="module")
def city():
    buildings = random_buildings(AREA, count=30, height_m=(5.0, 50.0), size_m=(10.0, 60.0), street_m=8.0,
                                 rng=np.random.default_rng(3))
    return buildings, LineOfSight.from_buildings(buildings)


def _scene(rng: np.random.Generator, a: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    uav = np.column_stack([rng.uniform(-100, 600, (a, 2)), rng.uniform(60, 250, a)])
    tgt = np.column_stack([rng.uniform(-100, 600, (n, 2)), np.zeros(n)])
    return uav, tgt


def _nadir_reference(los, uav, tgt, camera):
    """The SITL world's nadir camera as it was written before the fold (sitl/world.py)."""
    rel = tgt[None, :, :] - uav[:, None, :]
    rng = np.linalg.norm(rel, axis=2)
    ok = (rng <= camera.range_max_m) & (-rel[:, :, 2] >= rng * np.cos(np.radians(0.5 * camera.fov_deg)))
    ua, tn = np.nonzero(ok)
    if len(ua):
        ok[ua, tn] = ~los(uav[ua], tgt[tn])
    return ok


def test_nadir_camera_is_the_camera_model_looking_down_bit_for_bit(city) -> None:
    _, los = city
    rng = np.random.default_rng(1)
    for _ in range(20):
        uav, tgt = _scene(rng, 4, 300)
        nadir = camera_visible(los.blocked, uav, None, tgt, CAMERA)
        assert np.array_equal(nadir, _nadir_reference(los.blocked, uav, tgt, CAMERA))
        down = camera_visible(los, uav, np.tile([0.0, 0.0, -1.0], (len(uav), 1)), tgt, CAMERA)
        # the same model: an explicit straight-down boresight differs at most on cone edges
        assert (nadir != down).mean() < 1e-3
    assert nadir.any() and not nadir.all()


def test_judge_is_camera_visible_of_ground_targets_from_any_float_dtype(city) -> None:
    _, los = city
    rng = np.random.default_rng(2)
    uav, tgt = _scene(rng, 3, 400)
    bore = boresight_towards(uav, tgt.mean(axis=0))
    want = camera_visible(los, uav, bore, tgt, CAMERA).any(axis=0)
    assert np.array_equal(judge_visible(los, uav, bore, tgt[:, :2], CAMERA), want)
    u32, b32, t32 = uav.astype(np.float32), bore.astype(np.float32), tgt[:, :2].astype(np.float32)
    want32 = camera_visible(los, u32.astype(float), b32.astype(float),
                            np.column_stack([t32.astype(float), np.zeros(len(t32))]), CAMERA).any(axis=0)
    assert np.array_equal(judge_visible(los, u32, b32, t32, CAMERA), want32)
    assert want.any() and not want.all()
    assert judge_visible(los, uav[:0], bore[:0], tgt[:, :2], CAMERA).tolist() == [False] * len(tgt)
    assert judge_visible(los, uav, bore, np.zeros((0, 2)), CAMERA).shape == (0,)


def test_point_cameras_follows_the_policy(city) -> None:
    _, los = city
    rng = np.random.default_rng(4)
    uav, tgt = _scene(rng, 3, 60)
    aims = np.array([[100.0, 200.0], [np.nan, np.nan], [400.0, 600.0]])
    centroid = Camera(fov_deg=90.0, range_max_m=400.0, boresight="centroid")
    bore = point_cameras(uav, centroid, los=los, area=AREA, picture_xy=tgt[:, :2], aims_xy=aims)
    aimed = boresight_towards(uav, np.column_stack([np.nan_to_num(aims), np.zeros(3)]))
    assert np.array_equal(bore[[0, 2]], aimed[[0, 2]])
    assert bore[1].tolist() == [0.0, 0.0, -1.0]  # no task: straight down
    # with its group's points in the picture, a camera stares at their centroid
    groups = [tgt[:5, :2], np.zeros((0, 2)), np.zeros((0, 2))]
    bore = point_cameras(uav, centroid, los=los, area=AREA, picture_xy=tgt[:, :2], aims_xy=aims, groups_xy=groups)
    assert np.array_equal(bore[0], boresight_towards(uav[:1], tgt[:5].mean(axis=0))[0])
    assert np.array_equal(bore[2], aimed[2])
    # max_coverage: jointly at the picture's points inside the area ...
    inside = AREA.contains(tgt[:, :2])
    assert inside.any() and not inside.all()
    bore = point_cameras(uav, CAMERA, los=los, area=AREA, picture_xy=tgt[:, :2], aims_xy=aims)
    assert np.array_equal(bore, boresight_max_coverage(uav, tgt[inside], CAMERA, los=los, joint=True))
    # ... and at the aim points when nothing known is inside it
    outside = np.array([[-50.0, -50.0]])
    bore = point_cameras(uav, CAMERA, los=los, area=AREA, picture_xy=outside, aims_xy=aims)
    assert np.array_equal(bore[[0, 2]], aimed[[0, 2]])


def test_free_ground_is_outside_every_footprint(city) -> None:
    buildings, _ = city
    ground = FreeGround(buildings)
    rng = np.random.default_rng(5)
    pts = sample_free_ground(buildings, AREA, 500, rng=rng)
    assert ground.outside(pts).all()
    probe = rng.uniform(0, 500, (2000, 2))
    inside_any = np.array([any(np.all((b.footprint_m.min(axis=0) <= p) & (p <= b.footprint_m.max(axis=0)))
                               for b in buildings) for p in probe])  # random buildings are boxes
    assert np.array_equal(ground.outside(probe), ~inside_any)
    assert FreeGround(()).outside(probe).all()
    a, b = probe[:200], probe[200:400]
    clear = ground.clear_path(a, b)
    assert clear.any() and not clear.all()
    assert not clear[~ground.outside(a)].any()  # a path from inside a building is never clear


def test_search_grid_covers_the_free_ground_of_the_area(city) -> None:
    buildings, _ = city
    pts = search_grid(buildings, AREA, 25.0)
    assert AREA.contains(pts).all() and FreeGround(buildings).outside(pts).all()
    everything = search_grid((), AREA, 25.0)
    assert len(everything) == 21 * 29  # 500 m and 700 m at 25 m, both ends included
    gaps = np.diff(np.unique(everything[:, 0]))
    np.testing.assert_allclose(gaps, 25.0)
    assert 0.5 * len(everything) < len(pts) < len(everything)  # the footprints' points are gone
    with pytest.raises(InputError, match="spacing"):
        search_grid(buildings, AREA, 0.0)


def test_search_points_choose_between_aims_that_hold_the_same_targets() -> None:
    """A camera whose targets the others already hold turns to the search points; no tracked target is given up
    for ground, and a weight of 0 is the unweighted search bit for bit."""
    los = LineOfSight.from_buildings(())
    uav = np.array([[0.0, 0.0, 100.0], [0.0, 50.0, 100.0]])
    tgt = np.array([[0.0, 0.0, 0.0], [10.0, 5.0, 0.0], [-10.0, 10.0, 0.0]])  # under both: either camera holds them all
    east = np.column_stack([np.linspace(50.0, 300.0, 26), np.full(26, 50.0), np.zeros(26)])
    plain = boresight_max_coverage(uav, tgt, CAMERA, los=los, joint=True)
    assert np.array_equal(plain, boresight_max_coverage(uav, tgt, CAMERA, los=los, joint=True, search_xyz=east,
                                                        search_weight=0.0))
    searching = boresight_max_coverage(uav, tgt, CAMERA, los=los, joint=True, search_xyz=east, search_weight=0.01)
    assert camera_visible(los, uav, searching, tgt, CAMERA).any(axis=0).all()  # every target still held
    ground = [int(camera_visible(los, uav, b, east, CAMERA).any(axis=0).sum()) for b in (plain, searching)]
    assert ground[1] > ground[0] + 3  # and more of the ground in view
    assert searching[:, 0].max() > 0.3  # one camera looks east, over the search points, the other holds the targets
    # a target is worth more than all the ground: two targets west stay in view
    two = np.array([[-150.0, 0.0, 0.0], [-200.0, 0.0, 0.0]])
    west = boresight_max_coverage(uav[:1], two, CAMERA, los=los, search_xyz=east, search_weight=0.01)
    assert camera_visible(los, uav[:1], west, two, CAMERA).all()


def test_point_cameras_passes_the_search_points_with_the_camera_weight(city) -> None:
    buildings, los = city
    rng = np.random.default_rng(6)
    uav, tgt = _scene(rng, 3, 40)
    inside = AREA.contains(tgt[:, :2])
    search = search_grid(buildings, AREA, 50.0)
    cam = Camera(fov_deg=90.0, range_max_m=400.0, search_weight=0.02)
    aims = np.full((3, 2), np.nan)
    bore = point_cameras(uav, cam, los=los, area=AREA, picture_xy=tgt[:, :2], aims_xy=aims, search_xy=search)
    want = boresight_max_coverage(uav, tgt[inside], cam, los=los, joint=True,
                                  search_xyz=np.column_stack([search, np.zeros(len(search))]), search_weight=0.02)
    assert np.array_equal(bore, want)
    no_search = Camera(fov_deg=90.0, range_max_m=400.0, search_weight=0.0)
    off = point_cameras(uav, no_search, los=los, area=AREA, picture_xy=tgt[:, :2], aims_xy=aims, search_xy=search)
    assert np.array_equal(off, boresight_max_coverage(uav, tgt[inside], no_search, los=los, joint=True))
