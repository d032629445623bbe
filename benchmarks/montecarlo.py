"""Monte Carlo benchmark: paper mode against the defaults over cities and cameras, and the speed.

    python benchmarks/montecarlo.py [--maps 10] [--minutes 10] [--workers 2]
                                    [--buildings 40 70 100] [--fov 60 90 120]

Paper mode: ``planner.preset: paper`` (plain grouping, the paper's circle
method, tree transitions, centroid pointing) flown with guidance ``tree``.
Defaults: refined grouping, optimised circles, the fleet layout (a shared
circle when it sees more), Dubins transitions, joint
max-coverage pointing (``camera.boresight: max_coverage``), flown with guidance
``mission``.  Both on the same maps, targets and seeds.  Prints one table row
per (buildings, fov) cell and the time per stage.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path


import numpy as np

from gcs_planner.config.loader import load_scenario
from gcs_planner.sim.metrics import summarise
from gcs_planner.sim.montecarlo import STAGES
from gcs_planner.sim.plots import plot_figure8
from gcs_planner.sim.runner import run_maps
from gcs_planner.sim.settings import MonteCarloSettings, RandomCitySpec

ROOT = Path(__file__).resolve().parents[1]


def _scenarios(fov: float):
    text = (ROOT / "configs" / "paper.yaml").read_text()
    text = text.replace("camera: {fov_deg: 120, range_max_m: 800}", f"camera: {{fov_deg: {fov:g}, range_max_m: 800}}")
    default = text.replace(f"camera: {{fov_deg: {fov:g}, range_max_m: 800}}", f"camera: {{fov_deg: {fov:g}, range_max_m: 800, boresight: max_coverage}}")
    paper = text.replace("planner:\n", "planner:\n  preset: paper\n").replace("grouping: {refine: true}", "grouping: {}")
    out = []
    for body in (paper, default):
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
            f.write(body)
        out.append(load_scenario(f.name))
        Path(f.name).unlink()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", type=int, default=10)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--buildings", type=int, nargs="+", default=[40, 70, 100])
    ap.add_argument("--fov", type=float, nargs="+", default=[60, 90, 120])
    ap.add_argument("--plots", type=Path, default=None, help="write figure8-<mode>-<buildings>-<fov>.png here")
    args = ap.parse_args()
    print(f"{args.maps} maps x {args.minutes:g} min per cell, seed {args.seed}, {args.workers} workers")
    print("| buildings | built-up | fov | paper mode (tree) mean | 3-sigma | defaults (mission) mean | 3-sigma | gain | wall s (paper / defaults) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    stage_tot = {s: 0.0 for s in STAGES}
    shapes: list[str] = []
    n_maps = 0
    for count in args.buildings:
        for fov in args.fov:
            paper, default = _scenarios(fov)
            base = MonteCarloSettings(maps=args.maps, minutes=args.minutes, seed=args.seed, city=RandomCitySpec(count=count), snapshots=0)
            row = []
            for scen, guidance in ((paper, "tree"), (default, "mission")):
                t0 = time.perf_counter()
                res = run_maps(scen, replace(base, guidance=guidance), workers=args.workers)
                wall = time.perf_counter() - t0
                s = summarise(res[0].t_s, np.stack([r.fraction for r in res]))
                for r in res:
                    for k, v in r.timing_s.items():
                        stage_tot[k] += v
                n_maps += len(res)
                row.append((s, wall, float(np.mean([r.built_fraction for r in res]))))
                early = float(np.nanmean(s.per_second_mean[s.t_s < 30])) if len(s.t_s) else float("nan")
                later = float(np.nanmean(s.per_second_mean[s.t_s >= 60])) if (s.t_s >= 60).any() else float("nan")
                shapes.append(f"{count} bldg, fov {fov:g}, {guidance}: first 30 s {100 * early:.1f}%, after 1 min {100 * later:.1f}%")
                if args.plots is not None:
                    args.plots.mkdir(parents=True, exist_ok=True)
                    mode = "paper" if scen is paper else "defaults"
                    plot_figure8(s, args.plots / f"figure8-{mode}-{count}-{fov:g}.png",
                                 title=f"{mode} ({guidance}), {count} buildings, fov {fov:g}, {len(res)} maps")
            (sp, wp, built), (sd, wd, _) = row
            print(f"| {count} | {100 * built:.1f}% | {fov:g} | {100 * sp.mean:.1f}% | {100 * sp.lower_3sigma:.1f}% | "
                  f"{100 * sd.mean:.1f}% | {100 * sd.lower_3sigma:.1f}% | {100 * (sd.mean - sp.mean):+.1f} | {wp:.0f} / {wd:.0f} |", flush=True)
    print("\ncurve shape (mean over maps):")
    for line in shapes:
        print("  " + line)
    total = sum(stage_tot.values())
    print(f"\ntime per stage (cpu-side wall, summed over {n_maps} maps; per map of {args.minutes:g} min):")
    for k, v in stage_tot.items():
        print(f"  {k:9s} {v / max(n_maps, 1):6.2f} s  ({100 * v / max(total, 1e-9):4.1f}%)")


if __name__ == "__main__":
    main()
