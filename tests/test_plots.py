"""The demo's demo.png and the Monte Carlo's map snapshots: what the figures show (legend, colours, panels)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.patches import Circle

from gcs_planner.app import demo
from gcs_planner.model import Area
from gcs_planner.planning.transition import CircleSpec
from gcs_planner.sim.plots import snapshot_figure
from tests.test_export import _scene


def _labelled(ax) -> dict[str, object]:
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def _demo_samples(t_s: np.ndarray) -> list[demo._Sample]:
    out = []
    for t in t_s:
        a = 0.04 * t
        uav = np.array([[250 + 220 * np.cos(a), 350 + 220 * np.sin(a), 100.0], [250 + 220 * np.cos(a + np.pi), 350 + 220 * np.sin(a + np.pi), 100.0]])
        out.append(demo._Sample(t_s=float(t), uav_xyz=uav, targets_xy=np.array([[100.0, 100.0], [300.0, 500.0]]), modes=("AUTO", "AUTO"),
                                aims=np.full((2, 2), np.nan), known_xy=np.zeros((0, 2))))
    return out


def test_demo_figure_shows_the_last_minute_per_aircraft_and_the_visible_fraction() -> None:
    scenario = _scene()[0]
    t = np.concatenate([np.arange(0.0, 100.0), np.arange(110.0, 200.0)])  # a 10 s hole in the record
    samples = _demo_samples(t)
    circle = CircleSpec(center_m=(250.0, 350.0), radius_m=220.0, altitude_m=100.0)
    visible = np.linspace(0.2, 0.9, len(t))
    fig = demo._figure(scenario, samples, SimpleNamespace(plan=SimpleNamespace(circles=(circle,))), visible)
    ax, ax_v = fig.axes[0], fig.axes[1]
    legend = [x.get_text() for x in ax.get_legend().get_texts()]
    assert {"UAV 1", "UAV 2", "loiter circle (final plan)", "start", "path, last 1 min", "path, earlier"} <= set(legend)
    assert any(x.startswith("end (t = 199 s)") for x in legend)
    lines = _labelled(ax)
    recent = int((t >= t[-1] - demo._TRAIL_S).sum())
    for i, name in enumerate(("UAV 1", "UAV 2")):
        trail = lines[name].get_xydata()
        assert len(trail) == recent  # only the last minute in colour
        assert np.allclose(trail[-1], samples[-1].uav_xyz[i, :2])
        end = [ln for ln in ax.get_lines() if ln.get_marker() == "o" and len(ln.get_xydata()) and np.allclose(ln.get_xydata()[0], samples[-1].uav_xyz[i, :2])]
        assert end and to_rgba(end[0].get_color()) == to_rgba(lines[name].get_color())
    assert to_rgba(lines["UAV 1"].get_color()) != to_rgba(lines["UAV 2"].get_color())
    circles = [p for p in ax.patches if isinstance(p, Circle) and p.get_label() == "loiter circle (final plan)"]
    assert len(circles) == 1 and np.allclose(circles[0].center, (250.0, 350.0)) and to_rgba(circles[0].get_edgecolor()) == to_rgba("k")
    frac = ax_v.get_lines()[0].get_ydata()
    assert len(frac) == len(t) and np.isnan(frac[100]) and np.nanmax(frac) == 90.0  # broken at the hole, in %
    full = [ln for ln in ax.get_lines() if ln.get_label().startswith("_") and len(ln.get_xydata()) == len(t)]
    assert full and all(np.isnan(ln.get_xydata()[100]).all() for ln in full)  # no chord across the hole
    assert any(a.get_ylabel() == "building height, m" for a in fig.axes)


def test_snapshot_figure_has_aircraft_colours_and_a_height_colour_bar() -> None:
    trail = np.stack([np.array([[10.0 * k, 0.0], [0.0, 10.0 * k], [5.0 * k, 5.0 * k]]) for k in range(61)])
    snap = {
        "buildings": [(np.array([[0, 0], [20, 0], [20, 20], [0, 20.0]]), 12.0), (np.array([[50, 50], [70, 50], [70, 80.0]]), 40.0)],
        "area": Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700),
        "targets_xy_m": np.array([[100.0, 100.0], [200.0, 200.0], [900.0, 900.0]]),
        "in_area": np.array([True, True, False]),
        "visible": np.array([True, False, False]),
        "trail_xy_m": trail,
        "uav_xyz_m": np.column_stack([trail[-1], np.full(3, 100.0)]),
        "boresight": np.zeros((3, 3)),
        "circles": [((250.0, 350.0), 200.0, -2)],
        "centroids": [(100.0, 100.0)],
    }
    fig = snapshot_figure(snap, title="map 000")
    ax = fig.axes[0]
    legend = [x.get_text() for x in ax.get_legend().get_texts()]
    assert {"UAV 1", "UAV 2", "UAV 3", "seen (1)", "not seen (1)", "loiter circle", "group centroid"} <= set(legend)
    lines = _labelled(ax)
    colors = [to_rgba(lines[f"UAV {i}"].get_color()) for i in (1, 2, 3)]
    assert len(set(colors)) == 3
    assert to_rgba("tab:green") not in colors and to_rgba("tab:red") not in colors  # not the seen / not-seen colours
    bar = [a for a in fig.axes if a.get_ylabel() == "building height, m"]
    assert len(bar) == 1 and bar[0].get_ylim() == (0.0, 40.0)
    assert ax.collections[0].get_array().tolist() == [12.0, 40.0]
