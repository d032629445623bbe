"""Terminal output of the running ground station (part of the CLI layer).

On a terminal: a live rich table per vehicle (link, mode, position, assigned
group, distance to its circle, last upload) with log lines scrolling above it.
Otherwise: plain log lines on stderr, or JSON lines with ``--json-log`` (one
object per line: ``t``, ``level``, ``logger``, ``message`` and the event's
fields).
"""

from __future__ import annotations

__all__ = ["JsonLogFormatter", "setup_logging", "status_table"]

import json
import logging
import sys
import time
from collections.abc import Sequence

from rich.console import Console
from rich.logging import RichHandler
from rich.table import Table

from .daemon import VehicleStatus
from .planning.layout import SHARED_GROUP


class JsonLogFormatter(logging.Formatter):
    """One JSON object per record."""

    def format(self, record: logging.LogRecord) -> str:
        doc = {
            "t": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            doc.update(fields)
        return json.dumps(doc, default=str)


def setup_logging(*, json_lines: bool, console: Console | None, verbose: int = 0) -> None:
    """Route the project's logs: rich above a live table, JSON lines, or plain text."""
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    level = logging.DEBUG if verbose > 1 else logging.INFO
    if json_lines:
        handler: logging.Handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(JsonLogFormatter())
    elif console is not None:
        handler = RichHandler(console=console, show_path=False, rich_tracebacks=False)
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    root.addHandler(handler)
    root.setLevel(logging.WARNING)
    for name in ("gcs_planner", "sitl"):
        logging.getLogger(name).setLevel(level if verbose else logging.INFO)
    logging.Formatter.converter = time.gmtime


def status_table(rows: Sequence[VehicleStatus], *, tracks: int, plans: int, title: str = "gcs-planner") -> Table:
    """The live per-vehicle table."""
    table = Table(title=f"{title}: {len(rows)} vehicle(s), {tracks} tracks, {plans} plan(s)", title_justify="left")
    for col in ("sysid", "link", "autopilot", "mode", "state", "E, N, alt (m)", "group", "to circle (m)", "last upload"):
        table.add_column(col, justify="left" if col in ("mode", "state", "last upload", "autopilot") else "right")
    for r in rows:
        state = "LOST" if r.lost else ("armed" if r.armed else "disarmed")
        if not r.planned:
            state += " (not fixed wing: ignored)"
        pos = f"{r.position_m[0]:.0f}, {r.position_m[1]:.0f}, {r.position_m[2]:.0f}" if r.position_m else "no fix"
        dist = f"{r.circle_distance_m:+.0f}" if r.circle_distance_m is not None else "-"
        table.add_row(str(r.sysid), str(r.link), r.flavour, r.mode, state, pos, "-" if r.group is None else ("shared" if r.group == SHARED_GROUP else str(r.group)), dist, r.last_upload or "-")
    return table
