"""Transition onto a loiter circle: Dubins (default) and the paper's tree vs the optimum.

    python benchmarks/transition.py [--n 1000] [--seed 0]

Random start poses (uniform in a 3 x 3 km square round the circle, uniform
course, 25 m/s), circles of radius 200 to 400 m alternating cw / ccw.  The
reference optimum is the shortest Dubins length over a 36,000-angle sweep of
the join point (0.01 deg).  For every method: time to join (excess over the
optimum, mean and max), how often it fails (tree: no join within its
``tree_max_time_s``; "lost loop": joins more than one minimum-radius turn,
2 pi r_min / v = 50 s, later than the optimum, which is what a 10 s horizon
that cannot see a U-turn costs), and the wall time per solve (Dubins) or per
receding-horizon decision (tree, n_s = 3, N = 10: 88,572 nodes).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from gcs_planner.model import Airframe, VehicleState
from gcs_planner.planning.dubins import join_lengths, shortest_to_circle
from gcs_planner.planning.transition import CircleSpec, TransitionSettings, build_tree, plan_transition, tree_decision

AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)
SPEED = 25.0


def _cases(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    starts = np.column_stack([rng.uniform(-1500, 1500, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    radii = rng.uniform(200, 400, n)
    ccw = np.arange(n) % 2 == 0
    return starts, radii, ccw


def _reference(starts: np.ndarray, radii: np.ndarray, ccw: np.ndarray) -> np.ndarray:
    phi = np.linspace(0.0, 2 * math.pi, 36_000, endpoint=False)[None, :]
    out = np.empty(len(starts))
    for i in range(len(starts)):
        length, _, _ = join_lengths(starts[i : i + 1], np.zeros((1, 2)), radii[i : i + 1], ccw[i : i + 1], phi, 200.0)
        out[i] = length.min()
    return out / SPEED


def _row(name: str, t: np.ndarray, ref: np.ndarray, fails: int, lost: int, per_ms: float, unit: str) -> str:
    ok = np.isfinite(t)
    excess = t[ok] / ref[ok] - 1.0
    return (
        f"{name:<22} {np.mean(t[ok]):8.1f} {100 * np.mean(excess):9.3f} {100 * np.max(excess):9.3f} "
        f"{100 * np.median(excess):9.3f} {fails:6d} {lost:6d} {per_ms:9.3f} {unit}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (the best is kept)")
    args = ap.parse_args()
    starts, radii, ccw = _cases(args.n, args.seed)
    ref = _reference(starts, radii, ccw)
    loop_s = 2 * math.pi * AIRFRAME.turn_radius_min_m / SPEED

    # Dubins: one solve per pose, timed individually (best of repeats per pose, then the median and max).
    d_len = np.empty(args.n)
    d_ms = np.full(args.n, np.inf)
    for _ in range(args.repeats):
        for i in range(args.n):
            t0 = time.perf_counter()
            res = shortest_to_circle(starts[i], np.zeros(2), radii[i], bool(ccw[i]), 200.0)
            d_ms[i] = min(d_ms[i], 1e3 * (time.perf_counter() - t0))
            d_len[i] = res.length_m[0]
    d_t = d_len / SPEED

    # Full plan_transition with states (what the pipeline calls).
    n_plan = min(200, args.n)
    p_ms = np.full(n_plan, np.inf)
    for _ in range(args.repeats):
        for i in range(n_plan):
            v = VehicleState(id=1, sysid=1, position_m=(starts[i, 0], starts[i, 1]), course_rad=starts[i, 2], speed_m_s=SPEED, alt_m=100.0)
            c = CircleSpec(center_m=(0.0, 0.0), radius_m=float(radii[i]), altitude_m=100.0, direction="ccw" if ccw[i] else "cw")
            t0 = time.perf_counter()
            plan_transition(v, c, AIRFRAME)
            p_ms[i] = min(p_ms[i], 1e3 * (time.perf_counter() - t0))

    # Tree decision time.
    tree = build_tree(3, 1.0, 10, SPEED, 200.0)
    dec_ms = {}
    for mode in ("min_node", "path_sum"):
        best = math.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for i in range(n_plan):
                tree_decision(tree, starts[i], np.zeros(2), float(radii[i]), bool(ccw[i]), 10.0, mode)  # type: ignore[arg-type]
            best = min(best, 1e3 * (time.perf_counter() - t0) / n_plan)
        dec_ms[mode] = best

    rows = [
        "method                 mean_s  excess%   max%    median%   fail   lost  time_ms",
        _row("optimum (36k sweep)", ref, ref, 0, 0, float("nan"), ""),
        _row("dubins", d_t, ref, 0, int(np.sum(d_t > ref + loop_s)), float(np.median(d_ms)), f"per solve (median; max {d_ms.max():.3f})"),
    ]
    for mode in ("min_node", "path_sum"):
        settings = TransitionSettings(method="tree", tree_cost=mode)  # type: ignore[arg-type]
        t = np.empty(args.n)
        fails = 0
        for i in range(args.n):
            v = VehicleState(id=1, sysid=1, position_m=(starts[i, 0], starts[i, 1]), course_rad=starts[i, 2], speed_m_s=SPEED, alt_m=100.0)
            c = CircleSpec(center_m=(0.0, 0.0), radius_m=float(radii[i]), altitude_m=100.0, direction="ccw" if ccw[i] else "cw")
            tr = plan_transition(v, c, AIRFRAME, settings)
            t[i] = tr.join_time_s if tr.converged else np.inf
            fails += not tr.converged
        lost = int(np.sum(np.isfinite(t) & (t > ref + loop_s)))
        rows.append(_row(f"tree ({mode})", t, ref, fails, lost, dec_ms[mode], "per decision (n_s=3, N=10)"))
    print(f"{args.n} random start poses, seed {args.seed}, speed {SPEED} m/s, r_min 200 m, circles R 200-400 m")
    print("\n".join(rows))
    print(f"plan_transition (dubins, with 1 s states): median {np.median(p_ms):.3f} ms, max {p_ms.max():.3f} ms")
    print(f"dubins within 1% of the optimum: {100 * np.mean(d_t <= 1.01 * ref):.1f}% of poses")


if __name__ == "__main__":
    main()
