"""``gcs-planner montecarlo --sweep`` and ``--aircraft`` / ``--targets`` (issue 17): argument errors, the documents,
a sweep on a Dask LocalCluster equal to plain runs on the same maps, and bigger fleets."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.cli_args import OneLineParser
from gcs_planner.config.loader import load_config, load_scenario, paper_mode_mapping
from gcs_planner.sim.cli import add_montecarlo_parser, run_montecarlo
from gcs_planner.sim.export import load_map, map_paths
from gcs_planner.sim.fleet import spread_fleet
from gcs_planner.sim.plots import plot_sweep
from gcs_planner.sim.sweep import sweep_markdown

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper.yaml"
MINUTES = "0.25"


def _parser() -> OneLineParser:
    parser = OneLineParser(prog="gcs-planner")
    add_montecarlo_parser(parser.add_subparsers(dest="command"))
    return parser


def _args(*argv: str):
    return _parser().parse_args(["montecarlo", str(CONFIG), *argv])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sweep", "fov=abc"], "argument --sweep: fov=abc: must be a number, got 'abc'"),
        (["--sweep", "fov=60,200"], "argument --sweep: fov=200: must be a number in (0, 180], got 200"),
        (["--sweep", "fov=0"], "argument --sweep: fov=0: must be a number in (0, 180], got 0"),
        (["--sweep", "colour=red"], "argument --sweep: unknown key 'colour' in 'colour=red' (keys: buildings, fov, evasion"),
        (["--sweep", "fov=60", "--sweep", "fov=90"], "argument --sweep: key 'fov' swept twice"),
        (["--sweep", "fov"], "argument --sweep: expected KEY=V1,V2,..., got 'fov'"),
        (["--sweep", "fov=60,,90"], "argument --sweep: fov: empty value in 'fov=60,,90'"),
        (["--sweep", "buildings=40,40"], "argument --sweep: buildings: 40 given twice"),
        (["--sweep", "buildings=4.5"], "argument --sweep: buildings=4.5: must be a whole number, got '4.5'"),
        (["--sweep", "evasion=hide"], "argument --sweep: evasion=hide: must be one of none, nadir, camera, got 'hide'"),
        (["--sweep", "aircraft=0"], "argument --sweep: aircraft=0: must be a whole number in 1..254, got 0"),
        (["--aircraft", "0"], "argument --aircraft: must be a whole number in 1..254, got 0"),
        (["--targets", "-3"], "argument --targets: must be a whole number >= 1, got -3"),
    ],
)
def test_bad_sweep_arguments_are_one_clear_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        _args(*argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sweep", "fov=60,90", "--fov", "90"], "--sweep fov and --fov both given"),
        (["--sweep", "evasion=none,camera", "--evasion-trigger", "nadir"], "--sweep evasion and --evasion-trigger both given"),
        (["--sweep", "fov=60,90", "--guidance", "tree"], "leave out --guidance"),
    ],
)
def test_a_swept_key_set_as_well_is_refused(argv, message, capsys, tmp_path):
    assert run_montecarlo(_args(*argv, "--maps", "1", "--minutes", "0.1", "--out", str(tmp_path), "--quiet")) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "sweep.json").exists()


def _record(values: dict, mode: str, mean: float, lower: float) -> dict:
    return {"values": values, "mode": mode, "mean": mean, "lower_3sigma": lower, "built_fraction": 0.125}


def test_markdown_and_png_of_three_keys(tmp_path):
    sweeps = [("buildings", [40, 70]), ("fov", [60.0, 120.0]), ("evasion", ["none", "camera"])]
    cells = []
    for k, combo in enumerate(itertools.product(*(v for _, v in sweeps))):
        values = dict(zip([s[0] for s in sweeps], combo, strict=True))
        cells += [_record(values, "paper", 0.5 + 0.01 * k, 0.2), _record(values, "defaults", 0.6 + 0.02 * k, -0.0001)]
    doc = {"keys": [s[0] for s in sweeps], "values": dict(sweeps), "maps": 20, "minutes": 10.0, "seed": 1, "config": "c.yaml",
           "cells": cells}
    md = sweep_markdown(doc).splitlines()
    rows = [line for line in md if line.startswith("| ") and "---" not in line]
    assert rows[0].startswith("| buildings | fov | evasion | built up | paper mode (tree) mean | 3-sigma |")
    assert len(rows) == 1 + 8
    assert rows[1] == "| 40 | 60 | none | 12.5% | 50.0% | 20.0% | 60.0% | 0.0% | +10.0 |"
    assert rows[8] == "| 70 | 120 | camera | 12.5% | 57.0% | 20.0% | 74.0% | 0.0% | +17.0 |"
    plot_sweep(doc, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 20_000


def test_spread_fleet_lines_up_n_aircraft_like_the_config():
    s = load_scenario(CONFIG)
    ten = spread_fleet(s, 10)
    assert [v.id for v in ten.vehicles] == list(range(1, 11)) == [v.sysid for v in ten.vehicles]
    xy = np.array([v.position_m for v in ten.vehicles])
    np.testing.assert_allclose(xy[:, 0], 0.0)
    np.testing.assert_allclose(np.diff(xy[:, 1]), 20.0)  # the config's spacing, centred where its three are
    assert xy[:, 1].mean() == pytest.approx(200.0)
    assert ten.planner.groups == 10  # one group per aircraft, as the config has
    assert spread_fleet(s, 3).vehicles[1].position_m == s.vehicles[1].position_m
    assert spread_fleet(replace(s, planner=replace(s.planner, groups=2)), 6).planner.groups == 2  # its own count kept
    one = spread_fleet(replace(s, vehicles=s.vehicles[:1]), 2)  # heading east: the line runs north-south
    np.testing.assert_allclose(np.subtract(*[v.position_m for v in one.vehicles]), (0.0, -20.0), atol=1e-9)


@pytest.mark.slow
def test_five_aircraft_and_500_targets(tmp_path):
    out = tmp_path / "mc"
    assert run_montecarlo(_args("--aircraft", "5", "--targets", "500", "--maps", "1", "--minutes", "0.25", "--workers", "1",
                                "--out", str(out), "--quiet", "--snapshots", "0")) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["config"]["vehicles"] == 5 and doc["config"]["planner"]["groups"] == 5
    assert doc["targets_population"] == [round(500 / 0.64)]
    assert 400 < doc["targets_inside"]["mean"] < 600
    assert doc["plans"] >= 1 and doc["plan_failures"] == 0
    arrays, _ = load_map(*map_paths(out, 0)[:2])
    assert arrays["uav_xyz_m"].shape[1] == 5
    assert doc["separation_losses"]["total"] == 0


@pytest.fixture(scope="module")
def dask_sweep(tmp_path_factory):
    distributed = pytest.importorskip("distributed")  # the dask extra (CI installs it)
    out = tmp_path_factory.mktemp("sweep")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        args = _args("--sweep", "buildings=40", "--sweep", "fov=60,120", "--maps", "2", "--minutes", MINUTES, "--seed", "4",
                     "--scheduler", cluster.scheduler_address, "--out", str(out), "--quiet")
        assert run_montecarlo(args) == 0
    return out


@pytest.mark.slow
def test_sweep_on_a_dask_local_cluster_writes_its_documents(dask_sweep):
    doc = json.loads((dask_sweep / "sweep.json").read_text())
    assert doc["keys"] == ["buildings", "fov"] and doc["values"] == {"buildings": [40], "fov": [60.0, 120.0]}
    assert (doc["maps"], doc["minutes"], doc["seed"]) == (2, float(MINUTES), 4)
    cells = doc["cells"]
    assert [(c["values"]["fov"], c["mode"]) for c in cells] == [(60.0, "paper"), (60.0, "defaults"), (120.0, "paper"),
                                                              (120.0, "defaults")]
    for c in cells:
        assert {"values", "mode", "maps", "minutes", "seed", "mean", "lower_3sigma", "per_map_mean"} <= set(c)
        assert c["guidance"] == {"paper": "tree", "defaults": "mission"}[c["mode"]]
        assert c["maps"] == 2 and len(c["per_map_mean"]) == 2 and c["map_indices"] == [0, 1] and c["seed"] == 4
        assert c["lower_3sigma"] < c["mean"] and 0 < c["mean"] < 1
        assert c["mean"] == pytest.approx(np.mean(c["per_map_mean"]), abs=0.02)  # NaN-free maps of equal length
        assert c["fov_deg"] == c["values"]["fov"] and c["buildings"] == 40 and c["aircraft"] == 3
    # the same maps in both modes and every cell: the same cities
    assert len({c["built_fraction"] for c in cells}) == 1
    assert cells[0]["per_map_mean"] != cells[1]["per_map_mean"]  # yet two modes
    md = (dask_sweep / "sweep.md").read_text()
    assert md.count("\n| 40 | ") == 2 and "| buildings | fov | built up | paper mode (tree) mean |" in md
    assert (dask_sweep / "sweep.png").stat().st_size > 20_000


@pytest.mark.slow
def test_a_sweep_cell_equals_plain_runs_on_the_same_maps(dask_sweep, tmp_path):
    """A seeded regression: the fov 60 cell, both modes, against ``gcs-planner montecarlo`` run on its own (paper mode
    from README's recipe: the config with ``planner.preset: paper`` and ``grouping: {}``)."""
    cells = json.loads((dask_sweep / "sweep.json").read_text())["cells"]
    text = CONFIG.read_text()
    paper = tmp_path / "paper-mode.yaml"
    paper.write_text(text.replace("planner:\n", "planner:\n  preset: paper\n").replace("grouping: {refine: true}", "grouping: {}"))
    assert load_config(paper).scenario.planner.loiter.method == "paper"
    for mode, config, extra in (("defaults", CONFIG, []), ("paper", paper, ["--guidance", "tree"])):
        out = tmp_path / mode
        args = _parser().parse_args(["montecarlo", str(config), *extra, "--fov", "60", "--buildings", "40", "--maps", "2",
                                     "--minutes", MINUTES, "--seed", "4", "--workers", "1", "--out", str(out), "--quiet",
                                     "--snapshots", "0"])
        assert run_montecarlo(args) == 0
        plain = json.loads((out / "summary.json").read_text())
        [cell] = [c for c in cells if c["mode"] == mode and c["values"]["fov"] == 60.0]
        assert cell["per_map_mean"] == plain["per_map_mean"]
        assert (cell["mean"], cell["lower_3sigma"]) == (plain["mean"], plain["lower_3sigma"])


@pytest.mark.slow
def test_sweep_of_the_fleet_size_with_targets_set(tmp_path, capsys):
    out = tmp_path / "fleet"
    assert run_montecarlo(_args("--sweep", "aircraft=2,4", "--targets", "100", "--maps", "1", "--minutes", "0.1",
                                "--workers", "1", "--out", str(out), "--quiet")) == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert [(c["values"]["aircraft"], c["aircraft"], c["groups"]) for c in doc["cells"]] == [(2, 2, 2)] * 2 + [(4, 4, 4)] * 2
    assert all(50 < c["targets_inside"] < 150 for c in doc["cells"])
    printed = capsys.readouterr().out
    assert "| aircraft | built up |" in printed and "| 4 | " in printed  # the table, printed at the end
    assert (out / "sweep.png").stat().st_size > 10_000


def test_paper_mode_is_readmes_recipe_and_drops_every_preset_key_written(tmp_path):
    recipe = tmp_path / "paper-mode.yaml"
    recipe.write_text(CONFIG.read_text().replace("planner:\n", "planner:\n  preset: paper\n")
                      .replace("grouping: {refine: true}", "grouping: {}"))
    ours, readme = load_config(CONFIG, paper_mode=True).scenario, load_config(recipe).scenario
    assert ours.planner == readme.planner and ours.camera == readme.camera
    assert (ours.planner.grouping.refine, ours.planner.loiter.method, ours.camera.boresight) == (False, "paper", "centroid")
    doc = {"camera": {"fov_deg": 90, "boresight": "max_coverage"},
           "planner": {"groups": 3, "loiter": {"method": "optimised", "layout": "shared", "radius_min_m": 250}}}
    out = paper_mode_mapping(doc)
    assert out == {"camera": {"fov_deg": 90}, "planner": {"groups": 3, "preset": "paper", "loiter": {"radius_min_m": 250}}}
    assert doc["planner"]["loiter"]["method"] == "optimised" and doc["camera"]["boresight"] == "max_coverage"  # untouched
