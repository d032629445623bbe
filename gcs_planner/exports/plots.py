"""The scene as a picture: ``gcs-planner plan --plot``, like the paper's Figures 2, 3 and 5.

An edge module: it draws with matplotlib (the Agg canvas, no global backend
switch).  Inputs are plain: the :class:`~gcs_planner.scenario.Scenario`, the
grouped :class:`~gcs_planner.model.Tracks` and :class:`~gcs_planner.model.Grouping`,
the circles (anything with ``center_m``, ``radius_m``, ``altitude_m``,
``direction``) and the :class:`~gcs_planner.model.Transition` list.
"""

from __future__ import annotations

__all__ = ["plot_scene", "scene_figure"]

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..model import Grouping, Tracks
from ..scenario import Scenario
from ..planning.transition import CircleLike, Transition
from .geojson import circle_groups, circle_ring


# tab10 without its grey (grey is for targets in no group), then tab20b's dark shades
_PALETTE: tuple[tuple[float, ...], ...] = tuple(
    [colormaps["tab10"](i) for i in range(10) if i != 7] + [colormaps["tab20b"](i) for i in (0, 4, 8, 12, 16)]
)
_UNGROUPED = (0.55, 0.55, 0.55, 1.0)
_FLEET_CIRCLE = (0.0, 0.0, 0.0, 1.0)  # the shared circle and the no-targets circle: no group's colour
_MAX_GROUP_ENTRIES = 12
_BUILDING_CMAP = ListedColormap(colormaps["Greys"](np.linspace(0.2, 0.85, 256)), name="buildings")


def _circle_of_transition(t: Transition, circles: Sequence[tuple[int, CircleLike]]) -> int | None:
    """The group of the circle the transition ends on (nearest to its last state), or None."""
    if not circles:
        return None
    end = t.states[-1, 1:3]
    d = [abs(float(np.hypot(*(end - np.asarray(c.center_m, dtype=float).reshape(2)))) - float(c.radius_m)) for _, c in circles]
    return circles[int(np.argmin(d))][0]


def _circle_label(gid: int, c: CircleLike) -> str:
    what = {-2: "shared circle", -1: "circle over the area centre (no targets)"}.get(gid, f"circle of group {gid}")
    return f"{what}, r {float(c.radius_m):.0f} m {c.direction}"


def _draw_circle(ax: Any, c: CircleLike, color: Any, *, lw: float) -> None:
    """The circle with four arrowheads in its direction of flight."""
    ring = circle_ring(c)
    ax.plot(ring[:, 0], ring[:, 1], color=color, linewidth=lw, zorder=4)
    cx, cy = np.asarray(c.center_m, dtype=float).reshape(2)
    r = float(c.radius_m)
    sgn = 1.0 if c.direction == "ccw" else -1.0
    for a in (0.25 * np.pi, 0.75 * np.pi, 1.25 * np.pi, 1.75 * np.pi):
        p = np.array([cx + r * np.cos(a), cy + r * np.sin(a)])
        tangent = sgn * np.array([-np.sin(a), np.cos(a)])
        ax.annotate("", xy=p + 0.08 * r * tangent, xytext=p, zorder=4,
                    arrowprops=dict(arrowstyle="-|>", color=color, lw=lw, mutation_scale=14, shrinkA=0, shrinkB=0))


def _place_labels(fig: Figure, ax: Any, anchors: Sequence[tuple[np.ndarray, str, Any]]) -> list[Any]:
    """Write each ``(xy, text, color)`` near its point, greedily choosing an
    offset whose text box overlaps no earlier label and no anchor point and
    stays inside the axes (the nearest free one; a leader line when it is far).
    Call after the layout is final; returns the Text artists."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    scale = fig.dpi / 72.0
    pts = [ax.transData.transform(np.asarray(xy, dtype=float).reshape(2)) for xy, _, _ in anchors]
    placed: list[tuple[float, float, float, float]] = [(p[0] - 6, p[1] - 6, p[0] + 6, p[1] + 6) for p in pts]
    box_ax = ax.bbox
    candidates = [(r * np.cos(a), r * np.sin(a)) for r in (9, 22, 36, 50, 66, 84)
                  for a in np.deg2rad([30, -30, 150, -150, 0, 180, 90, -90])]
    out = []
    for (xy, text, color), p in zip(anchors, pts, strict=True):
        t = ax.text(0, 0, text, fontsize=8, color=color, fontweight="bold", zorder=8,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=color, lw=0.6, alpha=0.9))
        choice = None
        for dx, dy in (*candidates, candidates[0]):
            t.set_position(ax.transData.inverted().transform(p + scale * np.array([dx, dy])))
            t.set_ha("left" if dx > 1 else ("right" if dx < -1 else "center"))
            t.set_va("bottom" if dy > 1 else ("top" if dy < -1 else "center"))
            bb = t.get_window_extent(renderer).expanded(1.15, 1.3)
            box = (bb.x0, bb.y0, bb.x1, bb.y1)
            free = all(box[2] < o[0] or box[0] > o[2] or box[3] < o[1] or box[1] > o[3] for o in placed)
            if free and box_ax.x0 <= bb.x0 and bb.x1 <= box_ax.x1 and box_ax.y0 <= bb.y0 and bb.y1 <= box_ax.y1:
                choice = (dx, dy, box)
                break
        if choice is None:  # nowhere free: the first offset (the loop left it there)
            choice = (*candidates[0], box)
        if np.hypot(choice[0], choice[1]) > 12:
            end = ax.transData.inverted().transform(p + scale * 0.8 * np.array(choice[:2]))
            ax.plot([xy[0], end[0]], [xy[1], end[1]], color=color, lw=0.7, zorder=7)
        placed.append(choice[2])
        out.append(t)
    return out


def scene_figure(
    scenario: Scenario,
    tracks: Tracks,
    grouping: Grouping,
    circles: Sequence[CircleLike] = (),
    transitions: Sequence[Transition] = (),
    *,
    assignments: Sequence[Any] | None = None,
    title: str | None = None,
) -> Figure:
    """The scene as a matplotlib Figure (Agg canvas), like the paper's Figures 2, 3 and 5.

    Buildings shaded by height (colour bar), targets coloured by group, group
    centroids (black crosses), the operational area (dotted), every loiter circle
    (a group's in the group's colour, the shared circle and the no-targets circle
    in black; arrowheads give the direction) and each aircraft's transition in
    its own colour (start triangle, join dot, a label that overlaps no other),
    in ENU metres, with a legend below the axes.

    Parameters
    ----------
    scenario, tracks, grouping, circles, transitions
        As :func:`scene_geojson`; a circle with a ``group`` attribute (a
        LoiterCircle) is drawn as that group's, whatever the order.
    assignments : sequence or None
        Objects with ``vehicle_id`` and ``group_id`` (``Plan.assignment.assignments``),
        naming each aircraft's circle in the legend; None infers it from where
        each transition ends.
    title : str or None
        Default the scenario's name.

    Returns
    -------
    Figure
        One axes (the map) and one colour-bar axes when there are buildings;
        the legend is a figure legend.
    """
    from matplotlib.collections import PolyCollection  # noqa: PLC0415
    from matplotlib.legend_handler import HandlerTuple  # noqa: PLC0415
    from matplotlib.lines import Line2D  # noqa: PLC0415

    fig = Figure(figsize=(7.5, 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    handles: list[Any] = []
    labels_: list[str] = []
    a = scenario.area
    ax.add_patch(Rectangle((a.x_min_m, a.y_min_m), a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m,
                           fill=False, edgecolor="k", linestyle=":", linewidth=1.2, zorder=2))
    if scenario.buildings:
        heights = np.array([float(b.height_m) for b in scenario.buildings])
        coll = PolyCollection([np.asarray(b.footprint_m, dtype=float) for b in scenario.buildings], array=heights,
                              cmap=_BUILDING_CMAP, edgecolors="0.25", linewidths=0.4, zorder=1)
        coll.set_clim(0.0, max(float(heights.max()), 1.0))
        ax.add_collection(coll)
        fig.colorbar(coll, ax=ax, label="building height, m", shrink=0.6, pad=0.02)

    color_of_group = {g.id: _PALETTE[n % len(_PALETTE)] for n, g in enumerate(grouping.groups)}
    labels = grouping.labels(len(tracks))
    if len(tracks):
        colors = [color_of_group.get(int(lbl), _UNGROUPED) for lbl in labels]
        ax.scatter(tracks.positions_m[:, 0], tracks.positions_m[:, 1], s=10, c=colors, zorder=3, linewidths=0)
    for g in grouping.groups:
        ax.plot(*g.centroid_m, marker="x", color="k", markersize=10, mew=2, zorder=5)

    circles_g = circle_groups(grouping, circles)
    own_circle = {}
    for gid, c in circles_g:
        color = color_of_group.get(gid, _FLEET_CIRCLE)
        _draw_circle(ax, c, color, lw=2.0 if gid < 0 else 1.5)
        if gid in color_of_group:
            own_circle[gid] = c

    # legend: groups (with their circle), ungrouped, centroid, area, fleet circles, aircraft
    many = len(grouping.groups) > _MAX_GROUP_ENTRIES
    for g in grouping.groups if not many else ():
        dot = Line2D([], [], ls="", marker="o", ms=5, color=color_of_group[g.id])
        text = f"group {g.id}: {len(g.target_ids)} targets"
        if g.id in own_circle:
            c = own_circle[g.id]
            handles.append((dot, Line2D([], [], color=color_of_group[g.id], lw=1.5)))
            text += f", circle r {float(c.radius_m):.0f} m {c.direction}"
        else:
            handles.append(dot)
        labels_.append(text)
    if many:
        handles.append(Line2D([], [], ls="", marker="o", ms=5, color=_PALETTE[0]))
        labels_.append(f"targets of {len(grouping.groups)} groups (colour: group)")
    if len(tracks) and (labels < 0).any():
        handles.append(Line2D([], [], ls="", marker="o", ms=5, color=_UNGROUPED))
        labels_.append(f"in no group: {int((labels < 0).sum())} targets")
    if grouping.groups:
        handles.append(Line2D([], [], ls="", marker="x", ms=8, mew=2, color="k"))
        labels_.append("group centroid")
    handles.append(Rectangle((0, 0), 1, 1, fill=False, edgecolor="k", linestyle=":", linewidth=1.2))
    labels_.append("operational area")
    for gid, c in circles_g:
        if gid not in color_of_group:
            handles.append(Line2D([], [], color=_FLEET_CIRCLE, lw=2.0))
            labels_.append(_circle_label(gid, c))

    goes_to: dict[int, int | None] = {}
    if assignments is not None:
        goes_to = {int(x.vehicle_id): int(x.group_id) for x in assignments}
    anchors = []
    for n, t in enumerate(transitions):
        color = _PALETTE[(len(grouping.groups) + n) % len(_PALETTE)]
        xy = t.states[:, 1:3]
        ax.plot(xy[:, 0], xy[:, 1], color=color, ls="--", linewidth=1.6, zorder=6)
        ax.plot(xy[0, 0], xy[0, 1], marker="^", ms=8, color=color, mec="k", mew=0.5, zorder=7)
        ax.plot(xy[-1, 0], xy[-1, 1], marker="o", ms=5, color=color, mec="k", mew=0.5, zorder=7)
        gid = goes_to.get(t.vehicle_id) if assignments is not None else _circle_of_transition(t, circles_g)
        where = {None: "", -2: " to the shared circle", -1: " to the area-centre circle"}.get(gid, f" to group {gid}")
        handles.append(Line2D([], [], color=color, ls="--", lw=1.6, marker="^", ms=7, mec="k", mew=0.5))
        labels_.append(f"UAV {t.vehicle_id}{where}, joins at {t.join_time_s:.0f} s")
        anchors.append((xy[0], f"UAV {t.vehicle_id}", color))
    if transitions:
        handles.append(Line2D([], [], ls="", marker="o", ms=5, color="0.5", mec="k", mew=0.5))
        labels_.append("join point (transition ends on its circle)")

    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.04)
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_title(title if title is not None else scenario.name)
    ax.grid(alpha=0.2)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    rows = -(-len(labels_) // 2)
    map_w_in = 7.5 - (1.9 if scenario.buildings else 1.0)  # less the y label and the colour bar
    fig.set_size_inches(7.5, float(np.clip(map_w_in * (y1 - y0) / max(x1 - x0, 1e-9) + 1.4 + 0.19 * rows, 4.5, 13.0)))
    fig.legend(handles, labels_, loc="outside lower center", ncols=2, fontsize=8, frameon=False,
               handler_map={tuple: HandlerTuple(ndivide=None)})
    fig.canvas.draw()  # lay out first: the labels are placed in display coordinates
    _place_labels(fig, ax, anchors)
    fig.set_layout_engine("none")  # keep that layout
    return fig


def plot_scene(
    path: str | Path,
    scenario: Scenario,
    tracks: Tracks,
    grouping: Grouping,
    circles: Sequence[CircleLike] = (),
    transitions: Sequence[Transition] = (),
    *,
    assignments: Sequence[Any] | None = None,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw the scene (:func:`scene_figure`) and save it as PNG; returns the path."""
    fig = scene_figure(scenario, tracks, grouping, circles, transitions, assignments=assignments, title=title)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    return p
