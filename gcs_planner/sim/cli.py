"""``gcs-planner montecarlo``: the closed-loop Monte Carlo of the paper's Figure 8 (terminal edge).

    gcs-planner montecarlo [CONFIG] --maps 100 --minutes 10 --seed 1 [--workers N]
                           [--scheduler tcp://HOST:8786] [--out DIR] [--quiet]
                           [--guidance mission|tree] [--buildings N] [--fov DEG]
                           [--gimbal slew|ideal] [--evasion-trigger none|nadir|camera]
                           [--sensor legacy|radar] [--aircraft N] [--targets N]
                           [--sweep KEY=V1,V2,... ...]

Writes (``DIR`` defaults to ``./montecarlo-out``) ``DIR/summary.json``, ``DIR/figure8.png`` and ``DIR/maps/map-NNN.{npz,json}``
(plus ``.png`` snapshots of the first maps); with ``--sweep``, ``DIR/sweep.json``, ``DIR/sweep.md`` and
``DIR/sweep.png`` instead (:mod:`.sweep`).
"""

from __future__ import annotations

__all__ = ["add_montecarlo_parser", "montecarlo_settings", "run_montecarlo", "run_settings", "run_sweep_to_directory",
           "run_to_directory"]

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.cli_args import OneLineParser, bounded_float, bounded_int, positive_float, seed
from gcs_planner.config.loader import load_config
from gcs_planner.errors import ConfigError, GcsPlannerError
from gcs_planner.config.runtime_config import Config, RuntimeConfig
from gcs_planner.scenario import Scenario

from .export import map_paths, summary_document, versions, write_map, write_summary
from .fleet import MAX_AIRCRAFT, spread_fleet
from .metrics import summarise
from .montecarlo import STAGES, MapResult
from .plots import plot_figure8, plot_snapshot, plot_sweep
from .runner import run_maps
from .settings import MonteCarloSettings, RandomCitySpec
from .sweep import MODES, SWEEP_KEYS, SweepAction, SweepRun, parse_sweep, run_sweep, sweep_cells, sweep_document, sweep_markdown

_DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "paper.yaml"
DEFAULT_OUT = "montecarlo-out"


def add_montecarlo_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``montecarlo`` sub-command to an ``argparse`` sub-parsers object."""
    p = subparsers.add_parser(
        "montecarlo",
        help="closed-loop Monte Carlo over random maps (the paper's Figure 8)",
        description="Fly the planner in closed loop over random cities with moving, evasive targets seen "
        "through a GMTI sensor, and report the proportion of targets inside the cameras' field of view.",
    )
    p.add_argument("config", nargs="?", default=None, help=f"scenario config (default {_DEFAULT_CONFIG.name})")
    p.add_argument("--maps", type=bounded_int(1), default=100, help="random maps (default 100)")
    p.add_argument("--minutes", type=positive_float(), default=10.0, help="simulated minutes per map (default 10)")
    p.add_argument("--seed", type=seed, default=1, help="run seed, a whole number >= 0 (default 1)")
    p.add_argument("--workers", type=bounded_int(1), default=None, help="local worker processes (default: the CPU count)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address, e.g. tcp://HOST:8786")
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT), metavar="DIR",
                   help=f"output directory (default ./{DEFAULT_OUT})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--guidance", choices=("mission", "tree"), default=None,
                   help="mission: fly the uploaded missions in AUTO (default); tree: the paper's tree law every dt")
    p.add_argument("--buildings", type=bounded_int(0), default=None, help="buildings per random city (default: the config's, else 40)")
    p.add_argument("--fov", type=bounded_float(0.0, 180.0), default=None, help="camera fov_deg, in (0, 180] (default: the config's)")
    p.add_argument("--gimbal", choices=("slew", "ideal"), default=None,
                   help="judge with the boresight the commanded gimbal reaches (slew) or the pointing's choice at once "
                   "(ideal); default: the config's camera.gimbal.model (slew)")
    p.add_argument("--evasion-trigger", choices=("none", "nadir", "camera"), default=None,
                   help="what makes evasive targets flee: the cameras as pointed (camera), cameras looking straight "
                   "down (nadir), or nothing (none: sitl.targets.evasion none, the targets only wander); default: "
                   "the config's sitl.targets (evasion hide, evasion_trigger camera)")
    p.add_argument("--sensor", choices=("legacy", "radar"), default=None,
                   help="the GMTI sensor the tracker reads: the stand-off radar (radar) or the legacy sensor with ids "
                   "and full velocities that sees through buildings (legacy); default: the config's sitl.gmti.model "
                   "(radar)")
    p.add_argument("--snapshots", type=bounded_int(0), default=3, help="maps with a PNG snapshot (default 3)")
    p.add_argument("--aircraft", type=bounded_int(1, MAX_AIRCRAFT), default=None, metavar="N",
                   help="fly N aircraft, ids and sysids 1..N, spread on the line of the config's vehicles at their spacing "
                   "(planner.groups follows N when the config has one group per aircraft); default: the config's")
    p.add_argument("--targets", type=bounded_int(1), default=None, metavar="N",
                   help="about N targets inside the area on average (default: the config's targets_random count, else 200)")
    p.add_argument("--sweep", type=parse_sweep, action=SweepAction, default=None, metavar="KEY=V1,V2,...",
                   help=f"repeatable: run every cell of the cross product, in paper mode (planner.preset: paper, guidance "
                   f"tree) and with the defaults (guidance mission) on the same maps, and write sweep.json, sweep.md and "
                   f"sweep.png; keys: {', '.join(SWEEP_KEYS)}")
    return p


def montecarlo_settings(args: argparse.Namespace, scenario: Scenario, runtime: RuntimeConfig) -> MonteCarloSettings:
    """The run's settings from the options (and the config's random city size, ``sitl:`` and ``daemon.circle_tolerance_m``)."""
    count = args.buildings
    if count is None:
        count = sum(1 for b in scenario.buildings if b.name.startswith("random[")) or RandomCitySpec().count
    sitl = runtime.sitl
    trigger = getattr(args, "evasion_trigger", None) or sitl.targets.evasion_trigger
    if trigger == "none":  # the targets only wander; the trigger recorded is the config's, unused
        sitl = replace(sitl, targets=replace(sitl.targets, evasion="none"))
        trigger = sitl.targets.evasion_trigger
    elif getattr(args, "evasion_trigger", None) is not None and sitl.targets.evasion == "none":
        sitl = replace(sitl, targets=replace(sitl.targets, evasion="hide"))  # a trigger asked for: the targets evade
    sensor = getattr(args, "sensor", None)
    if sensor is not None:
        sitl = replace(sitl, gmti=replace(sitl.gmti, model=sensor))
    return MonteCarloSettings(
        maps=args.maps,
        minutes=args.minutes,
        seed=args.seed,
        guidance=getattr(args, "guidance", None) or "mission",
        city=RandomCitySpec(count=count),
        targets_inside=getattr(args, "targets", None) or len(scenario.targets) or MonteCarloSettings().targets_inside,
        evasion_trigger=trigger,
        snapshots=args.snapshots,
        sitl=sitl,  # the run's trigger is evasion_trigger above (run_map puts it into the world's settings)
        circle_tolerance_m=runtime.daemon.circle_tolerance_m,
        tracker=runtime.tracks.tracker,
    )


def _config_record(path: Path, scenario: Scenario, settings: MonteCarloSettings) -> dict[str, Any]:
    p = scenario.planner
    return {
        "path": str(path),
        "name": scenario.name,
        "area": {"x_m": [scenario.area.x_min_m, scenario.area.x_max_m], "y_m": [scenario.area.y_min_m, scenario.area.y_max_m]},
        "camera": {"fov_deg": scenario.camera.fov_deg, "range_max_m": scenario.camera.range_max_m, "boresight": scenario.camera.boresight,
                   "gimbal": asdict(scenario.camera.gimbal)},
        "airframe": asdict(scenario.airframe),
        "vehicles": len(scenario.vehicles),
        "planner": {
            "groups": p.groups,
            "regroup_period_s": p.regroup_period_s,
            "grouping_refine": p.grouping.refine,
            "loiter_method": p.loiter.method,
            "transition_method": p.transition.method,
            "tree": {"n_s": p.transition.tree_branches, "dt_s": p.transition.tree_step_s, "N": p.transition.tree_horizon,
                     "alpha": p.transition.tree_alpha},
        },
        "sitl_targets": asdict(replace(settings.sitl.targets, evasion_trigger=settings.evasion_trigger)),  # as the world ran
        "sitl_gmti": asdict(settings.sitl.gmti),
        # the run's own settings (the SITL's are above, as they always were)
        "montecarlo": {k: v for k, v in asdict(settings).items() if k not in ("sitl", "circle_tolerance_m")},
    }


def run_to_directory(
    scenario: Scenario,
    settings: MonteCarloSettings,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    config_path: Path = _DEFAULT_CONFIG,
    quiet: bool = True,
) -> dict[str, Any]:
    """Run the maps and write every file; returns the summary document."""
    out = Path(out)
    (out / "maps").mkdir(parents=True, exist_ok=True)

    def write(r: MapResult) -> None:
        write_map(out, r)
        if r.snapshot is not None:
            plot_snapshot(r.snapshot, map_paths(out, r.index)[2], title=f"map {r.index:03d}, t = {r.t_s[-1] / 60:.0f} min, "
                          f"{100 * r.mean:.1f}% seen on average")

    t0 = time.perf_counter()
    with _progress(settings.maps, quiet) as tick:
        def step(r: MapResult) -> None:
            write(r)
            tick(r)

        results = run_maps(scenario, settings, workers=workers, scheduler=scheduler, on_result=step)
    wall = time.perf_counter() - t0
    summary = summarise(results[0].t_s, np.stack([r.fraction for r in results]))
    doc = summary_document(summary, results, config=_config_record(config_path, scenario, settings), wall_s=wall,
                           extra={"guidance": settings.guidance, "stages": list(STAGES)})
    write_summary(out, doc)
    evasion = "no evasion" if settings.sitl.targets.evasion == "none" else f"evasion {settings.evasion_trigger}"
    plot_figure8(summary, out / "figure8.png", title=f"{len(results)} maps, {len(scenario.vehicles)} aircraft, about "
                 f"{settings.targets_inside} targets inside, guidance {settings.guidance}, {settings.city.count} buildings,\n"
                 f"fov {scenario.camera.fov_deg:g} deg, gimbal {scenario.camera.gimbal.model}, {evasion}, "
                 f"{settings.sitl.gmti.model} GMTI sensor, tracker")
    return doc


@contextmanager
def _progress(total: int, quiet: bool) -> Iterator[Callable[[MapResult], None]]:
    """A progress bar over ``total`` maps (none when ``quiet``): yields the call to make with each map's result."""
    if quiet:
        yield lambda r: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(
        TextColumn("maps"), BarColumn(), MofNCompleteColumn(), TextColumn("mean {task.fields[mean]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), transient=False,
    ) as bar:
        task = bar.add_task("maps", total=total, mean="-")
        means: list[float] = []

        def step(r: MapResult) -> None:
            means.append(r.mean)
            bar.update(task, advance=1, mean=f"{100 * float(np.nanmean(means)):.1f}%")

        yield step


def run_settings(args: argparse.Namespace, config: Config) -> tuple[Scenario, MonteCarloSettings]:
    """The scenario and settings one run flies: the config with the options (``--fov``, ``--gimbal``, ``--aircraft``,
    ``--targets``, ``--buildings``, ``--evasion-trigger``, ``--sensor``, ``--guidance``) applied."""
    scenario = config.scenario
    fov = getattr(args, "fov", None)
    if fov is not None:
        if not 0 < fov <= 180:
            raise GcsPlannerError(f"--fov {fov:g}: must be in (0, 180]")
        scenario = replace(scenario, camera=replace(scenario.camera, fov_deg=fov))
    if getattr(args, "gimbal", None) is not None:
        cam = scenario.camera
        scenario = replace(scenario, camera=replace(cam, gimbal=replace(cam.gimbal, model=args.gimbal)))
    if getattr(args, "aircraft", None) is not None:
        scenario = spread_fleet(scenario, args.aircraft)
    return scenario, montecarlo_settings(args, scenario, config.runtime)


def _sweep_runs(args: argparse.Namespace, sweeps: Sequence[tuple[str, Sequence[Any]]], config: Config,
                paper: Config) -> list[SweepRun]:
    """Every cell in both modes (paper mode from ``paper``, the defaults from ``config``)."""
    for key, _ in sweeps:
        option = SWEEP_KEYS[key][0]
        if getattr(args, option, None) is not None:
            raise GcsPlannerError(f"--sweep {key} and --{option.replace('_', '-')} both given: sweep it or set it, not both")
    if getattr(args, "guidance", None) is not None:
        raise GcsPlannerError("--sweep runs every cell with both guidances (paper mode: tree, defaults: mission): "
                              "leave out --guidance")
    runs = []
    for values in sweep_cells(sweeps):
        for mode, guidance in MODES.items():
            ns = argparse.Namespace(**{**vars(args), **{SWEEP_KEYS[k][0]: v for k, v in values.items()},
                                       "guidance": guidance, "snapshots": 0})
            scenario, settings = run_settings(ns, paper if mode == "paper" else config)
            runs.append(SweepRun(values=values, mode=mode, scenario=scenario, settings=settings))
    return runs


def run_sweep_to_directory(
    args: argparse.Namespace, config: Config, paper: Config, out: Path, *, config_path: Path = _DEFAULT_CONFIG,
) -> dict[str, Any]:
    """Run a sweep (``args.sweep``) and write ``sweep.json``, ``sweep.md`` and ``sweep.png``; returns the document."""
    runs = _sweep_runs(args, args.sweep, config, paper)
    out = Path(out)
    t0 = time.perf_counter()
    with _progress(sum(r.settings.maps for r in runs), args.quiet) as tick:
        results = run_sweep(runs, workers=args.workers, scheduler=args.scheduler, on_result=tick)
    doc = sweep_document(args.sweep, runs, results, config=str(config_path), wall_s=time.perf_counter() - t0,
                         versions=versions())
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        (out / "sweep.md").write_text(sweep_markdown(doc), encoding="utf-8")
        plot_sweep(doc, out / "sweep.png")
    except OSError as exc:
        raise GcsPlannerError(f"cannot write the sweep into {out}: {exc}") from exc
    return doc


def run_montecarlo(args: argparse.Namespace) -> int:
    """Run ``gcs-planner montecarlo``; returns the exit status (0, or 2 for a user's mistake)."""
    path = Path(args.config) if args.config else _DEFAULT_CONFIG
    try:
        config = load_config(path, require_vehicles=True)
        if not (args.maps >= 1 and math.isfinite(args.minutes) and args.minutes > 0):  # also when called without the parser
            raise GcsPlannerError("--maps must be at least 1 and --minutes positive")
        if getattr(args, "sweep", None):
            paper = load_config(path, require_vehicles=True, paper_mode=True)
            doc = run_sweep_to_directory(args, config, paper, args.out, config_path=path)
        else:
            scenario, settings = run_settings(args, config)
            doc = run_to_directory(scenario, settings, args.out, workers=args.workers, scheduler=args.scheduler,
                                   config_path=path, quiet=args.quiet)
    except ConfigError as exc:
        for line in str(exc).splitlines():
            print(line, file=sys.stderr)
        return 2
    except (GcsPlannerError, OSError) as exc:
        print(f"gcs-planner montecarlo: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "sweep", None):
        print(sweep_markdown(doc), end="")
        print(f"{len(doc['cells']) // 2} cells x 2 modes x {args.maps} maps x {args.minutes:g} min in {doc['wall_s']:.0f} s; "
              f"wrote {args.out}/sweep.json, sweep.md and sweep.png")
        return 0
    print(
        f"{args.maps} maps x {args.minutes:g} min ({settings.guidance}, gimbal {scenario.camera.gimbal.model}): mean {100 * doc['mean']:.1f}%, "
        f"3-sigma lower bound {100 * doc['lower_3sigma']:.1f}% (paper: 80% / 50%), "
        f"built-up {100 * doc['built_fraction']['mean']:.1f}%, {doc['wall_s']:.0f} s; wrote {args.out}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (until ``gcs-planner`` has the sub-command)."""
    parser = OneLineParser(prog="gcs-planner")
    sub = parser.add_subparsers(dest="command", required=True)
    add_montecarlo_parser(sub)
    return run_montecarlo(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
