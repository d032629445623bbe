"""``gcs-planner demo``: the built-in SITL and the ground station on one machine.

The SITL runs in-process on loopback sockets (its MAVLink endpoint and its
GMTI feed, both UDP), paced at ``speedup`` times real time in a thread; the
daemon runs against it exactly as against real aircraft, with the
simulation's clock for its schedule.  Every simulated second the ground truth
is recorded; at the end the fraction of the targets inside the area that some
camera sees (line of sight, range and cone, with the cameras pointed by the
``camera.boresight`` policy at what the ground station knows: README,
"Camera model") is computed from it, and a plot of the paths is written.

This module and the Monte Carlo are the only parts of ``gcs_planner`` that
import ``sitl``.
"""

from __future__ import annotations

__all__ = ["DemoResult", "DemoVehicle", "run_demo"]

import json
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .model import Scenario
from .planning.visibility import boresight_max_coverage, boresight_towards, camera_visible
from .runtime import build_daemon

_log = logging.getLogger("gcs_planner.demo")


@dataclass(frozen=True, slots=True, kw_only=True)
class DemoVehicle:
    sysid: int
    path_km: float
    mode: str
    final_m: tuple[float, float]
    circle_distance_m: float | None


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


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_demo(
    scenario: Scenario,
    *,
    minutes: float,
    speedup: float,
    out_dir: Path,
    should_stop: Callable[[], bool] = lambda: False,
) -> DemoResult:
    """Fly the scenario for ``minutes`` of simulated time; returns the summary.

    Raises
    ------
    SitlError, LinkError
        The simulator or a loopback socket cannot start.
    """
    from sitl.endpoints import open_endpoints  # noqa: PLC0415  (demo is the sanctioned user of sitl)
    from sitl.gmti import open_feed  # noqa: PLC0415
    from sitl.sim import Simulation, run  # noqa: PLC0415

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = Simulation(scenario, scenario.sitl, world=True, speedup=speedup)
    mav_port, feed_port = _free_port(), _free_port()
    open_endpoints(sim, listens=[f"udpin:127.0.0.1:{mav_port}"], layout="shared")
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    daemon = build_daemon(
        scenario,
        connect=[f"udpout:127.0.0.1:{mav_port}"],
        tracks=f"udpin:127.0.0.1:{feed_port}",
        plan_out=out_dir / "plans",
        clock=lambda: sim.now_s,
    )
    samples: list[_Sample] = []
    sysids = sim.sysids()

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
        known = daemon.table.tracks(sim.now_s).positions_m
        known = known[scenario.area.contains(known)]
        samples.append(_Sample(t_s=truth.time_s, uav_xyz=truth.aircraft_xyz_m, targets_xy=truth.target_xy_m, modes=truth.modes,
                               aims=aims, known_xy=known))

    stop = threading.Event()
    sim_thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": speedup, "stop": stop}, daemon=True)
    t0 = time.monotonic()
    sim_thread.start()
    end_s = 60.0 * minutes
    try:
        # samples are taken in this thread, between the daemon's steps: its track table is never read mid-update
        daemon.run(lambda: should_stop() or sim.now_s >= end_s or not sim_thread.is_alive(), on_step=record)
    finally:
        stop.set()
        sim_thread.join(10.0)
        daemon.shutdown(grace_s=1.0)
        daemon.fleet.close()
        if daemon.source is not None:
            daemon.source.close()
        sim.close()
    wall = time.monotonic() - t0
    visible = _visible_fraction(samples, scenario, daemon)
    vehicles = _vehicles(samples, sysids, daemon)
    plot = _plot(out_dir / "demo.png", scenario, samples, daemon)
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


def _visible_fraction(samples: list[_Sample], scenario: Scenario, daemon: object) -> np.ndarray:
    """Per second: targets inside the area that any camera sees / targets inside the area."""
    los = daemon.context.los  # type: ignore[attr-defined]
    out = []
    for s in samples:
        inside = scenario.area.contains(s.targets_xy)
        n = int(inside.sum())
        if n == 0:
            continue
        tgt = np.column_stack([s.targets_xy[inside], np.zeros(n)])
        if scenario.camera.boresight == "max_coverage" and len(s.known_xy):
            known = np.column_stack([s.known_xy, np.zeros(len(s.known_xy))])
            bore = boresight_max_coverage(s.uav_xyz, known, scenario.camera, los=los, joint=True)
        else:
            aim = np.where(np.isnan(s.aims), s.uav_xyz[:, :2], s.aims)  # unassigned: look straight down
            bore = boresight_towards(s.uav_xyz, np.column_stack([aim, np.zeros(len(aim))]))
        seen = camera_visible(los, s.uav_xyz, bore, tgt, scenario.camera).any(axis=0)
        out.append(seen.mean())
    return np.array(out)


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


def _plot(path: Path, scenario: Scenario, samples: list[_Sample], daemon: object) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415
    from matplotlib.patches import Circle, Polygon  # noqa: PLC0415

    fig = Figure(figsize=(7, 8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    a = scenario.area
    ax.plot([a.x_min_m, a.x_max_m, a.x_max_m, a.x_min_m, a.x_min_m], [a.y_min_m, a.y_min_m, a.y_max_m, a.y_max_m, a.y_min_m], "k:", lw=0.8)
    for b in scenario.buildings:
        ax.add_patch(Polygon(b.footprint_m, closed=True, fc="0.6", ec="0.3", lw=0.5))
    if samples:
        ax.scatter(samples[-1].targets_xy[:, 0], samples[-1].targets_xy[:, 1], s=4, c="tab:red", label="targets (end)")
        xyz = np.stack([s.uav_xyz for s in samples])
        for i in range(xyz.shape[1]):
            ax.plot(xyz[:, i, 0], xyz[:, i, 1], lw=1.0, label=f"UAV {i + 1}")
    plan = daemon.plan  # type: ignore[attr-defined]
    if plan is not None:
        for c in plan.circles:
            ax.add_patch(Circle(c.center_m, c.radius_m, fill=False, ls="--", ec="k", lw=0.8))
    ax.set_aspect("equal")
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_title(f"{scenario.name}: demo paths")
    ax.legend(loc="upper right", fontsize=7)
    fig.savefig(path, dpi=110)
    return path
