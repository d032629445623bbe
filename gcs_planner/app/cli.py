"""Command line: ``gcs-planner``.  The only module that prints or exits.

Every deliberate error (:class:`~gcs_planner.errors.GcsPlannerError`) becomes a
message on stderr and exit status 2; no traceback for a user's mistake.
"""

from __future__ import annotations

__all__ = ["main"]

import argparse
import gc
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from .. import __version__
from ..cli_args import OneLineParser, bounded_int, positive_float, seed
from ..blas import single_blas_thread
from ..config.loader import load_config, load_scenario
from ..errors import GcsPlannerError
from ..exports.geojson import scene_geojson, write_geojson
from ..exports.missions import write_qgc_plans, write_wpl_files
from ..exports.plots import plot_scene
from ..model import Plan
from ..scenario import Scenario
from ..exports.plan_json import plan_to_json
from ..planning.layout import SHARED_GROUP
from ..planning.pipeline import build_plan
from .runtime import build_daemon, make_clock
from .terminal import make_console, setup_logging, status_table
from ..text import group_label, num, nums

_DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "paper.yaml"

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
    if scenario.planner.loiter.report_paper is None:  # a plan read by a person compares with the paper's method
        planner = scenario.planner
        scenario = replace(scenario, planner=replace(planner, loiter=replace(planner.loiter, report_paper=True)))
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
    console = make_console(stderr=to_stdout)
    for w in doc["warnings"]:
        console.print(f"[yellow]warning:[/yellow] {w}", highlight=False)
    if args.json:
        _write_json(doc, args.json)
    written = _exports(args, scenario, plan)
    _print_plan_summary(console, doc, None if to_stdout else args.json)  # on stderr with --json -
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
            assigned = plan.assignment.assignments if plan.assignment is not None else None
            written.append(plot_scene(args.plot, scenario, plan.tracks, plan.grouping, plan.circles, plan.transitions,
                                      assignments=assigned))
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
    alts = {a["vehicle"]: a.get("altitude_m") for a in doc["assignments"]}
    table = Table(show_header=True, header_style="bold")
    for col in ("group", "targets", "centroid E, N (m)", "circle E, N, radius (m)", "V", "V centroid", "vehicle", "alt (m)",
                "join (s)"):
        table.add_column(col, justify="right")
    shared = doc.get("layout") == "shared"
    rows = [g["id"] for g in doc["groups"]] + [gid for gid in circles if gid < 0]
    for gid in rows:
        grp = next((g for g in doc["groups"] if g["id"] == gid), None)
        c = None if (shared and gid >= 0) else circles.get(gid)
        vs = vehicles.get(gid, [])
        table.add_row(
            group_label(gid),
            str(grp["size"]) if grp else (str(t["inside"]) if gid == SHARED_GROUP else "0"),
            nums(grp["centroid_m"], ".1f") if grp else "-",
            f"{nums(c['center_m'], '.1f')}, {num(c['radius_m'])} {c['direction']}" if c else "-",
            f"{c['visibility']:.3f}" if c else "-",
            f"{c['visibility_centroid']:.3f}" if c else "-",
            ", ".join(vs) or "-",
            ", ".join("-" if alts.get(int(v)) is None else num(alts[int(v)]) for v in vs) or "-",
            ", ".join(f"{joins[int(v)]:.0f}" for v in vs) or "-",
        )
    console.print(table)
    if shared:
        console.print("layout: shared, every vehicle on one circle, evenly spaced (V is the fleet's visibility F)",
                      highlight=False)
    sep = doc.get("separation")
    if sep and sep["pairs"]:
        closest = min(sep["pairs"], key=lambda p: p["closest_m"])
        starting = sum(1 for p in sep["pairs"] if p["initial_loss_s"])
        console.print(
            f"separation over the next {num(sep['horizon_s'])} s: "
            f"{'no conflict' if sep['separated'] else 'CONFLICT (see the warnings)'}"
            f"{f', {starting} pair(s) start inside the minima and separate' if starting else ''}; closest "
            f"{num(closest['closest_m'])} m (vehicles {closest['vehicles'][0]} and {closest['vehicles'][1]}, at "
            f"{num(closest['closest_at_s'])} s)",
            highlight=False,
        )
    timing = ", ".join(f"{k} {v:.1f} ms" for k, v in doc["timing_ms"].items())
    console.print(f"timing: {timing}", highlight=False)
    if json_path:
        console.print(f"plan written to {json_path}", highlight=False)


def _add_run_options(p: argparse.ArgumentParser, *, required: bool) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="CONN", required=required,
                   help="MAVLink link: udp:HOST:PORT (listen), udpin:, udpout:, tcp:HOST:PORT, tcpin:, or a serial "
                   "device /dev/ttyUSB0,57600; repeat for one link per aircraft")
    p.add_argument("--tracks", metavar="SRC", help="GMTI feed: udpin:HOST:PORT (e.g. udpin:127.0.0.1:4607), tcp:HOST:PORT, tcpin:HOST:PORT or file:recorded.jsonl")
    p.add_argument("--config", metavar="CONFIG.yaml", help="mission config (city, airframe, camera, planner)")
    p.add_argument("--takeoff", action="store_true", help="arm aircraft found on the ground and take off (default: leave them alone)")
    p.add_argument("--plan-out", metavar="DIR", help="write every plan's JSON into DIR")
    p.add_argument("--tlog", metavar="FILE", help="record all MAVLink traffic as a telemetry log (MAVProxy, Mission Planner)")
    p.add_argument("--json-log", action="store_true", help="structured JSON-lines log on stderr instead of the live table")
    p.add_argument("--sysid", type=bounded_int(1, 255), help="our MAVLink system id, 1-255 (default link.sysid, 255)")
    p.add_argument("--duration", type=positive_float(), metavar="S", help="stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--clock", choices=("wall", "feed"), default=None,
                   help="the clock of plans and track ages: wall time (default) or the track feed's record times "
                   "(follows a simulator exactly, at whatever speed it runs)")
    p.add_argument("--speedup", type=positive_float(), metavar="K", default=None,
                   help="the planning clock runs K times wall time (for a simulator run with --speedup K); with "
                   "--clock feed, its rate between feed records (default 1)")
    p.add_argument("--forward", action="append", default=[], metavar="SPEC",
                   help="also show the aircraft to another ground station and let it talk to them: udp:HOST:PORT "
                   "(QGroundControl listens on udp:127.0.0.1:14550) or tcpin:HOST:PORT (listen); repeatable")
    p.add_argument("-v", "--verbose", action="count", default=0)
    _add_web_options(p)


def _add_web_options(p: argparse.ArgumentParser) -> None:
    """``--web [HOST:PORT]``, ``--web-token FILE``, ``--web-control`` (README, "Live web map")."""
    p.add_argument("--web", nargs="?", const="127.0.0.1:8080", default=None, metavar="HOST:PORT",
                   help="serve the live map at HOST:PORT (default 127.0.0.1:8080; port 0: any free port)")
    p.add_argument("--web-token", metavar="FILE", help="the file holding the web map's token (default: a generated "
                   "one when a token is needed: a non-loopback address or --web-control)")
    p.add_argument("--web-control", action="store_true", help="let the page pause and resume planning, set aircraft "
                   "aside and exclude tracks (a token is required)")


def _open_web(args: argparse.Namespace) -> Any:
    """The web map of ``--web``, bound (None without it); a generated token is printed once, on stderr."""
    if args.web is None:
        if args.web_token or args.web_control:
            raise _CliError("--web-token and --web-control need --web [HOST:PORT]")
        return None
    from .web_map import open_web_map  # noqa: PLC0415  (aiohttp only with --web)

    web = open_web_map(address=args.web, token_file=args.web_token, control=args.web_control)
    if web.generated:
        print(f"gcs-planner: web map token (shown once): {web.server.token}\ngcs-planner: open {web.url}", file=sys.stderr)
    return web


def _build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="gcs-planner",
        description="MAVLink ground-control mission planner: fixed-wing UAVs loitering for maximum "
        "visibility of moving ground targets in a city.",
    )
    parser.add_argument("--version", action="version", version=f"gcs-planner {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    plan = sub.add_parser("plan", help="run the planning pipeline once on a config and write the plan")
    plan.add_argument("config", metavar="CONFIG.yaml", help="mission config (see README, 'Config format')")
    plan.add_argument("--json", metavar="OUT.json", help="write the plan as JSON ('-' for stdout)")
    plan.add_argument("--seed", type=seed, help="seed of the planner's randomness, >= 0 (default: planner.seed)")
    plan.add_argument("--qgc-plan", metavar="DIR", help="write one QGroundControl .plan file per vehicle into DIR")
    plan.add_argument("--wpl", metavar="DIR", help="write one 'QGC WPL 110' waypoint file per vehicle into DIR")
    plan.add_argument("--geojson", metavar="FILE", help="write buildings, targets, groups, circles and paths as GeoJSON")
    plan.add_argument("--plot", metavar="FILE.png", help="draw the scene (buildings, groups, circles, paths)")
    plan.set_defaults(func=_cmd_plan)

    run = sub.add_parser("run", help="the ground station: track targets with real aircraft (same as the short form)")
    _add_run_options(run, required=True)
    run.set_defaults(func=_cmd_run)

    setup = sub.add_parser("setup-signing", help="install the MAVLink 2 signing key on the aircraft (SETUP_SIGNING)")
    setup.add_argument("--connect", action="append", default=[], metavar="CONN", required=True,
                       help="a link to the aircraft, as for the ground station (repeat for more); send it over a link "
                       "nobody else hears: the key travels in clear")
    setup.add_argument("--config", metavar="CONFIG.yaml", help="the key is this config's link.signing_key (and our "
                       "system id its link.sysid)")
    setup.add_argument("--key", metavar="KEY", help="the key instead: a file holding its 64 hex characters (or the "
                       "characters themselves, which other users can then read in the process list)")
    setup.add_argument("--sysid", type=bounded_int(1, 255), help="our MAVLink system id, 1-255 (default link.sysid, 255)")
    setup.add_argument("--timeout", type=positive_float(), metavar="S", default=10.0,
                       help="wait at most S seconds for the aircraft and their signed messages (default 10)")
    setup.add_argument("-v", "--verbose", action="count", default=0)
    setup.set_defaults(func=_cmd_setup_signing)

    demo = sub.add_parser("demo", help="the whole loop on this machine: built-in SITL + the ground station")
    demo.add_argument("--config", default=str(_DEFAULT_CONFIG), metavar="CONFIG.yaml", help="default: configs/paper.yaml")
    demo.add_argument("--minutes", type=positive_float(), default=10.0, help="simulated minutes (default 10)")
    demo.add_argument("--speedup", type=positive_float(), default=20.0, help="simulated seconds per wall second (default 20)")
    demo.add_argument("--out", default="demo-out", metavar="DIR", help="summary, plot and plans (default ./demo-out)")
    demo.add_argument("--json-log", action="store_true", help="structured JSON-lines log on stderr")
    demo.add_argument("--forward", action="append", default=[], metavar="SPEC",
                      help="show the simulated fleet to another ground station: udp:HOST:PORT or tcpin:HOST:PORT")
    demo.add_argument("-v", "--verbose", action="count", default=0)
    _add_web_options(demo)
    demo.set_defaults(func=_cmd_demo)

    from ..sim.cli import add_montecarlo_parser, run_montecarlo  # noqa: PLC0415  (keeps the CLI's import light)

    mc = add_montecarlo_parser(sub)
    mc.set_defaults(func=run_montecarlo)

    # the short form: gcs-planner --connect ... --tracks ... --config ...
    _add_run_options(parser, required=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gcs-planner`` console script."""
    single_blas_thread()
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        if getattr(args, "connect", None):
            args.func = _cmd_run
        else:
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
    finally:
        if argv is None:  # the console script, about to exit: skip the interpreter's final collection of
            gc.freeze()  # the planner's objects (3-5 s after "stopped" on a loaded 2-core machine; 0.1 s so)


def _stop_flag() -> tuple[threading.Event, Callable[[], None]]:
    """SIGINT and SIGTERM set the flag; returns it and a restore function."""
    stop = threading.Event()
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, frame: object) -> None:
        stop.set()

    for s in old:
        signal.signal(s, handler)

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return stop, restore


def _cmd_run(args: argparse.Namespace) -> int:
    if not args.config:
        raise _CliError("--config CONFIG.yaml is required (the city, airframe, camera and planner settings)")
    speedup = 1.0 if args.speedup is None else args.speedup
    clock_kind = args.clock or "wall"
    if clock_kind == "feed" and not args.tracks:
        raise _CliError("--clock feed needs a track feed (--tracks)")
    web = _open_web(args)
    try:
        return _run_daemon(args, web, speedup, clock_kind)
    finally:
        if web is not None:
            web.stop()


def _run_daemon(args: argparse.Namespace, web: Any, speedup: float, clock_kind: str) -> int:
    config = load_config(args.config)
    live = sys.stdout.isatty() and not args.json_log
    console = make_console() if live else None
    setup_logging(json_lines=args.json_log, console=console, verbose=args.verbose)
    daemon = build_daemon(
        config.scenario,
        config.runtime,
        connect=args.connect,
        tracks=args.tracks,
        takeoff=args.takeoff,
        plan_out=args.plan_out,
        tlog=args.tlog,
        sysid=args.sysid,
        clock=make_clock(clock_kind, speedup=speedup),
        forward=args.forward,
    )
    if web is not None:
        web.attach(daemon, source="daemon", tile_url=config.runtime.web.tile_url)
    stop, restore = _stop_flag()
    end = time.monotonic() + args.duration if args.duration else math.inf
    log = logging.getLogger("gcs_planner.app.daemon")
    log.info("ground station up: %d link(s), %s, clock: %s", len(daemon.fleet.links),
             f"tracks from {args.tracks}" if args.tracks else "no track feed (--tracks): planning for no targets",
             {"wall": "wall time", "feed": "the track feed's times"}[clock_kind] + (f" x{speedup:g}" if speedup != 1 else ""))
    try:
        if console is not None:
            with Live(console=console, refresh_per_second=2, transient=False) as view:
                def show() -> None:
                    view.update(status_table(daemon.status(), tracks=daemon.track_count(), plans=daemon.plans,
                                             warnings=daemon.current_warnings(),
                                             separation=daemon.separation_warnings(),
                                             planning=daemon.planning_note()))

                daemon.run(lambda: stop.is_set() or time.monotonic() >= end, on_step=_with_web(web, _every(0.5, show)))
        else:
            def log_status() -> None:
                for r in daemon.status():
                    log.info("sys %d %s %s %s group %s last upload: %s; camera: %s", r.sysid, r.mode,
                             "LOST" if r.lost else ("operator" if r.control == "operator" else "ok"),
                             "no fix" if r.position_m is None else nums(r.position_m, sep=","),
                             "-" if r.group is None else group_label(r.group), r.last_upload or "-", r.camera or "-",
                             extra={"fields": {"event": "status", "sysid": r.sysid, "mode": r.mode, "lost": r.lost,
                                               "position_m": r.position_m, "group": r.group, "last_upload": r.last_upload,
                                               "camera_method": r.camera_method, "camera": r.camera,
                                               "control": r.control}})

            daemon.run(lambda: stop.is_set() or time.monotonic() >= end, on_step=_with_web(web, _every(10.0, log_status)))
            log_status()  # and each aircraft's state at the end
    finally:
        daemon.close()
        restore()
    log.info("stopped: %s", json.dumps(daemon.summary()))
    return EXIT_OK


_LOOPBACK_PREFIXES = ("udp:127.", "udpin:127.", "udpout:127.", "tcp:127.", "tcpin:127.", "udp:localhost:",
                      "udpin:localhost:", "udpout:localhost:", "tcp:localhost:", "tcpin:localhost:")


def _cmd_setup_signing(args: argparse.Namespace) -> int:
    """Install the signing key on every aircraft heard (README, "MAVLink 2 signing"); exit 1 if one did not take it."""
    from ..mavlink.link import PymavlinkLink  # noqa: PLC0415  (sockets: only here)
    from ..mavlink.signing import load_key  # noqa: PLC0415
    from ..mavlink.signing_setup import install_key  # noqa: PLC0415

    if bool(args.config) == bool(args.key):
        raise _CliError("setup-signing: give the key with exactly one of --config CONFIG.yaml (its link.signing_key) "
                        "or --key KEY")
    own = args.sysid
    if args.config:
        link_settings = load_config(args.config).runtime.link
        if link_settings.signing_key is None:
            raise _CliError(f"setup-signing: {args.config} has no link.signing_key (64 hex characters or a key file)")
        key = load_key(link_settings.signing_key.reveal())
        own = own if own is not None else link_settings.sysid
    else:
        key = load_key(args.key)
    own = own if own is not None else 255
    setup_logging(json_lines=False, console=None, verbose=args.verbose)
    log = logging.getLogger("gcs_planner.app.setup_signing")
    links: list[PymavlinkLink] = []
    try:
        for spec in args.connect:
            try:
                links.append(PymavlinkLink(spec, source_system=own, source_component=190))
            except GcsPlannerError as exc:
                raise _CliError(f"--connect {exc}") from None
            if not spec.startswith(_LOOPBACK_PREFIXES):
                log.warning("%s: SETUP_SIGNING carries the key in clear: send it over a link nobody else hears "
                            "(a USB cable), never over a radio", spec)
        results = install_key(links, key, timeout_s=args.timeout)
    finally:
        for link in links:
            link.close()
    for r in results:
        who = f"sys {r.sysid}" if r.sysid else "no aircraft"
        print(f"{r.link}: {who}: {r.detail}")
    ok = bool(results) and all(r.installed for r in results)
    if ok:
        print(f"signing key {key.fingerprint} in use; fly with link.signing_key set to it and link.require_signing: true "
              f"(ArduPilot still takes unsigned messages on its SERIAL0, channel 0: keep that port off any radio)")
    return EXIT_OK if ok else 1


def _with_web(web: Any, fn: Callable[[], None]) -> Callable[[], None]:
    """``fn``, then the web map's publisher (when there is one), on every pass of the loop."""
    if web is None:
        return fn

    def step() -> None:
        fn()
        web.publisher()

    return step


def _every(period_s: float, fn: Callable[[], None]) -> Callable[[], None]:
    last = [-math.inf]

    def tick() -> None:
        now = time.monotonic()
        if now - last[0] >= period_s:
            last[0] = now
            fn()

    return tick


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import DemoProgress, run_demo  # noqa: PLC0415  (starts the SITL: only needed here)

    if not args.minutes > 0 or not args.speedup > 0:
        raise _CliError("--minutes and --speedup must be positive")
    config = load_config(args.config, require_vehicles=True)  # the SITL never invents an aircraft
    live = sys.stdout.isatty() and not args.json_log
    console = make_console()
    setup_logging(json_lines=args.json_log, console=console if live else None, verbose=args.verbose)
    log = logging.getLogger("gcs_planner.app.demo")
    web = _open_web(args)
    stop, restore = _stop_flag()
    view: Live | None = None
    next_minute = [60.0]
    last_draw = [-math.inf]

    def on_daemon(daemon: Any) -> Callable[[], None] | None:
        return None if web is None else web.attach(daemon, source="demo", tile_url=config.runtime.web.tile_url)

    def progress(p: DemoProgress) -> None:
        if web is not None and web.publisher is not None:
            web.publisher.add_visible(p.sim_s, p.visible_now)
        line = _demo_progress_line(p, args.speedup)
        if view is not None:
            now = time.monotonic()
            if now - last_draw[0] >= 0.25 or p.sim_s >= p.total_s - 1.0:
                last_draw[0] = now
                view.update(status_table(p.vehicles, tracks=p.tracks, plans=p.plans, title="gcs-planner demo",
                                         warnings=p.warnings, footer=line, separation=p.separation))
        elif p.sim_s >= next_minute[0]:
            next_minute[0] = 60.0 * (p.sim_s // 60.0 + 1.0)
            log.info("%s", line, extra={"fields": {
                "event": "progress", "sim_s": p.sim_s, "total_s": p.total_s, "visible_now": p.visible_now,
                "visible_mean": p.visible_mean, "plans": p.plans, "uploads": p.uploads, "tracks": p.tracks}})

    try:
        if live:
            with Live(console=console, refresh_per_second=4, transient=False) as view:
                result = run_demo(config.scenario, config.runtime, minutes=args.minutes, speedup=args.speedup, out_dir=Path(args.out),
                                  should_stop=stop.is_set, on_progress=progress, on_daemon=on_daemon,
                              forward=args.forward)
        else:
            result = run_demo(config.scenario, config.runtime, minutes=args.minutes, speedup=args.speedup, out_dir=Path(args.out),
                              should_stop=stop.is_set, on_progress=progress, on_daemon=on_daemon,
                              forward=args.forward)
    finally:
        if web is not None:
            web.stop()
        restore()
    console.print(f"[bold]demo[/bold]: {result.sim_s / 60:.1f} simulated minutes in {result.wall_s:.0f} s, "
                  f"{result.plans} plan(s), {result.uploads} upload(s)", highlight=False)
    console.print(f"visible fraction (ground truth, camera model): mean {100 * result.mean_visible:.1f}%, "
                  f"lowest {100 * result.min_visible:.1f}%, last minute {100 * result.last_minute_visible:.1f}%", highlight=False)
    table = Table(show_header=True, header_style="bold")
    for col in ("sys", "path flown (km)", "final mode", "final E, N (m)", "distance to circle (m)"):
        table.add_column(col, justify="right")
    for v in result.vehicles:
        table.add_row(str(v.sysid), f"{v.path_km:.1f}", v.mode, nums(v.final_m),
                      "-" if v.circle_distance_m is None else num(v.circle_distance_m, "+.0f"))
    console.print(table)
    console.print(f"wrote {result.plot} and {result.summary}", highlight=False)
    return EXIT_OK


def _clock_text(t_s: float) -> str:
    """``m:ss`` (``h:mm:ss`` from an hour)."""
    t = int(max(t_s, 0.0))
    h, rem = divmod(t, 3600)
    return f"{h}:{rem // 60:02d}:{rem % 60:02d}" if h else f"{rem // 60}:{rem % 60:02d}"


def _demo_progress_line(p: Any, speedup: float) -> str:
    """The demo's progress: simulated time, the visible fraction so far, plans and uploads."""
    vis = "visible -" if p.visible_mean is None else (
        f"visible {100 * p.visible_mean:.1f}% so far"
        + ("" if p.visible_now is None else f" ({100 * p.visible_now:.0f}% now)"))
    return (f"simulated {_clock_text(p.sim_s)} / {_clock_text(p.total_s)} (x{speedup:g}, wall {_clock_text(p.wall_s)}); "
            f"{vis}; {p.plans} plan(s), {p.uploads} upload(s)")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
