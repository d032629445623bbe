"""Command line: ``gcs-planner``.  The only module that prints or exits.

Every deliberate error (:class:`~gcs_planner.errors.GcsPlannerError`) becomes a
message on stderr and exit status 2; no traceback for a user's mistake.
"""

from __future__ import annotations

__all__ = ["main"]

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from . import __version__
from .config import load_scenario
from .errors import GcsPlannerError
from .export import plot_scene, scene_geojson, write_geojson, write_qgc_plans, write_wpl_files
from .model import Plan, Scenario
from .plan_json import plan_to_json
from .planning.pipeline import build_plan

EXIT_OK = 0
EXIT_USAGE = 2


def _write_json(doc: dict[str, Any], target: str) -> None:
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    if target == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    path = Path(target)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise _CliError(f"{target}: cannot write the plan: {exc.strerror or exc}") from None


class _CliError(GcsPlannerError):
    """A problem with the command line itself (an unwritable output, say)."""


def _cmd_plan(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.config)
    seed = args.seed if args.seed is not None else scenario.planner.seed
    plan = build_plan(
        scenario.targets,
        scenario.vehicles,
        scenario,
        rng=np.random.default_rng(seed),
        clock=time.perf_counter,
    )
    doc = plan_to_json(plan, scenario)
    to_stdout = args.json == "-"
    console = Console(stderr=to_stdout)
    for w in doc["warnings"]:
        console.print(f"[yellow]warning:[/yellow] {w}", highlight=False)
    if args.json:
        _write_json(doc, args.json)
    written = _exports(args, scenario, plan)
    if not to_stdout:
        _print_plan_summary(console, doc, args.json)
    for path in written:
        console.print(f"wrote {path}", highlight=False)
    return EXIT_OK


def _exports(args: argparse.Namespace, scenario: Scenario, plan: Plan) -> list[Path]:
    """The files asked for with --qgc-plan, --wpl, --geojson and --plot."""
    written: list[Path] = []
    try:
        if args.qgc_plan:
            written += write_qgc_plans(args.qgc_plan, plan.missions, scenario.planner.flavour, scenario.origin)
        if args.wpl:
            written += write_wpl_files(args.wpl, plan.missions)
        if args.geojson:
            doc = scene_geojson(scenario, plan.tracks, plan.grouping, plan.circles, plan.transitions)
            written.append(write_geojson(args.geojson, doc))
        if args.plot:
            written.append(plot_scene(args.plot, scenario, plan.tracks, plan.grouping, plan.circles, plan.transitions))
    except OSError as exc:
        raise _CliError(f"{exc.filename or ''}: cannot write: {exc.strerror or exc}") from None
    return written


def _print_plan_summary(console: Console, doc: dict[str, Any], json_path: str | None) -> None:
    g = doc["grouping"]
    t = doc["targets"]
    console.print(
        f"[bold]{doc['name']}[/bold]: {t['inside']} targets inside the area ({t['outside']} outside), "
        f"{g['groups_made']} groups ({g['method']}), modularity Q = {doc['modularity']:.4f}",
        highlight=False,
    )
    circles = {c["group"]: c for c in doc["circles"]}
    vehicles: dict[int, list[str]] = {}
    for a in doc["assignments"]:
        vehicles.setdefault(a["group"], []).append(str(a["vehicle"]))
    joins = {t["vehicle"]: t["join_time_s"] for t in doc["transitions"]}
    table = Table(show_header=True, header_style="bold")
    for col in ("group", "targets", "centroid E, N (m)", "circle E, N (m)", "V", "V centroid", "vehicle", "join (s)"):
        table.add_column(col, justify="right")
    for gid in [g["id"] for g in doc["groups"]] or ([-1] if -1 in circles else []):
        grp = next((g for g in doc["groups"] if g["id"] == gid), None)
        c = circles.get(gid)
        vs = vehicles.get(gid, [])
        table.add_row(
            str(gid) if gid >= 0 else "(none)",
            str(grp["size"]) if grp else "0",
            f"{grp['centroid_m'][0]:.1f}, {grp['centroid_m'][1]:.1f}" if grp else "-",
            f"{c['center_m'][0]:.1f}, {c['center_m'][1]:.1f} {c['direction']}" if c else "-",
            f"{c['visibility']:.3f}" if c else "-",
            f"{c['visibility_centroid']:.3f}" if c else "-",
            ", ".join(vs) or "-",
            ", ".join(f"{joins[int(v)]:.0f}" for v in vs) or "-",
        )
    console.print(table)
    timing = ", ".join(f"{k} {v:.1f} ms" for k, v in doc["timing_ms"].items())
    console.print(f"timing: {timing}", highlight=False)
    if json_path:
        console.print(f"plan written to {json_path}", highlight=False)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs-planner",
        description="MAVLink ground-control mission planner: fixed-wing UAVs loitering for maximum "
        "visibility of moving ground targets in a city.",
    )
    parser.add_argument("--version", action="version", version=f"gcs-planner {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    plan = sub.add_parser("plan", help="run the planning pipeline once on a config and write the plan")
    plan.add_argument("config", metavar="CONFIG.yaml", help="mission config (see README, 'Config format')")
    plan.add_argument("--json", metavar="OUT.json", help="write the plan as JSON ('-' for stdout)")
    plan.add_argument("--seed", type=int, help="seed of the planner's randomness (default: planner.seed)")
    plan.add_argument("--qgc-plan", metavar="DIR", help="write one QGroundControl .plan file per vehicle into DIR")
    plan.add_argument("--wpl", metavar="DIR", help="write one 'QGC WPL 110' waypoint file per vehicle into DIR")
    plan.add_argument("--geojson", metavar="FILE", help="write buildings, targets, groups, circles and paths as GeoJSON")
    plan.add_argument("--plot", metavar="FILE.png", help="draw the scene (buildings, groups, circles, paths)")
    plan.set_defaults(func=_cmd_plan)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gcs-planner`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except GcsPlannerError as exc:
        print(f"gcs-planner: {exc}" if isinstance(exc, _CliError) else str(exc), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
