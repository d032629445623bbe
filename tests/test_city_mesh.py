"""City mesh: footprints extruded into one trimesh, and mesh files loaded."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from shapely.geometry import Polygon

from gcs_planner.config.city_io import load_mesh_file
from gcs_planner.errors import InputError
from gcs_planner.model import Area, Building
from gcs_planner.planning.city import (
    city_mesh,
    mesh_problems,
    random_buildings,
    tall_buildings,
    triangulate_footprint,
)

L_SHAPE = [(0.0, 0.0), (30.0, 0.0), (30.0, 10.0), (10.0, 10.0), (10.0, 30.0), (0.0, 30.0)]


def _box(x0: float, y0: float, x1: float, y1: float, h: float, name: str = "") -> Building:
    return Building(footprint_m=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], height_m=h, name=name)


def test_boxes_extrude_to_a_watertight_mesh_of_the_right_volume() -> None:
    buildings = [_box(0, 0, 10, 20, 15), _box(30, 0, 40, 5, 40)]
    mesh = city_mesh(buildings)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(10 * 20 * 15 + 10 * 5 * 40)
    np.testing.assert_allclose(mesh.bounds, [[0, 0, 0], [40, 20, 40]])


def test_concave_footprint_keeps_its_notch() -> None:
    mesh = city_mesh([Building(footprint_m=L_SHAPE, height_m=12.0)])
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(Polygon(L_SHAPE).area * 12.0)
    # the notch corner (20, 20) is outside the solid, the arm (5, 20) inside
    inside = mesh.contains([[20.0, 20.0, 6.0], [5.0, 20.0, 6.0]])
    assert inside.tolist() == [False, True]


@pytest.mark.parametrize("footprint", [L_SHAPE, [(0, 0), (10, 0), (10, 10), (5, 4), (0, 10)], [(0, 0), (4, 0), (0, 3)]])
def test_triangulation_tiles_the_footprint_counter_clockwise(footprint: list) -> None:
    vertices, faces = triangulate_footprint(np.array(footprint, dtype=float))
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    signed = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    assert (signed > 0).all()
    assert signed.sum() == pytest.approx(Polygon(footprint).area)
    union = shapely.union_all([Polygon(vertices[f]) for f in faces])
    assert union.symmetric_difference(Polygon(footprint)).area == pytest.approx(0.0, abs=1e-9)


def test_random_city_mesh_volume_matches_its_buildings() -> None:
    area = Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700)
    buildings = random_buildings(area, count=60, height_m=(5, 50), size_m=(10, 60), street_m=8, rng=np.random.default_rng(3))
    mesh = city_mesh(buildings)
    assert mesh.is_watertight
    expected = sum(Polygon(b.footprint_m).area * b.height_m for b in buildings)
    assert mesh.volume == pytest.approx(expected, rel=1e-9)


def test_extra_mesh_is_merged() -> None:
    extra = trimesh.creation.box(extents=[10, 10, 10])
    extra.apply_translation([100, 100, 5])
    mesh = city_mesh([_box(0, 0, 10, 10, 10)], extra)
    assert len(mesh.faces) == 12 + 12
    assert mesh.volume == pytest.approx(2000.0)


def test_nothing_to_build_gives_an_empty_mesh() -> None:
    mesh = city_mesh([])
    assert len(mesh.faces) == 0


@pytest.mark.parametrize("height", [0.0, -3.0, float("nan")])
def test_bad_height_is_an_input_error(height: float) -> None:
    with pytest.raises(InputError, match="height"):
        city_mesh([_box(0, 0, 1, 1, height, name="city.buildings[0]")])


def test_bad_footprint_is_an_input_error_naming_the_building() -> None:
    bowtie = Building(footprint_m=[(0, 0), (10, 10), (10, 0), (0, 10)], height_m=5, name="city.buildings[4]")
    with pytest.raises(InputError, match=r"city\.buildings\[4\].*self-intersecting"):
        city_mesh([bowtie])


def test_tall_buildings_are_those_reaching_the_altitude() -> None:
    buildings = [_box(0, 0, 1, 1, 50), _box(5, 0, 6, 1, 100), _box(10, 0, 11, 1, 120)]
    assert tall_buildings(buildings, 100.0) == (1, 2)


# --------------------------------------------------------------------------- files


def test_load_round_trips_a_mesh_file(tmp_path) -> None:
    box = trimesh.creation.box(extents=[20, 10, 30])
    box.apply_translation([0, 0, 15])
    path = tmp_path / "city.stl"
    box.export(path)
    loaded = load_mesh_file(path)
    assert len(loaded.faces) == 12
    assert loaded.volume == pytest.approx(6000.0)
    assert mesh_problems(loaded) == ()


def test_missing_file_is_an_input_error(tmp_path) -> None:
    with pytest.raises(InputError, match="no such mesh file"):
        load_mesh_file(tmp_path / "nope.obj")


def test_directory_is_an_input_error(tmp_path) -> None:
    with pytest.raises(InputError, match="not a file"):
        load_mesh_file(tmp_path)


def test_garbage_file_is_an_input_error(tmp_path) -> None:
    path = tmp_path / "city.glb"
    path.write_bytes(b"\x00\x01 definitely not a mesh \xff" * 10)
    with pytest.raises(InputError, match="city.glb"):
        load_mesh_file(path)


def test_unknown_format_is_an_input_error(tmp_path) -> None:
    path = tmp_path / "city.xyz123"
    path.write_text("1 2 3\n")
    with pytest.raises(InputError, match="city.xyz123"):
        load_mesh_file(path)


def test_mesh_with_no_faces_is_an_input_error(tmp_path) -> None:
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="no faces"):
        load_mesh_file(path)


def test_open_mesh_is_loaded_with_a_warning(tmp_path) -> None:
    box = trimesh.creation.box(extents=[10, 10, 10])
    box.update_faces(np.arange(len(box.faces)) != 0)
    path = tmp_path / "open.obj"
    box.export(path)
    loaded = load_mesh_file(path)
    problems = mesh_problems(loaded)
    assert any("not watertight" in p for p in problems)


def test_mesh_far_below_ground_is_warned() -> None:
    box = trimesh.creation.box(extents=[10, 10, 10])
    box.apply_translation([0, 0, -50])
    assert any("below the ground" in p for p in mesh_problems(box))
