"""Monte Carlo benchmark: paper mode against the defaults over cities, cameras, evasion and sensors, and the speed.

    python benchmarks/montecarlo.py [--maps 10] [--minutes 10] [--workers 2] [--seed 1]
                                    [--buildings 40 70 100] [--fov 60 90 120]
                                    [--evasion camera] [--sensor radar] [--config configs/paper.yaml]

``--evasion none nadir camera --sensor legacy radar --buildings 40 --fov 120``
gives README's table of what each assumption is worth (issue 16).

Paper mode: ``planner.preset: paper`` (plain grouping, the paper's circle
method, tree transitions, centroid pointing) flown with guidance ``tree``.
Defaults: refined grouping, optimised circles, the fleet layout (a shared
circle when it sees more), Dubins transitions, joint
max-coverage pointing (``camera.boresight: max_coverage``), flown with guidance
``mission``.  Both on the same maps, targets and seeds, with the config's ``sitl:`` and
``tracks:`` sections (the evasion trigger and the sensor replaced per cell as
``gcs-planner montecarlo --evasion-trigger --sensor`` do).  Prints one table
row per (buildings, fov, evasion, sensor) cell and the time per stage.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


import numpy as np

from gcs_planner.config.loader import load_config
from gcs_planner.sim.cli import montecarlo_settings
from gcs_planner.sim.metrics import summarise
from gcs_planner.sim.montecarlo import STAGES
from gcs_planner.sim.plots import plot_figure8
from gcs_planner.sim.runner import run_maps

ROOT = Path(__file__).resolve().parents[1]


def _configs(fov: float, config: Path):
    """Paper mode's and the defaults' configs (scenario and runtime), with a ``fov`` degree camera."""
    text = config.read_text()
    text = text.replace("camera: {fov_deg: 120, range_max_m: 800}", f"camera: {{fov_deg: {fov:g}, range_max_m: 800}}")
    default = text.replace(f"camera: {{fov_deg: {fov:g}, range_max_m: 800}}", f"camera: {{fov_deg: {fov:g}, range_max_m: 800, boresight: max_coverage}}")
    paper = text.replace("planner:\n", "planner:\n  preset: paper\n").replace("grouping: {refine: true}", "grouping: {}")
    out = []
    for body in (paper, default):
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
            f.write(body)
        out.append(load_config(f.name, require_vehicles=True))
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
    ap.add_argument("--evasion", choices=("none", "nadir", "camera"), nargs="+", default=[None],
                    help="evasion triggers (default: the config's)")
    ap.add_argument("--sensor", choices=("legacy", "radar"), nargs="+", default=[None], help="GMTI sensors (default: the config's)")
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "paper.yaml")
    ap.add_argument("--plots", type=Path, default=None, help="write figure8-<mode>-<buildings>-<fov>.png here")
    args = ap.parse_args()
    print(f"{args.maps} maps x {args.minutes:g} min per cell, seed {args.seed}, {args.workers} workers")
    print("| buildings | built-up | fov | evasion | sensor | paper mode (tree) mean | 3-sigma | defaults (mission) mean | 3-sigma | gain "
          "| wall s (paper / defaults) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    stage_tot = {s: 0.0 for s in STAGES}
    shapes: list[str] = []
    n_maps = 0
    cells = [(c, f, e, n) for c in args.buildings for f in args.fov for e in args.evasion for n in args.sensor]
    for count, fov, evasion, sensor in cells:
        configs = _configs(fov, args.config)
        row = []
        for config, guidance in zip(configs, ("tree", "mission")):
            scen = config.scenario
            ns = argparse.Namespace(maps=args.maps, minutes=args.minutes, seed=args.seed, guidance=guidance, buildings=count,
                                    evasion_trigger=evasion, sensor=sensor, snapshots=0)
            base = montecarlo_settings(ns, scen, config.runtime)
            t0 = time.perf_counter()
            res = run_maps(scen, base, workers=args.workers)
            wall = time.perf_counter() - t0
            s = summarise(res[0].t_s, np.stack([r.fraction for r in res]))
            for r in res:
                for k, v in r.timing_s.items():
                    stage_tot[k] += v
            n_maps += len(res)
            row.append((s, wall, float(np.mean([r.built_fraction for r in res]))))
            early = float(np.nanmean(s.per_second_mean[s.t_s < 30])) if len(s.t_s) else float("nan")
            later = float(np.nanmean(s.per_second_mean[s.t_s >= 60])) if (s.t_s >= 60).any() else float("nan")
            shapes.append(f"{count} bldg, fov {fov:g}, {evasion or 'config'} evasion, {sensor or 'config'} sensor, {guidance}: first 30 s {100 * early:.1f}%, after 1 min {100 * later:.1f}%")
            if args.plots is not None:
                args.plots.mkdir(parents=True, exist_ok=True)
                mode = "paper" if guidance == "tree" else "defaults"
                plot_figure8(s, args.plots / f"figure8-{mode}-{count}-{fov:g}-{evasion or 'config'}-{sensor or 'config'}.png",
                             title=f"{mode} ({guidance}), {count} buildings, fov {fov:g}, evasion {evasion or 'config'}, "
                             f"sensor {sensor or 'config'}, {len(res)} maps")
        (sp, wp, built), (sd, wd, _) = row
        print(f"| {count} | {100 * built:.1f}% | {fov:g} | {evasion or 'config'} | {sensor or 'config'} | {100 * sp.mean:.1f}% | {100 * sp.lower_3sigma:.1f}% | "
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
