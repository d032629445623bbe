"""``gcs-sitl``: run the built-in fixed-wing SITL.

    gcs-sitl CONFIG.yaml --out udp:127.0.0.1:14550 --tracks-out udp:127.0.0.1:4607
             [--tracks-format json|stanag4607]
             [--listen udpin:0.0.0.0:14560] [--listen tcpin:0.0.0.0:5760]
             [--layout per-vehicle|shared] [--speedup 10] [--vehicles N]
             [--signing-key FILE]

With ``--signing-key FILE`` (64 hex characters: the 32-byte MAVLink 2 key)
every vehicle signs what it sends and rejects, and logs, unsigned commands,
mode changes and mission uploads.

On a terminal a live status line per vehicle (mode, position, airspeed,
current mission item); otherwise a log line per vehicle every 10 simulated
seconds.  Ctrl-C (or SIGTERM) stops it cleanly with exit status 0; a bad
config or an unusable port exits 2 with a one-line message.
"""

from __future__ import annotations

__all__ = ["build_parser", "main"]

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence

from gcs_planner.cli_args import OneLineParser, bounded_int, positive_float, seed
from gcs_planner.errors import ConfigError, GcsPlannerError
from gcs_planner.settings import SigningKeySpec
from sitl.settings import SitlSettings

_log = logging.getLogger("gcs-sitl")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="gcs-sitl", description="Built-in fixed-wing SITL speaking MAVLink like ArduPlane.")
    p.add_argument("config", help="scenario YAML (vehicles, airframe, area, city, targets)")
    p.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT", help="send MAVLink to a ground station (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="udpin:HOST:PORT|tcpin:HOST:PORT", help="listen for ground stations (repeatable)")
    p.add_argument("--layout", choices=("per-vehicle", "shared"), default="shared",
                   help="all vehicles on each port, told apart by sysid (default), or port PORT+10*i for vehicle i "
                   "(like ArduPilot's -I instances)")
    p.add_argument("--tracks-out", action="append", default=[], metavar="udp:HOST:PORT|file:PATH", help="GMTI feed, e.g. udp:127.0.0.1:4607 (repeatable)")
    p.add_argument("--tracks-format", choices=("json", "stanag4607"), default="json",
                   help="what --tracks-out carries: JSON lines (default) or STANAG 4607 packets")
    p.add_argument("--speedup", type=positive_float(), default=1.0, help="simulated seconds per wall second (default 1)")
    p.add_argument("--vehicles", type=bounded_int(1, 254), default=None, metavar="N",
                   help="fly the first N configured aircraft; beyond the config's count, copies of the last one, "
                   "each 20 m further north, with the next free sysids (default: the config's aircraft)")
    p.add_argument("--start", choices=("airborne", "ground"), default=None, help="override sitl.start")
    p.add_argument("--seed", type=seed, default=None, help="override sitl.seed (a whole number >= 0)")
    p.add_argument("--no-world", action="store_true", help="no targets, no GMTI feed")
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        type=SigningKeySpec,  # redacted in the parsed arguments' repr
        default=None,
        help="MAVLink 2 signing: a file holding the 64-hex-character key; sign everything, reject unsigned commands",
    )
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def _status_rows(sim: object) -> list[str]:
    from .autopilot import MODE_NAMES

    rows = []
    s = sim.state  # type: ignore[attr-defined]
    for i, ap in enumerate(sim.autopilots):  # type: ignore[attr-defined]
        rows.append(
            f"sys {sim.vehicles[i].sysid:3d}  {MODE_NAMES.get(ap.mode, ap.mode):8s} {'ARMED' if ap.armed else 'disarmed':8s} "  # type: ignore[attr-defined]
            f"x {s.x_m[i]:8.1f} y {s.y_m[i]:8.1f} alt {s.alt_m[i]:6.1f} m  air {s.airspeed_m_s[i]:5.1f} m/s  "
            f"item {ap.current}/{len(ap.items)}"
        )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    from gcs_planner.blas import single_blas_thread

    single_blas_thread()  # the SITL's products are small; it runs beside the ground station
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        from gcs_planner.config.loader import load_config

        from .endpoints import open_endpoints
        from .gmti import open_feed
        from .sim import Simulation, run

        from gcs_planner.mavlink.signing import load_key

        key = load_key(args.signing_key.reveal()) if args.signing_key is not None else None
        config = load_config(args.config, require_vehicles=True)
        scenario = config.scenario
        settings: SitlSettings = config.runtime.sitl
        overrides = {}
        if args.start:
            overrides["start"] = args.start
        if args.seed is not None:
            overrides["seed"] = args.seed
        if overrides:
            from dataclasses import replace

            settings = replace(settings, **overrides)
        sim = Simulation(scenario, settings, vehicles=args.vehicles, world=not args.no_world, speedup=args.speedup)
        if key is not None:
            sim.enable_signing(key)
        opened = open_endpoints(sim, outs=args.out, listens=args.listen, layout=args.layout)
        for spec in args.tracks_out:
            if args.tracks_format == "stanag4607":
                from .stanag_out import open_stanag_feed

                sim.add_feed(open_stanag_feed(spec, scenario.origin, scenario.area))
            else:
                sim.add_feed(open_feed(spec))
    except ConfigError as exc:  # FILE: key: problem, one line each
        print(str(exc), file=sys.stderr)
        return 2
    except GcsPlannerError as exc:
        print(f"gcs-sitl: {exc}", file=sys.stderr)
        return 2
    for c in opened:
        _log.info("MAVLink endpoint %s", c)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())  # also when started with SIGINT ignored (a background job)
    tty = sys.stdout.isatty()
    live = None
    if tty:
        from rich.live import Live
        from rich.text import Text

        live = Live(Text(""), refresh_per_second=4, transient=False)
        live.start()

    def report(s: Simulation) -> None:
        rows = _status_rows(s)
        if live is not None:
            from rich.text import Text

            live.update(Text(f"t = {s.now_s:8.1f} s  (x{args.speedup:g})\n" + "\n".join(rows)))
        elif int(s.now_s) % 10 == 0:
            for r in rows:
                print(f"t={s.now_s:.0f}s {r}", flush=True)

    try:
        run(sim, speedup=args.speedup, stop=stop, on_second=report)
    except KeyboardInterrupt:
        pass
    finally:
        if live is not None:
            live.stop()
        sim.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
