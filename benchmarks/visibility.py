"""Benchmark of issue 3: line-of-sight throughput and loiter-circle quality.

Run ``python benchmarks/visibility.py`` (``--help`` for options).

1. Line-of-sight throughput on a 100-building random city: segments from UAVs
   at the flight altitude to targets on free ground (the planner's workload),
   for every backend available, on the same segments.
2. Loiter circles on seeded random cities like the paper's section 4 (60-100
   buildings 10-60 m across and 5-50 m high in 500 x 700 m, 8 m streets, 195
   targets on free ground in 3 modularity groups): V of the chosen centre, of
   the centroid circle and of the paper's method, against the best V of an
   exhaustive grid search over the flight area (same objective, same
   line-of-sight engine), and the wall time of all 3 circles.

The exhaustive reference is costly (about 40 000 centres per group at 5 m);
``--reference-cache FILE`` keeps it in a JSON file between runs of the same maps.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from gcs_planner.model import Airframe, Area, Camera
from gcs_planner.planning.city import random_buildings, sample_free_ground
from gcs_planner.planning.grouping import group_targets
from gcs_planner.planning.loiter import LoiterSettings, circle_points, circle_visibility, plan_circles
from gcs_planner.planning.visibility import LineOfSight, embree_available

AREA = Area(x_min_m=0.0, x_max_m=500.0, y_min_m=0.0, y_max_m=700.0)
AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)
CAMERA = Camera(fov_deg=120.0, range_max_m=800.0)
TARGETS = 195
GROUPS = 3


def make_map(seed: int) -> tuple[tuple, np.ndarray, object]:
    """The seeded city, targets and grouping of map ``seed``."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(60, 101))
    buildings = random_buildings(AREA, count=count, height_m=(5.0, 50.0), size_m=(10.0, 60.0), street_m=8.0, rng=rng)
    positions = sample_free_ground(buildings, AREA, TARGETS, rng=rng)
    grouping = group_targets(positions, GROUPS, rng=rng)
    return buildings, positions, grouping


def _rate(fn, n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def bench_los(console: Console, segments: int, repeats: int) -> None:
    rng = np.random.default_rng(2010)
    buildings = random_buildings(AREA, count=100, height_m=(5.0, 50.0), size_m=(10.0, 40.0), street_m=8.0, rng=rng)
    targets = np.column_stack([sample_free_ground(buildings, AREA, segments, rng=rng), np.zeros(segments)])
    centers = rng.uniform([AREA.x_min_m, AREA.y_min_m], [AREA.x_max_m, AREA.y_max_m], (segments // 72 + 1, 2))
    uavs = circle_points(centers, AIRFRAME.turn_radius_min_m, AIRFRAME.altitude_m, 72).reshape(-1, 3)[:segments]
    table = Table(title=f"Line of sight, 100-building city, UAV at {AIRFRAME.altitude_m:g} m to ground targets")
    for col in ("backend", "query", "segments", "rate (M segments/s)", "blocked", "agrees with numpy"):
        table.add_column(col, justify="right")
    backends = ["embree"] if embree_available() else []
    backends += ["numpy", "trimesh"]
    sizes = {"embree": segments, "numpy": min(segments, 200_000), "trimesh": min(segments, 5_000)}
    engines = {b: LineOfSight.from_buildings(buildings, backend=b) for b in backends}
    ref = engines["numpy"].blocked(uavs[: sizes["numpy"]], targets[: sizes["numpy"]])
    for b in backends:
        m = sizes[b]
        los = engines[b]
        out = los.blocked(uavs[:m], targets[:m])
        rate = _rate(lambda los=los, m=m: los.blocked(uavs[:m], targets[:m]), m, repeats if b != "trimesh" else 1)
        k = min(m, len(ref))
        table.add_row(b, "blocked", f"{m:,}", f"{rate / 1e6:.3f}", f"{out.mean():.3f}", f"{(out[:k] == ref[:k]).mean():.5f}")
    if "embree" in engines:
        los = engines["embree"]
        a = max(1, segments // 65)
        pts, tg = uavs[:a], targets[:65]
        rate = _rate(lambda: los.blocked_pairs(pts, tg), a * 65, repeats)
        table.add_row("embree", "blocked_pairs", f"{a * 65:,}", f"{rate / 1e6:.3f}", "", "")
    console.print(table)


def _reference(los: LineOfSight, targets: np.ndarray, grid: np.ndarray, chunk: int) -> tuple[float, list[float]]:
    best_v, best_c = -1.0, [0.0, 0.0]
    for s in range(0, len(grid), chunk):
        v = circle_visibility(grid[s : s + chunk], targets, los=los, airframe=AIRFRAME, camera=CAMERA)
        i = int(np.argmax(v))
        if v[i] > best_v:
            best_v, best_c = float(v[i]), grid[s + i].tolist()
    return best_v, best_c


def _grid(fa: Area, step: float) -> np.ndarray:
    xs = np.arange(fa.x_min_m, fa.x_max_m + 1e-9, step)
    ys = np.arange(fa.y_min_m, fa.y_max_m + 1e-9, step)
    return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)


def _refined_reference(
    los: LineOfSight, targets: np.ndarray, fa: Area, step: float, coarse: float, top: int, extra: np.ndarray
) -> tuple[float, list[float]]:
    """Exhaustive ``coarse`` grid, then the ``step`` grid in windows of +-coarse
    about its ``top`` best centres and about ``extra`` centres."""
    grid = _grid(fa, coarse)
    v = np.concatenate(
        [circle_visibility(grid[s : s + 256], targets, los=los, airframe=AIRFRAME, camera=CAMERA) for s in range(0, len(grid), 256)]
    )
    seeds = np.vstack([grid[np.argsort(-v)[:top]], extra])
    k = np.arange(-coarse, coarse + 1e-9, step)
    window = np.stack(np.meshgrid(k, k), axis=-1).reshape(-1, 2)
    # windows snap to the step grid of the exhaustive search
    origin = np.array([fa.x_min_m, fa.y_min_m])
    snapped = origin + np.round((seeds - origin) / step) * step
    fine = np.unique((snapped[:, None, :] + window[None]).reshape(-1, 2), axis=0)
    fine = fine[fa.contains(fine)]
    best = _reference(los, targets, fine, chunk=256)
    i = int(np.argmax(v))
    return (best[0], best[1]) if best[0] >= v[i] else (float(v[i]), grid[i].tolist())


def bench_loiter(
    console: Console, maps: int, step: float, repeats: int, cache_path: Path | None, first_seed: int, mode: str
) -> bool:
    settings = LoiterSettings()
    fa = AREA.grown(AIRFRAME.turn_radius_min_m)
    grid = _grid(fa, step)
    cache: dict[str, list] = {}
    if cache_path is not None and cache_path.is_file():
        cache = json.loads(cache_path.read_text())
    what = (
        f"exhaustive {step:g} m grid ({len(grid):,} centres)"
        if mode == "exhaustive"
        else f"exhaustive 20 m grid, then {step:g} m grid in +-20 m windows about its 8 best and the chosen centre"
    )
    table = Table(title=f"Loiter circles: {maps} maps x {GROUPS} groups, reference = {what}")
    for col in ("map", "bldgs", "group", "n", "V chosen", "V ref", "chosen/ref", "V centroid", "V paper", "3 circles ms"):
        table.add_column(col, justify="right")
    ratios, below_centroid, times, paper_ratio, centroid_ratio = [], 0, [], [], []
    for seed in range(first_seed, first_seed + maps):
        buildings, positions, grouping = make_map(seed)
        los = LineOfSight.from_buildings(buildings)
        run_times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            plan = plan_circles(
                grouping.groups, positions, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA,
                rng=np.random.default_rng(seed), buildings=buildings, settings=settings,
            )
            run_times.append(1e3 * (time.perf_counter() - t0))
        t_ms = statistics.median(run_times)
        times.append(t_ms)
        for g, circle in zip(grouping.groups, plan.circles, strict=True):
            key = f"{seed}:{g.id}:{step:g}" + ("" if mode == "exhaustive" else ":refined")
            if key not in cache:
                tg = positions[list(g.members)]
                if mode == "exhaustive":
                    cache[key] = list(_reference(los, tg, grid, chunk=256))
                else:
                    cache[key] = list(_refined_reference(los, tg, fa, step, 20.0, 8, np.array([circle.center_m])))
                if cache_path is not None:
                    cache_path.write_text(json.dumps(cache))
            v_ref = cache[key][0]
            ratio = circle.visibility / v_ref if v_ref > 0 else 1.0
            ratios.append(ratio)
            paper_ratio.append((circle.visibility_paper or 0.0) / v_ref if v_ref > 0 else 1.0)
            centroid_ratio.append(circle.visibility_centroid / v_ref if v_ref > 0 else 1.0)
            below = circle.visibility < circle.visibility_centroid - 1e-12
            below_centroid += int(below)
            table.add_row(
                str(seed), str(len(buildings)), str(g.id), str(circle.n_targets),
                f"{circle.visibility:.4f}", f"{v_ref:.4f}", f"{ratio:.4f}",
                f"{circle.visibility_centroid:.4f}", f"{circle.visibility_paper:.4f}",
                f"{t_ms:.1f}" if g.id == 0 else "",
            )
        console.print(f"map {seed} done", style="dim")
    console.print(table)
    summary = Table(title="Summary")
    for col in ("", "mean", "min", "target"):
        summary.add_column(col, justify="right")
    summary.add_row("chosen V / reference", f"{np.mean(ratios):.4f}", f"{np.min(ratios):.4f}", ">= 0.98 mean")
    summary.add_row("paper V / reference", f"{np.mean(paper_ratio):.4f}", f"{np.min(paper_ratio):.4f}", "")
    summary.add_row("centroid V / reference", f"{np.mean(centroid_ratio):.4f}", f"{np.min(centroid_ratio):.4f}", "")
    summary.add_row("chosen below centroid", f"{below_centroid}", "", "0")
    summary.add_row("3 circles, ms (median of runs)", f"{np.mean(times):.1f}", f"max {np.max(times):.1f}", "<= 100")
    console.print(summary)
    return np.mean(ratios) >= 0.98 and below_centroid == 0 and np.max(times) <= 100.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=20, help="random maps (default 20)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--step", type=float, default=5.0, help="reference grid spacing, m (default 5)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per map / per rate (default 3)")
    ap.add_argument("--segments", type=int, default=1_000_000, help="segments in the throughput test")
    ap.add_argument(
        "--reference",
        choices=("exhaustive", "refined"),
        default="exhaustive",
        help="exhaustive grid over the flight area (default; about 40 000 centres per group at 5 m), "
        "or a coarse-to-fine grid search (much faster)",
    )
    ap.add_argument("--reference-cache", type=Path, default=None, help="JSON file to keep the exhaustive reference in")
    ap.add_argument("--skip-los", action="store_true")
    ap.add_argument("--skip-loiter", action="store_true")
    args = ap.parse_args(argv)
    console = Console()
    if not args.skip_los:
        bench_los(console, args.segments, args.repeats)
    ok = True
    if not args.skip_loiter:
        ok = bench_loiter(console, args.maps, args.step, args.repeats, args.reference_cache, args.first_seed, args.reference)
    console.print("targets met" if ok else "some target missed", style="green" if ok else "red")
    return 0


if __name__ == "__main__":
    sys.exit(main())
