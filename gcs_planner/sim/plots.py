"""Figures of the Monte Carlo: the paper's Figure 8 and Figure 5-like map snapshots (I/O)."""

from __future__ import annotations

__all__ = ["plot_figure8", "plot_snapshot", "snapshot_figure"]

from pathlib import Path
from typing import Any

import numpy as np

from .metrics import Summary


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_figure8(summary: Summary, path: Path, *, title: str = "", reference: Summary | None = None,
                 reference_label: str = "paper mode") -> None:
    """Mean and 3-sigma lower bound of the visible fraction against time, with the paper's 80% and 50%
    (and, given ``reference``, another run's two curves in grey, e.g. paper mode on the same maps)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.2 if reference is not None else 4))
    t_min = summary.t_s / 60.0
    if reference is not None:
        rt = reference.t_s / 60.0
        ax.plot(rt, 100 * reference.per_second_mean, color="0.45", lw=1.0,
                label=f"{reference_label}: mean ({100 * reference.mean:.1f}%)")
        ax.plot(rt, 100 * reference.per_second_lower_3sigma, color="0.45", lw=1.0, ls=":",
                label=f"{reference_label}: 3-sigma bound ({100 * reference.lower_3sigma:.1f}%)")
    who = "" if reference is None else "defaults: "
    ax.plot(t_min, 100 * summary.per_second_mean, color="tab:blue", label=f"{who}mean ({100 * summary.mean:.1f}%)")
    ax.plot(t_min, 100 * summary.per_second_lower_3sigma, color="tab:red",
            label=f"{who}3-sigma lower bound ({100 * summary.lower_3sigma:.1f}% overall)")
    ax.axhline(80, color="tab:blue", ls="--", lw=0.8, label="paper mean 80%")
    ax.axhline(50, color="tab:red", ls="--", lw=0.8, label="paper 3-sigma bound 50%")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("targets inside the camera field of view (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(t_min[0], t_min[-1])
    ax.grid(alpha=0.3)
    if reference is not None:  # six entries: below the axes, clear of the curves
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)
    else:
        ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or f"{len(summary.per_map_mean)} maps")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def snapshot_figure(snapshot: dict[str, Any], *, title: str = "") -> Any:
    """The snapshot's matplotlib Figure (Agg canvas; see :func:`plot_snapshot`).

    Buildings shaded by height with a colour bar, targets seen / not seen /
    outside the area, the loiter circles (dashed black), group centroids and
    each aircraft's last minute of flight in its own colour (legend ``UAV n``,
    a dot where it is at the end)."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 6.9), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if snapshot["buildings"]:
        heights = np.array([float(h) for _, h in snapshot["buildings"]])
        greys = ListedColormap(colormaps["Greys"](np.linspace(0.2, 0.85, 256)))
        coll = PolyCollection([np.asarray(fp, float) for fp, _ in snapshot["buildings"]], array=heights, cmap=greys,
                              edgecolors="0.3", linewidths=0.3, zorder=1)
        coll.set_clim(0.0, max(float(heights.max()), 1.0))
        ax.add_collection(coll)
        fig.colorbar(coll, ax=ax, label="building height, m", shrink=0.6, pad=0.02)
    a = snapshot["area"]
    ax.plot([a.x_min_m, a.x_max_m, a.x_max_m, a.x_min_m, a.x_min_m], [a.y_min_m, a.y_min_m, a.y_max_m, a.y_max_m, a.y_min_m],
            "k:", lw=1.0, label="operational area")
    xy, ins, vis = snapshot["targets_xy_m"], snapshot["in_area"], snapshot["visible"]
    ax.plot(*xy[ins & vis].T, ".", color="tab:green", ms=4, label=f"seen ({int((ins & vis).sum())})", zorder=3)
    ax.plot(*xy[ins & ~vis].T, ".", color="tab:red", ms=4, label=f"not seen ({int((ins & ~vis).sum())})", zorder=3)
    ax.plot(*xy[~ins].T, ".", color="0.65", ms=3, label="outside the area", zorder=3)
    for n, (c, r, _g) in enumerate(snapshot["circles"]):
        t = np.linspace(0, 2 * np.pi, 145)
        ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), color="k", ls=(0, (5, 3)), lw=1.0, zorder=4,
                label="loiter circle" if n == 0 else None)
    for n, c in enumerate(snapshot["centroids"]):
        ax.plot(c[0], c[1], "kx", ms=8, mew=1.5, zorder=5, label="group centroid" if n == 0 else None)
    trail = snapshot["trail_xy_m"]
    uav = snapshot["uav_xyz_m"]
    cmap = colormaps["tab10"]
    for i in range(trail.shape[1]):
        color = cmap((i + 4) % 10)  # purple, brown, pink, ...: not the targets' green and red
        ax.plot(trail[:, i, 0], trail[:, i, 1], "-", color=color, lw=1.8, zorder=6, label=f"UAV {i + 1}")
        ax.plot(uav[i, 0], uav[i, 1], "o", color=color, mec="k", mew=0.6, ms=7, zorder=7)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=3, fontsize=8, frameon=False)
    ax.set_title(title)
    return fig


def plot_snapshot(snapshot: dict[str, Any], path: Path, *, title: str = "") -> None:
    """The last instant of a map: buildings, targets (seen / unseen / outside), circles, centroids, the last minute of flight."""
    snapshot_figure(snapshot, title=title).savefig(path, dpi=110)
