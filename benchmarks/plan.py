"""The whole `plan` pipeline on maps like configs/paper.yaml (200 targets, 3 vehicles).

    python benchmarks/plan.py [--maps 20]

Each map re-seeds the random city and the targets of configs/paper.yaml. The
line-of-sight engine is built once per map (as the daemon does, once per
scenario) and reported separately; the pipeline is then timed per stage.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

from gcs_planner.blas import single_blas_thread
from gcs_planner.config.loader import scenario_from_mapping
from gcs_planner.planning.pipeline import PlanningContext, build_plan

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3, help="timed plans per map")
    args = parser.parse_args()
    single_blas_thread()  # as gcs-planner runs
    base = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    stages: dict[str, list[float]] = {}
    los_ms: list[float] = []
    for m in range(args.maps):
        doc = dict(base)
        doc["city"] = dict(base["city"], random=dict(base["city"]["random"], seed=1000 + m))
        doc["targets_random"] = dict(base["targets_random"], seed=2000 + m)
        s = scenario_from_mapping(doc, source=f"map {m}")
        t0 = time.perf_counter()
        ctx = PlanningContext.from_scenario(s)
        los_ms.append(1e3 * (time.perf_counter() - t0))
        build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(m), clock=time.perf_counter, context=ctx)  # warm
        for r in range(args.repeats):
            plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(m * 10 + r), clock=time.perf_counter, context=ctx)
            for k, v in plan.timing_ms.items():
                stages.setdefault(k, []).append(v)
    console = Console()
    console.print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}")
    table = Table(title=f"plan pipeline, {args.maps} maps x {args.repeats} plans (200 targets, 3 vehicles, 40 buildings)")
    for col in ("stage", "median ms", "p90 ms", "max ms"):
        table.add_column(col, justify="right" if col != "stage" else "left")
    for k, v in stages.items():
        table.add_row(k, f"{statistics.median(v):.1f}", f"{np.percentile(v, 90):.1f}", f"{max(v):.1f}")
    table.add_row("(line-of-sight engine, once per scenario)", f"{statistics.median(los_ms):.1f}", f"{np.percentile(los_ms, 90):.1f}", f"{max(los_ms):.1f}")
    console.print(table)
    console.print(f"target: median total <= 150 ms; measured {statistics.median(stages['total']):.1f} ms")


if __name__ == "__main__":
    main()
