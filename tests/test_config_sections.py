"""Config sections validated straight into the frozen settings: every key reaches its field.

A config writing every key of every settings section with a value that is not
the default must come out with no field left at its default, except the
stages' internal tuning constants, which have no key (listed below).  A key
the schema knows but that this config does not write, or a settings field
added without a key or an entry in ``INTERNAL``, fails here.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.config.loader import load_config
from gcs_planner.errors import ConfigError
from gcs_planner.geo import enu_to_geodetic

ROOT = Path(__file__).resolve().parents[1]
DOWNTOWN = yaml.safe_load((ROOT / "configs" / "downtown.yaml").read_text())

#: settings fields with no config key: tuning constants of the stages
INTERNAL = {
    "LoiterSettings": {
        "screen_candidates", "screen_rings", "screen_ring_points", "screen_targets", "screen_stride", "finalists",
        "local_step_m", "local_tolerance_m", "local_max_polls", "local_stride", "local_finalists",
        "paper_step_m", "paper_batch", "paper_max_steps", "shared_samples",
    },
    "MissionSettings": {"straight_tolerance_rad"},
    "TrackerSettings": {"id_base"},
}

FULL = copy.deepcopy(DOWNTOWN)
FULL["origin"]["alt_m"] = 12.5
FULL["airframe"]["altitude_min_m"] = 70
FULL["camera"]["boresight"] = "centroid"
FULL["camera"]["search_weight"] = 0.2
FULL["camera"]["search_spacing_m"] = 30
FULL["camera"]["aim_candidates"] = 64
FULL["camera"]["gimbal"] = {"model": "ideal", "pitch_min_deg": -80, "pitch_max_deg": 10, "yaw_min_deg": -170,
                            "yaw_max_deg": 170, "slew_rate_deg_s": 60, "command_rate_hz": 5}
FULL["planner"].update({
    "seed": 4, "preset": "default", "line_of_sight": "numpy",
    "grouping": {"refine": False, "tolerance": 2e-5, "refined_tolerance": 3e-2, "max_iterations": 100, "dense_max": 10},
    "loiter": {"samples": 40, "method": "paper", "flight_margin_m": 50, "direction": "cw", "report_paper": False,
               "shared_ground_weight": 0.25, "local_targets": 150,
               "layout": "groups", "shared_radius_max_m": 500, "shared_radius_step_m": 30, "shared_center_step_m": 50,
               "shared_hysteresis": 0.1, "phase_keeping": False, "phase_gain_1_s": 0.05, "phase_deadband_deg": 7},
    "transition": {"method": "tree", "speed_m_s": 24, "sample_period_s": 0.5, "on_circle_tolerance_m": 3,
                   "on_circle_tolerance_deg": 4,
                   "tree": {"branches": 5, "step_s": 2, "horizon": 4, "alpha": 3, "cost": "path_sum", "tolerance": 0.1,
                            "max_time_s": 100}},
    "assignment": {"hysteresis_s": 10, "min_overlap": 0.5, "phase_tolerance_deg": 8},
    "missions": {"flavour": "px4", "l1_period_s": 15, "l1_damping": 0.8, "acceptance_radius_m": 5,
                 "landing": {"position_m": [10, 20], "approach_m": [-500, 10], "approach_alt_m": 50}},
    "geofence": {"grow_m": 400, "alt_min_m": 20, "alt_max_m": 150, "margin_m": 10, "action": "refuse"},
    "separation": {"horizontal_m": 120, "vertical_m": 15, "layers": False, "climb_rate_m_s": 2.5, "sample_period_s": 0.5,
                   "live_horizon_s": 20, "altitude_tolerance_m": 0.5,
                   "share_layers": True, "share_circle": False, "share_layer_margin_m": 50},
    "clearance_m": 25,
    "clearance_lateral_m": 20,
    "wind_m_s": [2, -3],
    "threads": 3,
})
FULL["sitl"] = {"start": "ground", "rate_hz": 60, "nav_rate_hz": 20, "initial_mode": "AUTO", "gps_fix_delay_s": 2,
                "home_above_origin_m": 40, "mission_request_int": True, "loiter_radius_scaling": False, "seed": 5, "wind": {"speed_m_s": 3, "from_heading_deg": 90},
                "targets": {"evasion": "none", "evasion_trigger": "nadir", "hide_from": "nearest", "speed_max_m_s": 10, "update_hz": 5,
                            "hide_search_m": 100, "hide_candidates": 12, "hide_hold_s": 10},
                "gmti": {"rate_hz": 2, "sigma_m": 3, "sigma_v_m_s": 0.2, "pd": 0.8, "clutter_per_scan": 1,
                         "id_renew_prob": 0.01, "drop_after_misses": 2, "model": "legacy", "revisit_s": 4,
                         "standoff_m": 15000, "standoff_bearing_deg": 90, "platform_alt_m": 6000, "orbit": "circle",
                         "orbit_radius_m": 5000, "orbit_leg_m": 10000, "platform_speed_m_s": 150, "mdv_m_s": 2,
                         "sigma_range_m": 5, "sigma_azimuth_mrad": 2, "sigma_range_rate_m_s": 0.3,
                         "false_alarms_per_km2": 0.5, "false_alarm_speed_max_m_s": 15}}
FULL["link"] = {"sysid": 250, "heartbeat_timeout_s": 3, "position_timeout_s": 2.5, "signing_key": "ab" * 32, "require_signing": True}
FULL["tracks"] = {"timeout_s": 5, "gate_m": 20, "allow": ["127.0.0.1", "10.0.0.0/8"], "max_datagram_bytes": 1000,
                  "rate_limit_lines_s": 100,
                  "tracker": {"gate_probability": 0.99, "detection_probability": 0.8, "clutter_per_km2": 50, "confirm_m": 2,
                              "confirm_n": 4, "confirm_score": 5, "coast_s": 20, "coast_predict_s": 3, "process_noise_m2_s3": 2, "initial_speed_sigma_m_s": 8,
                              "maneuver_noise_m2_s3": 15, "stop_probability": 0.2, "stitch_noise_m2_s3": 10,
                              "range_rate": "gate", "feed_position_sigma_m": 4, "feed_velocity_sigma_m_s": 2}}
FULL["daemon"] = {"verify_uploads": False, "replan_track_change": 0.5, "replan_on_loss": False, "circle_tolerance_m": 10,
                  "upload_timeout_s": 2, "upload_retries": 3, "upload_attempts": 2, "take_over": False,
                  "mission_record": "state/missions.json", "radius_correction": False,
                  "point_cameras": False}
FULL["web"] = {"tile_url": "https://tiles.example/{z}/{x}/{y}.png"}

SECTIONS = [
    ("origin",), ("area",), ("airframe",), ("camera",), ("camera", "gimbal"), ("planner",), ("planner", "grouping"), ("planner", "loiter"),
    ("planner", "transition"), ("planner", "transition", "tree"), ("planner", "assignment"), ("planner", "missions"),
    ("planner", "missions", "landing"), ("planner", "separation"), ("sitl",), ("sitl", "wind"), ("sitl", "targets"),
    ("sitl", "gmti"), ("link",), ("tracks",), ("tracks", "tracker"), ("daemon",), ("web",),
]


def _write(tmp_path: Path, doc: dict, name: str = "full.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _node(doc: dict, path: tuple[str, ...]) -> dict:
    for part in path:
        doc = doc[part]
    return doc


@pytest.mark.parametrize("section", SECTIONS, ids=".".join)
def test_full_config_writes_every_key_the_schema_knows(tmp_path: Path, section: tuple[str, ...]) -> None:
    doc = copy.deepcopy(FULL)
    _node(doc, section)["zzzzzz"] = 1  # no close match: the message lists every known key
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, doc))
    [problem] = info.value.problems
    assert problem.path == ".".join((*section, "zzzzzz"))
    known = re.fullmatch(r"unknown key \(known keys: (.*)\)", problem.message)
    assert known, problem.message
    assert known[1].split(", ") == sorted(_node(FULL, section))


def _settings_of(cfg) -> list[object]:
    s, rt, p = cfg.scenario, cfg.runtime, cfg.scenario.planner
    return [s.origin, s.area, s.airframe, s.camera, s.camera.gimbal, p, p.grouping, p.loiter, p.transition, p.assignment, p.missions,
            p.landing, p.fence, rt.sitl, rt.sitl.targets, rt.sitl.gmti, rt.link, rt.tracks, rt.tracks.tracker, rt.daemon,
            rt.web]


def test_every_key_reaches_its_settings_field(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, FULL))
    left: list[str] = []
    for obj in _settings_of(cfg):
        for f in dataclasses.fields(obj):
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                continue  # required: there is no default to be left at
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            if getattr(obj, f.name) == default and f.name not in INTERNAL.get(type(obj).__name__, ()):
                left.append(f"{type(obj).__name__}.{f.name}")
    assert left == []
    # the keys named or measured otherwise than their fields
    s, rt, p = cfg.scenario, cfg.runtime, cfg.scenario.planner
    assert (s.area.x_min_m, s.area.x_max_m, s.area.y_min_m, s.area.y_max_m) == (0, 500, 0, 700)
    assert p.transition.on_circle_tolerance_rad == math.radians(4) and p.assignment.phase_tolerance_rad == math.radians(8)
    t = p.transition
    assert (t.tree_branches, t.tree_step_s, t.tree_horizon, t.tree_alpha, t.tree_cost, t.tree_tolerance, t.tree_max_time_s) == (
        5, 2, 4, 3, "path_sum", 0.1, 100)
    assert (p.flavour, p.missions.l1_period_s, p.landing.approach_alt_m, p.fence.action) == ("px4", 15, 50, "refuse")
    assert (rt.sitl.wind_speed_m_s, rt.sitl.wind_from_heading_deg, rt.sitl.nav_rate_hz) == (3, 90, 20)
    assert rt.tracks.allow == ("127.0.0.1", "10.0.0.0/8")  # a tuple: the settings stay frozen all the way down
    for obj in _settings_of(cfg):
        assert dataclasses.is_dataclass(obj) and type(obj).__dataclass_params__.frozen, type(obj)


def test_left_out_keys_take_the_settings_defaults(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, DOWNTOWN))
    p = cfg.scenario.planner
    for obj in (p.grouping, p.loiter, p.transition, p.assignment, p.missions, p.landing, cfg.runtime.tracks,
                cfg.runtime.daemon, cfg.runtime.sitl):
        assert obj == type(obj)()


def test_paper_preset_fills_only_what_is_left_out(tmp_path: Path) -> None:
    doc = copy.deepcopy(DOWNTOWN)
    doc["planner"].update({"preset": "paper", "loiter": {"layout": "auto"}, "transition": {"tree": {"branches": 5}}})
    p = load_config(_write(tmp_path, doc)).scenario.planner
    assert (p.grouping.refine, p.loiter.method, p.loiter.layout, p.transition.method, p.transition.tree_branches) == (
        False, "paper", "auto", "tree", 5)
    # the preset never makes a section that is missing or wrong look present
    del doc["camera"]
    doc["planner"]["grouping"] = 5
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, doc, "broken.yaml"))
    assert [(q.path, q.message) for q in info.value.problems] == [
        ("camera", "required key is missing"),
        ("planner.grouping", "must be a mapping of keys, got 5"),
    ]


def test_unknown_key_in_a_settings_section_has_its_line_and_suggestion(tmp_path: Path) -> None:
    doc = copy.deepcopy(FULL)
    doc["planner"]["transition"]["tree"]["brenches"] = doc["planner"]["transition"]["tree"].pop("branches")
    doc["daemon"]["upload_retries"] = -1
    path = _write(tmp_path, doc)
    lines = path.read_text().splitlines()
    with pytest.raises(ConfigError) as info:
        load_config(path)
    got = {q.path: (q.message, q.line) for q in info.value.problems}
    assert got == {
        "planner.transition.tree.brenches": ("unknown key (did you mean branches?)",
                                             next(i for i, row in enumerate(lines, 1) if "brenches" in row)),
        "daemon.upload_retries": ("-1 must be at least 0", next(i for i, row in enumerate(lines, 1) if "upload_retries" in row)),
    }


def _ring(xy: list[tuple[float, float]]) -> list[list[float]]:
    e, n = np.array(xy + xy[:1], dtype=float).T
    lat, lon, _ = enu_to_geodetic(e, n, np.zeros(len(e)), lat0_deg=55.8721, lon0_deg=-4.2882, alt0_m=0.0)
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


SQUARE = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]


@pytest.mark.parametrize(
    ("rings", "reason"),
    [
        ([SQUARE, [(200.0, 200.0), (220.0, 200.0), (220.0, 220.0)]], "Hole lies outside shell at ENU (200.0, 200.0) m"),
        ([[(0.0, 0.0), (100.0, 100.0), (100.0, 0.0), (0.0, 100.0)], [(40.0, 45.0), (60.0, 45.0), (60.0, 55.0), (40.0, 55.0)]],
         "Self-intersection at ENU (45.0, 55.0) m"),
    ],
    ids=["hole outside the shell", "crossed shell round a hole"],
)
def test_geojson_polygon_with_an_invalid_hole_is_refused(tmp_path: Path, rings: list, reason: str) -> None:
    # cutting such a polygon into hole-free pieces would quietly fill the hole or mend the shell
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height": 10}, "geometry": {"type": "Polygon", "coordinates": [_ring(r) for r in rings]}},
    ]}
    (tmp_path / "c.geojson").write_text(json.dumps(fc))
    doc = copy.deepcopy(DOWNTOWN)
    doc["city"] = {"geojson": "c.geojson"}
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, doc))
    [problem] = info.value.problems
    assert problem.path == "city.geojson"
    assert problem.message == f"{tmp_path / 'c.geojson'}: features[0]: not a valid polygon with holes ({reason})"


def test_geojson_holes_that_touch_or_bend_are_kept(tmp_path: Path) -> None:
    from shapely.geometry import Point, Polygon
    from shapely.ops import unary_union

    u_hole = [(10.0, 10.0), (90.0, 10.0), (90.0, 90.0), (70.0, 90.0), (70.0, 30.0), (30.0, 30.0), (30.0, 90.0), (10.0, 90.0)]
    touching = [(0.0, 50.0), (5.0, 40.0), (5.0, 60.0)]  # meets the shell at one point: a valid polygon
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height": 10}, "geometry": {"type": "Polygon", "coordinates": [_ring(SQUARE), _ring(u_hole)]}},
        {"type": "Feature", "properties": {"height": 10},
         "geometry": {"type": "Polygon", "coordinates": [_ring([(x + 200, y) for x, y in SQUARE]),
                                                         _ring([(x + 200, y) for x, y in touching])]}},
    ]}
    (tmp_path / "c.geojson").write_text(json.dumps(fc))
    doc = copy.deepcopy(DOWNTOWN)
    doc["city"] = {"geojson": "c.geojson"}
    s = load_config(_write(tmp_path, doc)).scenario
    for i, ground, inside, hole_area in ((0, (20.0, 60.0), (50.0, 60.0), 80 * 80 - 40 * 60), (1, (202.0, 50.0), (250.0, 50.0), 50)):
        parts = [b for b in s.buildings if b.name.startswith(f"geojson features[{i}]")]
        union = unary_union([Polygon(b.footprint_m) for b in parts])
        assert union.area == pytest.approx(100 * 100 - hole_area, rel=1e-4)
        assert not union.contains(Point(*ground)) and union.contains(Point(*inside))
