"""Scale benchmark (issue 17): time and peak memory of every stage, for 3 and 10 aircraft and
200 to 10,000 targets, with the fitted growth exponent of each stage in the targets, and the
grouping peers (python-igraph, networkx) on the same graphs at the largest sizes.

    python benchmarks/scale.py                 # 200, 1,000, 5,000, 10,000 targets x 3 and 10 aircraft
    python benchmarks/scale.py --sizes 200 1000 --aircraft 3    # a quick look

The scene is configs/scale.yaml (1.5 x 1.5 km, 250 random buildings, ten aircraft on ten
altitude layers), its first N aircraft and ``planner.groups`` N, with the number of targets
replaced.  The stages:

- the plan's own stages, as :func:`~gcs_planner.planning.pipeline.build_plan` times them
  (grouping; circles, with the fleet layout; assignment; transitions; separation, with the
  clearance over buildings; missions; total), the median of ``--repeats`` plans;
- tracking: one :class:`~gcs_planner.tracks.tracker.MultiTargetTracker` update (and its
  estimates) on a dwell of the SITL's radar (:class:`sitl.radar.GmtiRadar`, the config's
  clutter) over the targets moving at constant velocity, the median over dwells 4-8;
- pointing: the cameras aimed jointly at the targets inside the area, with the search
  points (:func:`~gcs_planner.planning.camera.point_cameras`, the daemon's and the Monte
  Carlo's call), from the aircraft on their planned circles, the median of 5.

Peak memory: the largest Python heap (numpy arrays included; ``tracemalloc``) above the
stage's start, measured in a pass of its own (tracemalloc slows the small allocations, so
the times come from passes without it).  The exponent of a stage is the slope of
log(time) against log(targets) by least squares over the sizes run, per fleet size.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import igraph as ig
import networkx as nx
import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

from gcs_planner.blas import single_blas_thread
from gcs_planner.config.loader import config_from_mapping
from gcs_planner.config.runtime_config import Config
from gcs_planner.scenario import Scenario
from gcs_planner.planning.camera import point_cameras
from gcs_planner.planning.grouping import build_target_graph, group_targets, modularity
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.settings import GroupingSettings, TrackerSettings
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.radar import GmtiRadar
from sitl.settings import GmtiSettings

ROOT = Path(__file__).resolve().parents[1]
PLAN_STAGES = ("grouping", "circles", "assignment", "transitions", "separation", "missions", "total")
STAGES = (*PLAN_STAGES, "tracking", "pointing")
GOAL_S, GOAL_BYTES, GOAL_EXPONENT = 1.5, 2 * 1024**3, 1.3


def config(n_aircraft: int, n_targets: int) -> Config:
    """configs/scale.yaml with its first ``n_aircraft`` aircraft, as many groups, and ``n_targets`` targets."""
    doc = yaml.safe_load((ROOT / "configs" / "scale.yaml").read_text())
    doc["vehicles"] = doc["vehicles"][:n_aircraft]
    doc["planner"] = dict(doc["planner"], groups=n_aircraft)
    doc["targets_random"] = dict(doc["targets_random"], count=n_targets)
    return config_from_mapping(doc, source=f"scale.yaml ({n_aircraft} aircraft, {n_targets} targets)")


class _MemoryClock:
    """``build_plan``'s clock that also reads the heap's peak since its last call (a pass under tracemalloc)."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, int, int]] = []  # (time, peak since the last call, current at the call)

    def __call__(self) -> float:
        current, peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        t = time.perf_counter()
        self.calls.append((t, peak, current))
        return t

    def stage_peaks(self, timing_ms: dict[str, float]) -> dict[str, int]:
        """Each stage's peak above its start: the interval whose length is the stage's time."""
        out: dict[str, int] = {"total": max(peak for _, peak, _ in self.calls[1:]) - self.calls[0][2]}
        for name, ms in timing_ms.items():
            if name == "total":
                continue
            for (t0, _, cur0), (t1, peak1, _) in zip(self.calls, self.calls[1:]):
                if 1e3 * (t1 - t0) == ms:
                    out[name] = max(peak1 - cur0, 0)
                    break
        return out


def _memory(fn: Callable[[], Any]) -> int:
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return max(peak - base, 0)


def _dwells(s: Scenario, n: int, rng: np.random.Generator) -> list[Any]:
    """Radar dwells over the scenario's targets moving at constant velocity (bouncing off the area's edges)."""
    area = s.area
    gmti = GmtiSettings(model="radar")
    radar = GmtiRadar(settings=gmti, area=area, los=lambda o, t: np.zeros(len(o), bool))
    p = s.targets.positions_m.copy()
    speed = rng.uniform(5.0, 15.0, len(p))
    heading = rng.uniform(0.0, 2 * np.pi, len(p))
    v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading)])
    out = []
    lo, hi = np.array([area.x_min_m, area.y_min_m]), np.array([area.x_max_m, area.y_max_m])
    for k in range(n):
        out.append(radar.dwell(k * gmti.revisit_s, p, v, rng))
        p = p + v * gmti.revisit_s
        bounce = (p < lo) | (p > hi)
        v[bounce] *= -1.0
        p = np.clip(p, lo, hi)
    return out


def _track(settings: TrackerSettings, dwells: list[Any]) -> tuple[list[float], Callable[[], Any]]:
    tracker = MultiTargetTracker(settings)
    times = []
    for k, d in enumerate(dwells[:-1]):
        t0 = time.perf_counter()
        tracker.update(d)
        tracker.estimates(d.t_s)
        if k >= 3:
            times.append(time.perf_counter() - t0)
    last = dwells[-1]
    return times, lambda: (tracker.update(last), tracker.estimates(last.t_s))


def _uav_on_circles(plan: Any, s: Scenario) -> np.ndarray:
    circles = {c.group: c for c in plan.circles}
    rows = []
    for k, a in enumerate(plan.assignment.assignments):
        c = circles[a.group_id]
        phi = 2 * np.pi * k / max(len(plan.assignment.assignments), 1)
        rows.append([c.center_m[0] + c.radius_m * np.cos(phi), c.center_m[1] + c.radius_m * np.sin(phi),
                     plan.altitudes_m.get(a.vehicle_id, c.altitude_m)])
    return np.array(rows, dtype=float)


def measure(n_aircraft: int, n_targets: int, repeats: int) -> tuple[dict[str, float], dict[str, int], Any, Scenario]:
    """Median seconds and peak bytes per stage."""
    cfg = config(n_aircraft, n_targets)
    s = cfg.scenario
    ctx = PlanningContext.from_scenario(s)
    times: dict[str, list[float]] = {k: [] for k in STAGES}
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=time.perf_counter, context=ctx)  # warm
    for r in range(repeats):
        plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(r + 1), clock=time.perf_counter, context=ctx)
        for k in PLAN_STAGES:
            times[k].append(plan.timing_ms.get(k, 0.0) / 1e3)
    clock = _MemoryClock()
    tracemalloc.start()
    mem_plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=clock, context=ctx)
    tracemalloc.stop()
    memory = clock.stage_peaks(mem_plan.timing_ms)

    dwells = _dwells(s, 9, np.random.default_rng(7))
    times["tracking"], last_update = _track(cfg.runtime.tracks.tracker, dwells)
    memory["tracking"] = _memory(last_update)

    uav = _uav_on_circles(plan, s)
    picture = s.targets.positions_m

    def point() -> Any:
        return point_cameras(uav, s.camera, los=ctx.los, area=s.area, picture_xy=picture,
                             aims_xy=np.full((len(uav), 2), np.nan), search_xy=ctx.search_xy)

    point()
    for _ in range(5):
        t0 = time.perf_counter()
        point()
        times["pointing"].append(time.perf_counter() - t0)
    memory["pointing"] = _memory(point)
    return {k: statistics.median(v) for k, v in times.items() if v}, memory, plan, s


def peers(s: Scenario, n_groups: int) -> list[tuple[str, float, float, int]]:
    """Grouping of ``s``'s targets: ours (refined, as the plan runs it), igraph's leading eigenvector and networkx's
    Louvain and greedy modularity, on the same Delaunay graph: (name, seconds, Q, groups)."""
    p = s.targets.positions_m
    inside = s.area.contains(p)
    p = p[inside]
    edges, _ = build_target_graph(p)
    out = []
    t0 = time.perf_counter()
    ours = group_targets(p, n_groups, rng=np.random.default_rng(0), settings=s.planner.grouping)
    out.append(("gcs-planner (refined, the plan's)", time.perf_counter() - t0, ours.modularity, len(ours.groups)))
    t0 = time.perf_counter()
    plain = group_targets(p, n_groups, rng=np.random.default_rng(0), settings=GroupingSettings(refine=False))
    out.append(("gcs-planner (paper mode)", time.perf_counter() - t0, plain.modularity, len(plain.groups)))
    t0 = time.perf_counter()
    g = ig.Graph(n=len(p), edges=edges.tolist())
    c = g.community_leading_eigenvector(clusters=n_groups)
    out.append(("python-igraph leading eigenvector", time.perf_counter() - t0, c.modularity, len(c)))
    t0 = time.perf_counter()
    h = nx.Graph()
    h.add_nodes_from(range(len(p)))
    h.add_edges_from(map(tuple, edges.tolist()))
    comms = nx.community.louvain_communities(h, seed=0)
    dt = time.perf_counter() - t0
    out.append(("networkx Louvain (its own group count)", dt, _q(edges, len(p), comms), len(comms)))
    t0 = time.perf_counter()
    comms = nx.community.greedy_modularity_communities(h, cutoff=n_groups, best_n=n_groups)
    dt = time.perf_counter() - t0
    out.append((f"networkx greedy modularity (best_n {n_groups})", dt, _q(edges, len(p), comms), len(comms)))
    return out


def _q(edges: np.ndarray, n: int, comms: list[set[int]]) -> float:
    labels = np.empty(n, dtype=np.int64)
    for k, c in enumerate(comms):
        labels[list(c)] = k
    return float(modularity(edges, labels))


def exponent(sizes: list[int], seconds: list[float]) -> float:
    x, y = np.log(np.asarray(sizes, float)), np.log(np.maximum(np.asarray(seconds, float), 1e-6))
    return float(np.polyfit(x, y, 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 1000, 5000, 10000], help="target counts")
    parser.add_argument("--aircraft", type=int, nargs="+", default=[3, 10], help="fleet sizes (at most 10)")
    parser.add_argument("--repeats", type=int, default=3, help="timed plans per cell")
    parser.add_argument("--peers-from", type=int, default=5000, help="run the grouping peers from this many targets")
    args = parser.parse_args()
    single_blas_thread()  # as gcs-planner runs
    console = Console()
    console.print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
                  f"numpy {np.__version__}, igraph {ig.__version__}, networkx {nx.__version__}")
    results: dict[tuple[int, int], tuple[dict[str, float], dict[str, int]]] = {}
    peer_rows: list[tuple[int, int, str, float, float, int]] = []
    for a in args.aircraft:
        for n in args.sizes:
            t, m, plan, s = measure(a, n, args.repeats)
            results[(a, n)] = (t, m)
            console.print(f"{a} aircraft, {n} targets: plan {t['total']:.3f} s ({len(plan.tracks)} inside, "
                          f"{len(plan.grouping.groups)} groups, layout {plan.layout}, {len(plan.missions)} missions)")
            if n >= args.peers_from:
                peer_rows += [(a, n, *row) for row in peers(s, a)]
    for a in args.aircraft:
        table = Table(title=f"{a} aircraft: median seconds (peak MB above the stage's start) per stage")
        table.add_column("stage")
        for n in args.sizes:
            table.add_column(f"{n:,} targets", justify="right")
        table.add_column("exponent", justify="right")
        for k in STAGES:
            secs = [results[(a, n)][0].get(k, 0.0) for n in args.sizes]
            mems = [results[(a, n)][1].get(k, 0) for n in args.sizes]
            cells = [f"{sec:.3f} ({mem / 1e6:.0f})" for sec, mem in zip(secs, mems)]
            exp = exponent(args.sizes, secs) if len(args.sizes) > 1 else float("nan")
            table.add_row(k, *cells, f"{exp:.2f}")
        console.print(table)
    if peer_rows:
        table = Table(title="grouping peers on the same Delaunay graphs (inside the area)")
        for col in ("aircraft", "targets", "method", "seconds", "Q", "groups"):
            table.add_column(col, justify="left" if col == "method" else "right")
        for a, n, name, sec, q, k in peer_rows:
            table.add_row(str(a), f"{n:,}", name, f"{sec:.3f}", f"{q:.4f}", str(k))
        console.print(table)
    key = (10, 5000)
    if key in results:
        t, m = results[key]
        console.print(f"goal: one plan for 10 aircraft and 5,000 targets in at most {GOAL_S} s, under 2 GB: "
                      f"{t['total']:.3f} s, peak {m.get('total', 0) / 1e6:.0f} MB")
    if len(args.sizes) > 1:
        worst = {a: max((exponent(args.sizes, [results[(a, n)][0].get(k, 0.0) for n in args.sizes]), k) for k in STAGES)
                 for a in args.aircraft}
        console.print("goal: every stage's exponent at most 1.3; the steepest: "
                      + ", ".join(f"{a} aircraft {k} {e:.2f}" for a, (e, k) in worst.items()))


if __name__ == "__main__":
    main()
