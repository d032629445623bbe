"""``gcs-planner demo``: the built-in SITL and the ground station on one machine.

The SITL runs in-process on loopback sockets (its MAVLink endpoint and its
GMTI feed, both UDP), paced at ``speedup`` times real time in a thread; the
daemon runs against it exactly as against real aircraft, with the
simulation's clock for its schedule.  Every simulated second the ground truth
is recorded together with the fraction of the targets inside the area that
some camera sees (line of sight, range and cone: README, "Camera model").
With ``camera.gimbal.model: slew`` (the default) each camera looks along the
boresight its SITL gimbal has reached under the daemon's pointing commands
(:mod:`sitl.gimbal`, :mod:`gcs_planner.planning.gimbal`; straight down until
the daemon commands it); with ``ideal`` along the ``camera.boresight``
policy's choice from what the ground station knows at that second, at once.
The caller hears of the progress (:class:`DemoProgress`:
the CLI's live table or a line a simulated minute); at the end a summary and a
plot of the paths are written.

This module and the Monte Carlo are the only parts of ``gcs_planner`` that
import ``sitl``.
"""

from __future__ import annotations

__all__ = ["DemoProgress", "DemoResult", "DemoVehicle", "run_demo"]

import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .daemon import Daemon, VehicleStatus
from ..config.runtime_config import RuntimeConfig
from ..scenario import Scenario
from ..planning.camera import judge_visible, point_cameras
from .mission_record import MissionRecord
from .runtime import build_daemon

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..planning.line_of_sight import LineOfSight

_log = logging.getLogger("gcs_planner.app.demo")


@dataclass(frozen=True, slots=True, kw_only=True)
class DemoVehicle:
    sysid: int
    path_km: float
    mode: str
    final_m: tuple[float, float]
    circle_distance_m: float | None


@dataclass(frozen=True, slots=True, kw_only=True)
class DemoProgress:
    """Where a running demo is, once per simulated second.

    Attributes
    ----------
    sim_s, total_s : float, s
        Simulated time so far, and the simulated time the demo runs for.
    wall_s : float, s
    visible_now : float or None
        The visible fraction in this second (None: no target inside the area).
    visible_mean : float or None
        Its mean over the seconds so far (None before the first).
    plans, uploads, tracks : int
    vehicles : tuple of VehicleStatus
        The daemon's status rows (the live table).
    warnings : tuple of str
        The current plan warnings.
    separation : tuple of str
        The pairs predicted to lose separation (``Daemon.separation_warnings()``).
    """

    sim_s: float
    total_s: float
    wall_s: float
    visible_now: float | None
    visible_mean: float | None
    plans: int
    uploads: int
    tracks: int
    vehicles: tuple[VehicleStatus, ...]
    warnings: tuple[str, ...]
    separation: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class DemoResult:
    sim_s: float
    wall_s: float
    plans: int
    uploads: int
    mean_visible: float
    min_visible: float
    last_minute_visible: float
    visible_per_s: tuple[float, ...]
    vehicles: tuple[DemoVehicle, ...]
    plot: Path
    summary: Path


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Sample:
    t_s: float
    uav_xyz: np.ndarray
    targets_xy: np.ndarray
    modes: tuple[str, ...]
    aims: np.ndarray  # (a, 2) the assigned group's centroid (centroid pointing), nan when unassigned
    known_xy: np.ndarray  # (k, 2) the ground station's tracks inside the area (max-coverage pointing)
    boresight: np.ndarray | None = None  # (a, 3) the boresights the SITL's gimbals reached (camera.gimbal.model slew)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_demo(
    scenario: Scenario,
    runtime: RuntimeConfig,
    *,
    minutes: float,
    speedup: float,
    out_dir: Path,
    should_stop: Callable[[], bool] = lambda: False,
    on_progress: Callable[[DemoProgress], None] | None = None,
    on_daemon: Callable[[Daemon], Callable[[], None] | None] | None = None,
    forward: Sequence[str] = (),
) -> DemoResult:
    """Fly the scenario for ``minutes`` of simulated time; returns the summary.

    ``runtime`` gives the SITL (``sitl``: start states, targets, GMTI) and the
    ground station's link, track and daemon settings.

    ``on_progress`` is called once per simulated second, between the daemon's
    steps (:class:`DemoProgress`).

    ``on_daemon`` is called once with the daemon when it is built (before the
    simulation starts); the callable it returns, if any, runs on the daemon's
    loop after every pass, after the second's sample (the web map's publisher).
    The daemon is closed again when ``on_daemon`` raises.

    ``forward``: ``--forward`` endpoints: another ground station sees the
    simulated fleet (:func:`~gcs_planner.app.runtime.build_daemon`).

    Raises
    ------
    SitlError, LinkError
        The simulator or a loopback socket cannot start.
    """
    from sitl.endpoints import open_endpoints  # noqa: PLC0415  (demo is the sanctioned user of sitl)
    from sitl.gmti import open_feed  # noqa: PLC0415
    from sitl.sim import Simulation, run  # noqa: PLC0415

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = Simulation(scenario, runtime.sitl, world=True, speedup=speedup)
    mav_port, feed_port = _free_port(), _free_port()
    open_endpoints(sim, listens=[f"udpin:127.0.0.1:{mav_port}"], layout="shared")
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    daemon = build_daemon(
        scenario,
        runtime,
        connect=[f"udpout:127.0.0.1:{mav_port}"],
        tracks=f"udpin:127.0.0.1:{feed_port}",
        plan_out=out_dir / "plans",
        clock=lambda: sim.now_s,
        record=MissionRecord(None),  # the simulated fleet is not the operator's: keep nothing
        forward=forward,
    )
    try:
        hook = on_daemon(daemon) if on_daemon is not None else None
    except BaseException:
        daemon.close(grace_s=0.0)
        sim.close()
        raise
    samples: list[_Sample] = []
    visible_list: list[float] = []  # per second with targets inside the area, as it is recorded
    sysids = sim.sysids()
    los = daemon.context.los
    end_s = 60.0 * minutes

    def record() -> None:
        if samples and sim.now_s < samples[-1].t_s + 1.0:
            return
        truth = sim.truth()
        aims = np.full((len(sysids), 2), np.nan)
        plan = daemon.plan
        if plan is not None and plan.assignment is not None:
            centroid = {g.id: g.centroid_m for g in plan.grouping.groups}
            for a in plan.assignment.assignments:
                if a.vehicle_id in sysids and a.group_id in centroid:
                    aims[sysids.index(a.vehicle_id)] = centroid[a.group_id]
        known = daemon.tracker.tracks(sim.now_s).positions_m
        known = known[scenario.area.contains(known)]
        reached = _reached_boresights(sim) if scenario.camera.gimbal.model == "slew" else None
        sample = _Sample(t_s=truth.time_s, uav_xyz=truth.aircraft_xyz_m, targets_xy=truth.target_xy_m, modes=truth.modes,
                         aims=aims, known_xy=known, boresight=reached)
        samples.append(sample)
        v = _sample_visible(sample, scenario, los)
        if v is not None:
            visible_list.append(v)
        if on_progress is not None:
            on_progress(DemoProgress(
                sim_s=sample.t_s, total_s=end_s, wall_s=time.monotonic() - t0, visible_now=v,
                visible_mean=float(np.mean(visible_list)) if visible_list else None, plans=daemon.plans,
                uploads=len(daemon.upload_times_s), tracks=daemon.track_count(), vehicles=tuple(daemon.status()),
                warnings=tuple(daemon.current_warnings()),
                separation=tuple(daemon.separation_warnings()),
            ))

    def step() -> None:
        record()
        if hook is not None:
            hook()

    stop = threading.Event()
    sim_thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": speedup, "stop": stop}, daemon=True)
    t0 = time.monotonic()
    sim_thread.start()
    try:
        # samples are taken in this thread, between the daemon's steps: its track table is never read mid-update
        daemon.run(lambda: should_stop() or sim.now_s >= end_s or not sim_thread.is_alive(), on_step=step)
    finally:
        stop.set()
        sim_thread.join(10.0)
        daemon.close(grace_s=1.0)
        sim.close()
    wall = time.monotonic() - t0
    visible = np.array(visible_list)
    vehicles = _vehicles(samples, sysids, daemon)
    plot = _plot(out_dir / "demo.png", scenario, samples, daemon, visible)
    summary = out_dir / "summary.json"
    last = visible[-60:] if len(visible) else np.zeros(1)
    result = DemoResult(
        sim_s=samples[-1].t_s if samples else 0.0,
        wall_s=wall,
        plans=daemon.plans,
        uploads=len(daemon.upload_times_s),
        mean_visible=float(np.mean(visible)) if len(visible) else 0.0,
        min_visible=float(np.min(visible)) if len(visible) else 0.0,
        last_minute_visible=float(np.mean(last)),
        visible_per_s=tuple(float(v) for v in visible),
        vehicles=vehicles,
        plot=plot,
        summary=summary,
    )
    summary.write_text(
        json.dumps(
            {
                "sim_s": result.sim_s,
                "wall_s": wall,
                "plans": result.plans,
                "uploads": result.uploads,
                "mean_visible": result.mean_visible,
                "min_visible": result.min_visible,
                "visible_per_s": list(result.visible_per_s),
                "vehicles": [{"sysid": v.sysid, "path_km": v.path_km, "mode": v.mode, "final_m": list(v.final_m),
                              "circle_distance_m": v.circle_distance_m} for v in vehicles],
            },
            indent=1,
        )
        + "\n",
        encoding="utf-8",
    )
    return result


def _reached_boresights(sim: object) -> np.ndarray:
    """(a, 3) ENU boresights the SITL's gimbal devices have reached now, one per aircraft (:mod:`sitl.gimbal`)."""
    psi = sim.state.psi_rad  # type: ignore[attr-defined]
    return np.array([srv.gimbal.boresight(90.0 - float(np.degrees(psi[i])))  # heading: clockwise from north
                     for i, srv in enumerate(sim.servers)])  # type: ignore[attr-defined]


def _sample_visible(s: _Sample, scenario: Scenario, los: LineOfSight) -> float | None:
    """One second's visible fraction (None: no target inside the area), judged as the Monte Carlo
    judges (:func:`judge_visible`) with the boresights the gimbals reached, or (``camera.gimbal.model:
    ideal``, no reached boresights) pointed at once as the Monte Carlo's ideal (:func:`point_cameras`)."""
    inside = scenario.area.contains(s.targets_xy)
    if not inside.any():
        return None
    if s.boresight is not None:
        bore = s.boresight
    else:
        # the ground station's picture: its tracks inside the area, and the plan's centroid of each
        # vehicle's group (NaN: unassigned, looks straight down)
        bore = point_cameras(s.uav_xyz, scenario.camera, los=los, area=scenario.area, picture_xy=s.known_xy, aims_xy=s.aims)
    return float(judge_visible(los, s.uav_xyz, bore, s.targets_xy[inside], scenario.camera).mean())


def _vehicles(samples: list[_Sample], sysids: list[int], daemon: object) -> tuple[DemoVehicle, ...]:
    if not samples:
        return ()
    xyz = np.stack([s.uav_xyz for s in samples])  # (T, a, 3)
    path = np.linalg.norm(np.diff(xyz[:, :, :2], axis=0), axis=2).sum(axis=0) / 1e3 if len(samples) > 1 else np.zeros(len(sysids))
    rows = []
    records = daemon.fleet.vehicles  # type: ignore[attr-defined]
    for i, sysid in enumerate(sysids):
        rec = records.get(sysid)
        dist = None
        if rec is not None and rec.circle is not None:
            dist = float(np.hypot(xyz[-1, i, 0] - rec.circle[0], xyz[-1, i, 1] - rec.circle[1]) - rec.circle[2])
        rows.append(DemoVehicle(sysid=sysid, path_km=float(path[i]), mode=samples[-1].modes[i],
                                final_m=(float(xyz[-1, i, 0]), float(xyz[-1, i, 1])), circle_distance_m=dist))
    return tuple(rows)


_TRAIL_S = 60.0  # the demo map shows the last minute of each path in colour (under a lap of a circle)
_GAP_S = 3.0  # a longer silence in the once-a-second record breaks the plotted lines


def _figure(scenario: Scenario, samples: list[_Sample], daemon: object, visible: np.ndarray | None = None) -> Figure:
    """The demo's figure: a map (buildings shaded by height, the final plan's
    loiter circles dashed black, each aircraft's last ``_TRAIL_S`` of flight in
    its colour over its whole path drawn faint, start and end markers, targets
    at the end) over a panel of the visible fraction against time."""
    from matplotlib import colormaps  # noqa: PLC0415  (matplotlib only when a plot is drawn)
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.collections import PolyCollection  # noqa: PLC0415
    from matplotlib.colors import ListedColormap  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415, F811
    from matplotlib.lines import Line2D  # noqa: PLC0415
    from matplotlib.patches import Circle  # noqa: PLC0415

    fig = Figure(figsize=(8.0, 11.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_v = fig.subplots(2, 1, height_ratios=[4.0, 1.0])
    a = scenario.area
    ax.plot([a.x_min_m, a.x_max_m, a.x_max_m, a.x_min_m, a.x_min_m], [a.y_min_m, a.y_min_m, a.y_max_m, a.y_max_m, a.y_min_m],
            "k:", lw=1.0, label="operational area")
    if scenario.buildings:
        heights = np.array([float(b.height_m) for b in scenario.buildings])
        greys = ListedColormap(colormaps["Greys"](np.linspace(0.2, 0.85, 256)))  # light to dark grey, never white or black
        coll = PolyCollection([np.asarray(b.footprint_m, float) for b in scenario.buildings], array=heights, cmap=greys,
                              edgecolors="0.3", linewidths=0.4, zorder=1)
        coll.set_clim(0.0, max(float(heights.max()), 1.0))
        ax.add_collection(coll)
        fig.colorbar(coll, ax=ax, label="building height, m", shrink=0.5, pad=0.01)
    plan = daemon.plan  # type: ignore[attr-defined]
    for n, c in enumerate(plan.circles if plan is not None else ()):
        # a wide pale band under the paths, dashed black edges: visible where the aircraft fly it
        ax.add_patch(Circle(c.center_m, c.radius_m, fill=False, ec=(0.0, 0.0, 0.0, 0.15), lw=9, zorder=4))
        ax.add_patch(Circle(c.center_m, c.radius_m, fill=False, ls=(0, (4, 4)), ec="k", lw=0.9, zorder=8,
                            label="loiter circle (final plan)" if n == 0 else None))
    if samples:
        end = samples[-1]
        ax.scatter(end.targets_xy[:, 0], end.targets_xy[:, 1], s=5, c="0.15", alpha=0.6, linewidths=0, zorder=3,
                   label="targets at the end")
        t = np.array([s.t_s for s in samples])
        xyz = _broken(t, np.stack([s.uav_xyz for s in samples]))  # no chords across gaps in the record
        recent = t >= t[-1] - _TRAIL_S
        cmap = colormaps["tab10"]
        for i in range(xyz.shape[1]):
            color = cmap(i % 10)
            ax.plot(xyz[:, i, 0], xyz[:, i, 1], color=color, lw=0.7, alpha=0.25, zorder=5)
            # narrower for each later aircraft: paths flown on one shared circle show as stripes
            lw = 2.0 + 1.2 * (xyz.shape[1] - 1 - i)
            ax.plot(xyz[recent, i, 0], xyz[recent, i, 1], color=color, lw=lw, zorder=6, label=f"UAV {i + 1}",
                    solid_capstyle="butt")
            ax.plot(samples[0].uav_xyz[i, 0], samples[0].uav_xyz[i, 1], marker="^", ms=8, color=color, mec="k", mew=0.6, zorder=7)
            ax.plot(end.uav_xyz[i, 0], end.uav_xyz[i, 1], marker="o", ms=8, color=color, mec="k", mew=0.6, zorder=7)
        trail = f"last {_TRAIL_S / 60:.0f} min" if t[-1] - t[0] > _TRAIL_S else "whole flight"
        ax.plot([], [], color="0.3", lw=2.0, label=f"path, {trail}")
        if t[-1] - t[0] > _TRAIL_S:
            ax.plot([], [], color="0.3", lw=0.7, alpha=0.35, label="path, earlier")
        ax.add_line(Line2D([], [], ls="", marker="^", ms=8, color="w", mec="k", label="start"))
        ax.add_line(Line2D([], [], ls="", marker="o", ms=8, color="w", mec="k", label=f"end (t = {t[-1]:.0f} s)"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_title(f"{scenario.name}: demo paths")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncols=3, fontsize=8, frameon=False)

    # the visible fraction, per second with targets inside the area (as _sample_visible computes it)
    t_vis = np.array([s.t_s for s in samples if scenario.area.contains(s.targets_xy).any()])
    v = np.asarray(visible if visible is not None else (), dtype=float)
    if len(v) and len(t_vis) == len(v):
        ax_v.plot(t_vis / 60.0, 100.0 * _broken(t_vis, v), color="tab:blue", lw=1.2, label="targets in view")
        ax_v.axhline(100.0 * float(v.mean()), color="tab:blue", ls="--", lw=0.8, label=f"mean {100 * v.mean():.1f}%")
        ax_v.set_xlim(t_vis[0] / 60.0, max(t_vis[-1] / 60.0, t_vis[0] / 60.0 + 1e-3))
        ax_v.legend(loc="lower right", fontsize=8)
    else:
        ax_v.text(0.5, 0.5, "no targets inside the area", ha="center", va="center", transform=ax_v.transAxes)
    ax_v.set_ylim(0, 100)
    ax_v.set_xlabel("time (min)")
    ax_v.set_ylabel("visible (%)")
    ax_v.set_title("targets inside the area that some camera sees", fontsize=10)
    ax_v.grid(alpha=0.3)
    return fig


def _broken(t_s: np.ndarray, values: np.ndarray, *, gap_s: float = _GAP_S) -> np.ndarray:
    """``values`` (float, first axis time) with NaN wherever the record skipped more than ``gap_s``
    after the previous sample, so a plotted line breaks there instead of drawing a straight chord."""
    out = np.array(values, dtype=float)
    if len(t_s) > 1:
        out[1:][np.diff(t_s) > gap_s] = np.nan
    return out


def _plot(path: Path, scenario: Scenario, samples: list[_Sample], daemon: object, visible: np.ndarray | None = None) -> Path:
    _figure(scenario, samples, daemon, visible).savefig(path, dpi=110)
    return path
