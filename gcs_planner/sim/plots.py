"""Figures of the Monte Carlo: the paper's Figure 8 and Figure 5-like map snapshots (I/O)."""

from __future__ import annotations

__all__ = ["plot_figure8", "plot_snapshot"]

from pathlib import Path
from typing import Any

import numpy as np

from .metrics import Summary


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_figure8(summary: Summary, path: Path, *, title: str = "") -> None:
    """Mean and 3-sigma lower bound of the visible fraction against time, with the paper's 80% and 50%."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    t_min = summary.t_s / 60.0
    ax.plot(t_min, 100 * summary.per_second_mean, color="tab:blue", label=f"mean ({100 * summary.mean:.1f}%)")
    ax.plot(t_min, 100 * summary.per_second_lower_3sigma, color="tab:red",
            label=f"3-sigma lower bound ({100 * summary.lower_3sigma:.1f}% overall)")
    ax.axhline(80, color="tab:blue", ls="--", lw=0.8, label="paper mean 80%")
    ax.axhline(50, color="tab:red", ls="--", lw=0.8, label="paper 3-sigma bound 50%")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("targets inside the camera field of view (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(t_min[0], t_min[-1])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or f"{len(summary.per_map_mean)} maps")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_snapshot(snapshot: dict[str, Any], path: Path, *, title: str = "") -> None:
    """The last instant of a map: buildings, targets (seen / unseen / outside), circles, centroids, the last minute of flight."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 7))
    for fp, h in snapshot["buildings"]:
        ring = np.vstack([fp, fp[:1]])
        ax.fill(ring[:, 0], ring[:, 1], color=plt.cm.Greys(0.25 + 0.6 * h / 50.0), lw=0)
    a = snapshot["area"]
    ax.plot([a.x_min_m, a.x_max_m, a.x_max_m, a.x_min_m, a.x_min_m], [a.y_min_m, a.y_min_m, a.y_max_m, a.y_max_m, a.y_min_m], "k-", lw=0.8)
    xy, ins, vis = snapshot["targets_xy_m"], snapshot["in_area"], snapshot["visible"]
    ax.plot(*xy[ins & vis].T, ".", color="tab:green", ms=3, label="seen")
    ax.plot(*xy[ins & ~vis].T, ".", color="tab:red", ms=3, label="not seen")
    ax.plot(*xy[~ins].T, ".", color="0.7", ms=2, label="outside the area")
    for (c, r, _g) in snapshot["circles"]:
        t = np.linspace(0, 2 * np.pi, 100)
        ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), "b-", lw=0.8)
    for c in snapshot["centroids"]:
        ax.plot(c[0], c[1], "kx", ms=8)
    trail = snapshot["trail_xy_m"]
    for i in range(trail.shape[1]):
        ax.plot(trail[:, i, 0], trail[:, i, 1], "-", lw=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
