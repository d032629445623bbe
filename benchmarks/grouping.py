"""Grouping benchmark: this project (paper and refined modes) against python-igraph
and networkx, in one process, on the same Delaunay graphs.

    python benchmarks/grouping.py            # 100 maps x 200 targets, 20 x 1,000, 3 x 10,000
    python benchmarks/grouping.py --quick    # fewer maps

Prints, per input size, the mean and minimum modularity Q and the median time of
each method, and how often refined mode scores below igraph.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import igraph as ig
import networkx as nx
import numpy as np
from rich.console import Console
from rich.table import Table

from gcs_planner.settings import GroupingSettings
from gcs_planner.planning.grouping import build_target_graph, group_targets, modularity

AREA = ([0.0, 0.0], [500.0, 700.0])
N_GROUPS = 3


def _maps(n_targets: int, n_maps: int) -> list[np.ndarray]:
    return [np.random.default_rng(seed).uniform(*AREA, size=(n_targets, 2)) for seed in range(n_maps)]


def _ours(refine: bool) -> Callable[[np.ndarray, np.ndarray, int], tuple[float, int]]:
    settings = GroupingSettings(refine=refine)

    def run(p: np.ndarray, edges: np.ndarray, seed: int) -> tuple[float, int]:
        res = group_targets(p, N_GROUPS, rng=np.random.default_rng(seed), settings=settings)
        return res.modularity, len(res.groups)

    return run


def _igraph(p: np.ndarray, edges: np.ndarray, seed: int) -> tuple[float, int]:
    g = ig.Graph(n=len(p), edges=edges.tolist())
    c = g.community_leading_eigenvector(clusters=N_GROUPS)
    return c.modularity, len(c)


def _nx_graph(p: np.ndarray, edges: np.ndarray) -> nx.Graph:
    g = nx.Graph()
    g.add_nodes_from(range(len(p)))
    g.add_edges_from(edges.tolist())
    return g


def _labels(n: int, comms: list[set[int]]) -> np.ndarray:
    lab = np.empty(n, dtype=np.int64)
    for i, c in enumerate(comms):
        lab[list(c)] = i
    return lab


def _nx_greedy(p: np.ndarray, edges: np.ndarray, seed: int) -> tuple[float, int]:
    comms = nx.algorithms.community.greedy_modularity_communities(_nx_graph(p, edges), best_n=N_GROUPS)
    return modularity(edges, _labels(len(p), comms)), len(comms)


def _nx_louvain(p: np.ndarray, edges: np.ndarray, seed: int) -> tuple[float, int]:
    comms = nx.algorithms.community.louvain_communities(_nx_graph(p, edges), seed=seed)
    return modularity(edges, _labels(len(p), comms)), len(comms)


METHODS: dict[str, Callable[[np.ndarray, np.ndarray, int], tuple[float, int]]] = {
    "gcs-planner refined": _ours(True),
    "gcs-planner paper": _ours(False),
    "igraph leading_eigenvector(3)": _igraph,
    "networkx greedy_modularity(best_n=3)": _nx_greedy,
    "networkx louvain (free count)": _nx_louvain,
}


def run(n_targets: int, n_maps: int, console: Console) -> None:
    maps = _maps(n_targets, n_maps)
    graphs = [build_target_graph(p)[0] for p in maps]
    results: dict[str, tuple[list[float], list[float], list[int]]] = {}
    for name, fn in METHODS.items():
        fn(maps[0], graphs[0], 0)  # warm-up (imports, caches)
        qs, ts, ks = [], [], []
        for seed, (p, e) in enumerate(zip(maps, graphs, strict=True)):
            t0 = time.perf_counter()
            q, k = fn(p, e, seed)
            ts.append(time.perf_counter() - t0)
            qs.append(q)
            ks.append(k)
        results[name] = (qs, ts, ks)
    table = Table(title=f"{n_targets} targets, {n_maps} maps, {N_GROUPS} groups (Delaunay graph)")
    for col in ("method", "mean Q", "min Q", "median ms", "groups"):
        table.add_column(col, justify="right" if col != "method" else "left")
    for name, (qs, ts, ks) in results.items():
        kk = f"{min(ks)}" if min(ks) == max(ks) else f"{min(ks)}-{max(ks)}"
        table.add_row(name, f"{np.mean(qs):.4f}", f"{np.min(qs):.4f}", f"{1e3 * statistics.median(ts):.2f}", kk)
    console.print(table)
    ours = np.array(results["gcs-planner refined"][0])
    peer = np.array(results["igraph leading_eigenvector(3)"][0])
    console.print(
        f"refined - igraph: mean {np.mean(ours - peer):+.4f}, worst map {np.min(ours - peer):+.4f}, "
        f"maps below igraph: {int(np.sum(ours < peer - 1e-12))} of {n_maps}\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 / 5 / 1 maps instead of 100 / 20 / 3")
    args = parser.parse_args()
    console = Console()
    console.print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}, igraph {ig.__version__}, networkx {nx.__version__}"
    )
    sizes = [(200, 10), (1000, 5), (10_000, 1)] if args.quick else [(200, 100), (1000, 20), (10_000, 3)]
    for n, maps in sizes:
        run(n, maps, console)


if __name__ == "__main__":
    main()
