"""Config validation: every bad-config case names the file, the key and the problem, exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.app.cli import main
from gcs_planner.config.loader import load_scenario
from gcs_planner.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"
DOWNTOWN = ROOT / "configs" / "downtown.yaml"


def _base() -> dict:
    return yaml.safe_load(DOWNTOWN.read_text())


def _write(tmp_path: Path, doc: dict | str, name: str = "x.yaml") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False))
    return path


def _fails(path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    status = main(["plan", str(path)])
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err
    assert str(path) in err
    return err


def test_shipped_configs_load() -> None:
    paper = load_scenario(PAPER)
    assert len(paper.buildings) == 40
    assert len(paper.vehicles) == 3
    inside = paper.area.contains(paper.targets.positions_m)
    assert inside.sum() == 200
    assert paper.planner.groups == 3
    down = load_scenario(DOWNTOWN)
    assert len(down.buildings) == 5
    assert 99 in down.targets.ids.tolist()


def test_random_city_follows_the_paper(tmp_path: Path) -> None:
    s = load_scenario(PAPER)
    for b in s.buildings:
        fp = b.footprint_m
        w, h = np.ptp(fp[:, 0]), np.ptp(fp[:, 1])
        assert 10 <= w <= 60 and 10 <= h <= 60
        assert 5 <= b.height_m <= 50
        assert s.area.contains(fp).all()
    # no overlaps, streets of at least 8 m between bounding boxes
    boxes = np.array([[b.footprint_m[:, 0].min(), b.footprint_m[:, 1].min(), b.footprint_m[:, 0].max(), b.footprint_m[:, 1].max()] for b in s.buildings])
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, c = boxes[i], boxes[j]
            gap_x = max(c[0] - a[2], a[0] - c[2])
            gap_y = max(c[1] - a[3], a[1] - c[3])
            assert max(gap_x, gap_y) >= 8 - 1e-9


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(tmp_path / "nope.yaml", capsys)
    assert "no such file" in err


def test_yaml_syntax_error_has_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "name: x\narea: {x_m: [0, 500]\nvehicles: []\n")
    err = _fails(path, capsys)
    assert "YAML syntax error" in err
    assert "line 3" in err


def test_empty_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(_write(tmp_path, ""), capsys)
    assert "must be a mapping" in err


def test_unknown_key_suggests_the_right_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["vehicles"][1]["speeed_m_s"] = doc["vehicles"][1].pop("speed_m_s")
    err = _fails(_write(tmp_path, doc), capsys)
    assert "vehicles[1].speeed_m_s: unknown key (did you mean speed_m_s?)" in err
    assert "vehicles[1].speed_m_s: required key is missing" in err


def test_unknown_top_level_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["planer"] = doc["planner"]
    err = _fails(_write(tmp_path, doc), capsys)
    assert "planer: unknown key (did you mean planner?)" in err


def test_wrong_type(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["airframe"]["altitude_m"] = "high"
    doc["planner"]["groups"] = 2.5
    err = _fails(_write(tmp_path, doc), capsys)
    assert "airframe.altitude_m: must be a number, got 'high'" in err
    assert "planner.groups: must be a whole number, got 2.5" in err


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_nan_and_infinity(tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str) -> None:
    text = DOWNTOWN.read_text().replace("position_m: [120, 340]", f"position_m: [{value}, 340]")
    err = _fails(_write(tmp_path, text), capsys)
    assert "targets[0].position_m[0]: must be a finite number" in err


def test_footprint_with_too_few_points(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["city"]["buildings"][2]["footprint_m"] = [[0, 0], [10, 0]]
    err = _fails(_write(tmp_path, doc), capsys)
    assert "city.buildings[2].footprint_m: footprint has 2 distinct points, needs at least 3" in err


def test_self_intersecting_footprint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["city"]["buildings"][0]["footprint_m"] = [[0, 0], [10, 10], [10, 0], [0, 10]]  # a bow tie
    err = _fails(_write(tmp_path, doc), capsys)
    assert "city.buildings[0].footprint_m: footprint is self-intersecting" in err


@pytest.mark.parametrize("height", [0, -5])
def test_non_positive_height(tmp_path: Path, capsys: pytest.CaptureFixture[str], height: float) -> None:
    doc = _base()
    doc["city"]["buildings"][1]["height_m"] = height
    err = _fails(_write(tmp_path, doc), capsys)
    assert f"city.buildings[1].height_m: {height} must be above 0" in err


def test_duplicate_ids(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["vehicles"][1]["id"] = doc["vehicles"][0]["id"]
    doc["vehicles"][1]["sysid"] = doc["vehicles"][0]["sysid"]
    doc["targets"][3]["id"] = doc["targets"][0]["id"]
    err = _fails(_write(tmp_path, doc), capsys)
    assert "vehicles[1].id: duplicate id 1 (also vehicles[0].id)" in err
    assert "vehicles[1].sysid: duplicate sysid 1 (also vehicles[0].sysid)" in err
    assert "targets[3].id: duplicate id 17 (also targets[0].id)" in err


def test_speed_outside_envelope(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["vehicles"][1]["speed_m_s"] = 45
    doc["vehicles"][0]["speed_m_s"] = 12
    path = _write(tmp_path, doc)
    err = _fails(path, capsys)
    assert f"{path}: vehicles[1].speed_m_s: 45 is above airframe.speed_max_m_s (30)" in err
    assert "vehicles[0].speed_m_s: 12 is below airframe.speed_min_m_s (20)" in err


@pytest.mark.parametrize("heading", [400, -90, 360.5, -0.001])
def test_heading_outside_the_compass_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], heading: float) -> None:
    text = DOWNTOWN.read_text().replace("heading_deg: 270,", f"heading_deg: {heading},")
    path = _write(tmp_path, text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if f"heading_deg: {heading}," in row)
    err = _fails(path, capsys)
    assert (f"{path}: vehicles[1].heading_deg: {heading:g} is outside [0, 360] (compass degrees clockwise from north) "
            f"(line {line})") in err


@pytest.mark.parametrize("heading", [0, 359.9, 360])
def test_headings_of_the_compass_are_accepted(tmp_path: Path, heading: float) -> None:
    doc = _base()
    doc["vehicles"][1]["heading_deg"] = heading
    course = load_scenario(_write(tmp_path, doc)).vehicles[1].course_rad
    assert np.isclose(np.cos(course), np.sin(np.radians(heading))) and np.isclose(np.sin(course), np.cos(np.radians(heading)))


@pytest.mark.parametrize(
    ("section", "key"),
    [(("planner",), "seed"), (("sitl",), "seed"), (("targets_random",), "seed"), (("city", "random"), "seed")],
)
def test_negative_seeds_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], section: tuple, key: str) -> None:
    doc = yaml.safe_load(PAPER.read_text())
    node = doc
    for part in section:
        node = node.setdefault(part, {})
    node[key] = -1
    err = _fails(_write(tmp_path, doc), capsys)
    assert f"{'.'.join(section)}.{key}: -1 must be at least 0" in err


def test_an_absurd_target_margin_is_refused_not_a_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = yaml.safe_load(PAPER.read_text())
    doc["targets_random"]["margin_m"] = 1e308  # overflowed numpy's uniform draw before
    err = _fails(_write(tmp_path, doc), capsys)
    assert "targets_random.margin_m: 1e+308 must be at most 100000.0" in err


def test_require_vehicles(tmp_path: Path) -> None:
    doc = _base()
    doc["vehicles"] = []
    path = _write(tmp_path, doc)
    assert load_scenario(path).vehicles == ()  # a plan's preview
    with pytest.raises(ConfigError) as info:
        load_scenario(path, require_vehicles=True)
    [problem] = info.value.problems
    assert problem.path == "vehicles" and "no aircraft to simulate" in problem.message and problem.line is not None
    del doc["vehicles"]
    with pytest.raises(ConfigError, match=r"vehicles: no aircraft to simulate: add at least one entry under vehicles$"):
        load_scenario(_write(tmp_path, doc, "nokey.yaml"), require_vehicles=True)


def test_inverted_envelope(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["airframe"]["speed_max_m_s"] = 10
    err = _fails(_write(tmp_path, doc), capsys)
    assert "airframe.speed_max_m_s: 10 is below airframe.speed_min_m_s (20)" in err


@pytest.mark.parametrize("x_m", [[0, 0], [500, 0]])
def test_area_without_extent(tmp_path: Path, capsys: pytest.CaptureFixture[str], x_m: list[int]) -> None:
    doc = _base()
    doc["area"]["x_m"] = x_m
    err = _fails(_write(tmp_path, doc), capsys)
    assert "area.x_m:" in err and "no positive extent" in err


def test_messages_carry_line_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = DOWNTOWN.read_text()
    text = text.replace("speed_m_s: 22}", "speed_m_s: 45}")
    path = _write(tmp_path, text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "speed_m_s: 45" in row)
    err = _fails(path, capsys)
    assert f"vehicles[1].speed_m_s: 45 is above airframe.speed_max_m_s (30) (line {line})" in err


def test_target_inside_building_is_dropped_with_a_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["targets"].append({"id": 500, "position_m": [70, 90]})  # inside city.buildings[0]
    doc["targets"].append({"id": 501, "position_m": [160, 320]})  # inside city.buildings[1]
    path = _write(tmp_path, doc)
    s = load_scenario(path)
    assert 500 not in s.targets.ids.tolist() and 501 not in s.targets.ids.tolist()
    assert any("dropped 2 target(s) inside buildings" in w for w in s.warnings)
    out = tmp_path / "plan.json"
    assert main(["plan", str(path), "--json", str(out)]) == 0
    doc_out = json.loads(out.read_text())
    assert any("dropped 2 target(s)" in w for w in doc_out["warnings"])
    assert "500" in capsys.readouterr().out


def test_no_targets_is_not_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    doc["targets"] = []
    out = tmp_path / "plan.json"
    assert main(["plan", str(_write(tmp_path, doc)), "--json", str(out)]) == 0
    plan = json.loads(out.read_text())
    assert plan["groups"] == []
    assert any("no targets" in w for w in plan["warnings"])


def test_all_problems_reported_at_once(tmp_path: Path) -> None:
    doc = _base()
    doc["camera"]["fov_deg"] = 400
    doc["origin"]["lat_deg"] = 95
    with pytest.raises(ConfigError) as info:
        load_scenario(_write(tmp_path, doc))
    msg = str(info.value)
    assert "camera.fov_deg: 400 must be at most 180" in msg
    assert "origin.lat_deg: 95 must be at most 90" in msg
    assert len(info.value.problems) == 2


@pytest.mark.slow
def test_random_city_that_cannot_fit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = yaml.safe_load(PAPER.read_text())
    doc["city"]["random"]["count"] = 2000
    err = _fails(_write(tmp_path, doc), capsys)
    assert "city.random.count: could place only" in err


def test_geojson_buildings(tmp_path: Path) -> None:
    from gcs_planner.geo import enu_to_geodetic

    doc = _base()
    lat, lon, _ = enu_to_geodetic(np.array([10, 40, 40, 10, 10.0]), np.array([10, 10, 30, 30, 10.0]), np.zeros(5), lat0_deg=55.8721, lon0_deg=-4.2882, alt0_m=0)
    fc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {"height": 25}, "geometry": {"type": "Polygon", "coordinates": [list(zip(lon.tolist(), lat.tolist()))]}},
            {"type": "Feature", "properties": {"name": "a cafe"}, "geometry": {"type": "Point", "coordinates": [lon[0], lat[0]]}},
        ],
    }
    (tmp_path / "city.geojson").write_text(json.dumps(fc))
    doc["city"]["geojson"] = "city.geojson"
    s = load_scenario(_write(tmp_path, doc))
    geo = [b for b in s.buildings if b.name.startswith("geojson")]
    assert len(geo) == 1
    assert np.allclose(geo[0].footprint_m, [[10, 10], [40, 10], [40, 30], [10, 30]], atol=0.01)
    assert any("skipped 1 feature" in w for w in s.warnings)


def test_geojson_without_polygons(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _base()
    (tmp_path / "empty.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    doc["city"]["geojson"] = "empty.geojson"
    err = _fails(_write(tmp_path, doc), capsys)
    assert "city.geojson:" in err and "no usable Polygon" in err


@pytest.mark.slow
def test_console_script_reports_without_traceback(tmp_path: Path) -> None:
    doc = _base()
    doc["vehicles"][1]["speed_m_s"] = 45
    path = _write(tmp_path, doc)
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_planner.app.cli", "plan", str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    line = next(i for i, row in enumerate(path.read_text().splitlines(), 1) if "speed_m_s: 45" in row)
    assert proc.stderr.strip() == f"{path}: vehicles[1].speed_m_s: 45 is above airframe.speed_max_m_s (30) (line {line})"
