"""README's Figure 8 drawn from two real Monte Carlo runs on the same maps (benchmarks/figure8.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner.app.cli", "montecarlo", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_figure8_draws_the_defaults_beside_paper_mode_and_refuses_other_maps(tmp_path: Path) -> None:
    doc = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    doc["planner"]["preset"] = "paper"
    doc["planner"]["grouping"] = {}
    paper_cfg = tmp_path / "paper-mode.yaml"
    paper_cfg.write_text(yaml.safe_dump(doc, sort_keys=False))
    common = ["--maps", "1", "--minutes", "0.2", "--workers", "1", "--quiet", "--snapshots", "0"]
    for args in (["--seed", "3", "--out", str(tmp_path / "ours")],
                 [str(paper_cfg), "--guidance", "tree", "--seed", "3", "--out", str(tmp_path / "paper")]):
        r = _run([*args, *common])
        assert r.returncode == 0, r.stderr
    # another run's summary: the same document with another seed (the maps are drawn from it)
    other = json.loads((tmp_path / "ours" / "summary.json").read_text())
    other["config"]["montecarlo"]["seed"] = 4
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "summary.json").write_text(json.dumps(other))
    out = tmp_path / "fig" / "figure8.png"
    r = subprocess.run([sys.executable, "benchmarks/figure8.py", str(tmp_path / "ours"), str(tmp_path / "paper"), str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert "defaults" in r.stdout and "paper mode" in r.stdout
    r = subprocess.run([sys.executable, "benchmarks/figure8.py", str(tmp_path / "ours"), str(tmp_path / "other"), str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "not on the same maps" in r.stderr
