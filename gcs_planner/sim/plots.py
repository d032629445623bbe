"""Figures of the Monte Carlo: the paper's Figure 8 and Figure 5-like map snapshots (I/O)."""

from __future__ import annotations

__all__ = ["plot_figure8", "plot_snapshot", "plot_sweep", "snapshot_figure"]

import itertools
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


_SWEEP_PANELS = (("paper", "mean", "paper mode (tree): mean"), ("paper", "lower_3sigma", "paper mode: 3-sigma lower bound"),
                 ("defaults", "mean", "defaults (mission): mean"), ("defaults", "lower_3sigma", "defaults: 3-sigma lower bound"))


def _pct_or_nan(x: float | None) -> float:
    return float("nan") if x is None else 100.0 * x


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_sweep(doc: dict[str, Any], path: Path) -> None:
    """``sweep.png`` of a ``sweep.json`` document: mean and 3-sigma lower bound per cell, for each mode.

    One swept key: grouped bars (paper mode and defaults) against its values, a panel for the mean and one for
    the bound.  Two keys: a heat map per mode and statistic (first key down, second across).  More keys: a row
    of heat maps per combination of the others (small multiples).
    """
    from .sweep import cell_pairs

    plt = _pyplot()
    keys, values = doc["keys"], doc["values"]
    pairs = cell_pairs(doc)
    records = {tuple(v[k] for k in keys): {"paper": p, "defaults": d} for v, p, d in pairs}
    title = (f"{doc['maps']} map{'s' if doc['maps'] != 1 else ''} x {doc['minutes']:g} min per cell and mode, seed "
             f"{doc['seed']}: targets inside the area that the cameras see (%)")
    if len(keys) == 1:
        xs = values[keys[0]]
        fig, axes = plt.subplots(1, 2, figsize=(max(7.0, 1.6 * len(xs) + 3), 4.2), sharey=True)
        width = 0.38
        for ax, (stat, name) in zip(axes, (("mean", "mean"), ("lower_3sigma", "3-sigma lower bound")), strict=True):
            for j, (mode, color, label) in enumerate((("paper", "0.6", "paper mode (tree)"),
                                                      ("defaults", "tab:blue", "defaults (mission)"))):
                ys = [_pct_or_nan(records[(x,)][mode][stat]) for x in xs]
                pos = np.arange(len(xs)) + (j - 0.5) * width
                bars = ax.bar(pos, ys, width, color=color, label=label)
                ax.bar_label(bars, labels=[f"{y:.1f}" for y in ys], fontsize=8, padding=2)
            ax.set_xticks(np.arange(len(xs)), [_label(x) for x in xs])
            ax.set_xlabel(keys[0])
            ax.set_title(name)
            low = min(0.0, *(_pct_or_nan(r[m][stat]) for r in records.values() for m in ("paper", "defaults")))
            ax.set_ylim(low - (8 if low < 0 else 2), 105)  # room for the labels under negative bars
            ax.grid(axis="y", alpha=0.3)
        axes[0].set_ylabel("%")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncols=2, fontsize=8, frameon=False)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout(rect=(0, 0.06, 1, 1))
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    rows_keys = keys[2:]
    rows = list(itertools.product(*(values[k] for k in rows_keys))) or [()]
    ys, xs = values[keys[0]], values[keys[1]]
    cell_w, cell_h = 0.75, 0.5
    fig_w = 4 * max(2.6, cell_w * len(xs) + 1.2) + 1.0
    fig_h = len(rows) * max(2.0, cell_h * len(ys) + 1.3) + 0.8
    fig, axes = plt.subplots(len(rows), 4, figsize=(fig_w, fig_h), squeeze=False)
    image = None
    for r, rest in enumerate(rows):
        for c, (mode, stat, name) in enumerate(_SWEEP_PANELS):
            ax = axes[r][c]
            grid = np.array([[_pct_or_nan(records[(y, x, *rest)][mode][stat]) for x in xs] for y in ys])
            image = ax.imshow(grid, cmap="viridis", vmin=0, vmax=100, aspect="auto")
            for i in range(len(ys)):
                for j in range(len(xs)):
                    v = grid[i, j]
                    ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.1f}", ha="center", va="center", fontsize=8,
                            color="black" if np.isfinite(v) and v > 60 else "white")
            ax.set_xticks(range(len(xs)), [_label(x) for x in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [_label(y) for y in ys], fontsize=8)
            ax.set_xlabel(keys[1], fontsize=8)
            if c == 0:
                where = ", ".join(f"{k}={_label(v)}" for k, v in zip(rows_keys, rest, strict=True))
                ax.set_ylabel(f"{where}\n{keys[0]}" if where else keys[0], fontsize=8)
            if r == 0:
                ax.set_title(name, fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.94, 1))
    cax = fig.add_axes((0.95, 0.12, 0.01, 0.7))
    fig.colorbar(image, cax=cax)
    cax.set_title("%", fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)
