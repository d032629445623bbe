"""README's Figure 8: the defaults' curves with paper mode's beside them, from two Monte Carlo runs on the same maps.

    gcs-planner montecarlo --maps 100 --minutes 10 --seed S --out runs/defaults
    gcs-planner montecarlo paper-mode.yaml --guidance tree --maps 100 --minutes 10 --seed S --out runs/paper
    python benchmarks/figure8.py runs/defaults runs/paper docs/figure8.png

``paper-mode.yaml``: configs/paper.yaml with ``planner.preset: paper`` and ``grouping: {}``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gcs_planner.sim.metrics import Summary
from gcs_planner.sim.plots import plot_figure8


def _summary(run: Path) -> tuple[Summary, dict]:
    doc = json.loads((run / "summary.json").read_text())
    ps = doc["per_second"]
    arr = {k: np.array([np.nan if v is None else v for v in ps[k]], dtype=float) for k in ("t_s", "mean", "std", "lower_3sigma")}
    return Summary(mean=doc["mean"], std=doc["std"], lower_3sigma=doc["lower_3sigma"], t_s=arr["t_s"],
                   per_second_mean=arr["mean"], per_second_std=arr["std"], per_second_lower_3sigma=arr["lower_3sigma"],
                   per_map_mean=np.array(doc["per_map_mean"], dtype=float)), doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("defaults", type=Path, help="the defaults' run directory (summary.json)")
    ap.add_argument("paper", type=Path, help="paper mode's run directory, the same maps")
    ap.add_argument("out", type=Path, help="the PNG to write")
    args = ap.parse_args()
    ours, doc = _summary(args.defaults)
    paper, pdoc = _summary(args.paper)
    if (doc["config"]["montecarlo"]["seed"], doc["config"]["montecarlo"]["maps"]) != (
            pdoc["config"]["montecarlo"]["seed"], pdoc["config"]["montecarlo"]["maps"]):
        raise SystemExit("figure8.py: the two runs are not on the same maps (seed and map count differ)")
    mc, gmti = doc["config"]["montecarlo"], doc["config"]["sitl_gmti"]
    evasion = "no evasion" if doc["config"]["sitl_targets"]["evasion"] == "none" else f"targets fleeing the {mc['evasion_trigger']} view"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot_figure8(ours, args.out, reference=paper, reference_label="paper mode",
                 title=f"defaults against paper mode: {len(ours.per_map_mean)} maps x {mc['minutes']:g} min, seed {mc['seed']}\n"
                 f"{evasion}, {gmti['model']} GMTI sensor and the tracker")
    print(f"wrote {args.out}: defaults {100 * ours.mean:.1f}% / {100 * ours.lower_3sigma:.1f}%, "
          f"paper mode {100 * paper.mean:.1f}% / {100 * paper.lower_3sigma:.1f}%")


if __name__ == "__main__":
    main()
