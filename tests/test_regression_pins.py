"""Seeded regressions pinned to files committed before a refactoring (issue 13).

A change of structure must not change what the planner plans or what the Monte
Carlo measures: ``gcs-planner plan configs/paper.yaml --json`` must give the
committed document (all but its timings), and a small seeded Monte Carlo the
committed figures to the last bit.  A deliberate change of behaviour updates
these files in the same commit, with ``python tests/test_regression_pins.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper.yaml"
PLAN_PIN = ROOT / "tests" / "data" / "plan-paper.json"
MC_PIN = ROOT / "tests" / "data" / "montecarlo-pin.json"
MC_ARGS = ["--maps", "2", "--minutes", "1", "--seed", "11", "--workers", "1", "--quiet", "--snapshots", "0"]
MC_KEYS = ("mean", "std", "lower_3sigma", "per_map_mean", "built_fraction", "targets_inside", "plans", "plan_failures")


def _plan_document() -> dict:
    from gcs_planner.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(["plan", str(CONFIG), "--json", "-"]) == 0
    doc = json.loads(out.getvalue())
    doc.pop("timing_ms")
    return doc


def _montecarlo_figures(out_dir: Path) -> dict:
    from gcs_planner.sim.cli import add_montecarlo_parser, run_montecarlo

    parser = argparse.ArgumentParser()
    add_montecarlo_parser(parser.add_subparsers(dest="command"))
    assert run_montecarlo(parser.parse_args(["montecarlo", str(CONFIG), *MC_ARGS, "--out", str(out_dir)])) == 0
    doc = json.loads((out_dir / "summary.json").read_text())
    figures = {k: doc[k] for k in MC_KEYS}
    figures["per_second_mean"] = doc["per_second"]["mean"]
    return figures


def test_plan_of_the_paper_config_is_the_pinned_document() -> None:
    assert _plan_document() == json.loads(PLAN_PIN.read_text())


@pytest.mark.slow
def test_seeded_monte_carlo_gives_the_pinned_figures_bit_for_bit(tmp_path) -> None:
    assert _montecarlo_figures(tmp_path) == json.loads(MC_PIN.read_text())


if __name__ == "__main__":  # rewrite the pins after a deliberate change of behaviour
    import tempfile

    PLAN_PIN.write_text(json.dumps(_plan_document(), indent=1, sort_keys=True) + "\n")
    with tempfile.TemporaryDirectory() as d:
        MC_PIN.write_text(json.dumps(_montecarlo_figures(Path(d)), indent=1, sort_keys=True) + "\n")
    print(f"wrote {PLAN_PIN} and {MC_PIN}", file=sys.stderr)
