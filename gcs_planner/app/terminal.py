"""Terminal output of the running ground station (part of the CLI layer).

On a terminal: a live rich table per vehicle (link, mode, position, assigned
group, distance to its circle, last upload, how its camera is commanded and
where its mount points), the pairs of aircraft predicted to lose separation
and the current plan warnings under it, with log lines scrolling above it.
Otherwise: plain log lines on stderr, or JSON lines with ``--json-log`` (one
object per line: ``t``, ``level``, ``logger``, ``message`` and the event's
fields).
"""

from __future__ import annotations

__all__ = ["JsonLogFormatter", "make_console", "setup_logging", "status_table"]

import json
import logging
import os
import sys
import time
from collections.abc import Sequence

from rich.console import Console, Group, RenderableType
from rich.logging import RichHandler
from rich.table import Table
from rich.text import Text

from .daemon import VehicleStatus
from ..text import group_label, num, nums


_PIPE_WIDTH = 120  # columns of tables written to a file or a pipe (rich would wrap them at 80)


def make_console(*, stderr: bool = False) -> Console:
    """A rich console on stdout or stderr; written to a file or a pipe, tables are not wrapped at 80 columns.

    ``COLUMNS`` in the environment still sets the width, as rich honours it.
    """
    stream = sys.stderr if stderr else sys.stdout
    if stream.isatty() or "COLUMNS" in os.environ:
        return Console(stderr=stderr)
    return Console(stderr=stderr, width=_PIPE_WIDTH)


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


class _SourceFormatter(logging.Formatter):
    """The message, marked ``SITL`` when the built-in simulator (in ``demo``) logged it."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return f"SITL {text}" if record.name == "sitl" or record.name.startswith("sitl.") else text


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
        handler.setFormatter(_SourceFormatter())
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    root.addHandler(handler)
    root.setLevel(logging.WARNING)
    for name in ("gcs_planner", "sitl"):
        logging.getLogger(name).setLevel(level if verbose else logging.INFO)
    logging.Formatter.converter = time.gmtime


def status_table(
    rows: Sequence[VehicleStatus],
    *,
    tracks: int,
    plans: int,
    title: str = "gcs-planner",
    warnings: Sequence[str] = (),
    max_warnings: int = 5,
    footer: str | None = None,
    separation: Sequence[str] = (),
    planning: str = "",
) -> RenderableType:
    """The live per-vehicle table, the current plan warnings under it, and an optional footer line.

    Parameters
    ----------
    rows : sequence of VehicleStatus
    tracks, plans : int
        Shown in the title.
    warnings : sequence of str
        The warnings of the latest plan (``Daemon.current_warnings()``, newest first): their count
        and the first ``max_warnings`` are shown under the table.
    footer : str, optional
        One more line under everything (``demo``: simulated time, visible fraction).
    separation : sequence of str
        The pairs predicted to lose separation (``Daemon.separation_warnings()``, soonest first),
        shown in red under the table, above the plan warnings, while the prediction lasts.
    planning : str
        The plan being computed (``Daemon.planning_note()``: ``planning (period) for 4 s``), shown
        in the title; "" while none is.
    """
    busy = f", {planning}" if planning else ""
    table = Table(title=f"{title}: {len(rows)} vehicle(s), {tracks} tracks, {plans} plan(s){busy}", title_justify="left")
    for col in ("sys", "link", "autopilot", "mode", "state", "E, N, alt (m)", "group", "to circle (m)", "last upload", "camera"):
        free = col in ("state", "last upload", "camera")  # the long notes wrap; the short columns and headers never do
        table.add_column(col, justify="left" if col in ("mode", "state", "last upload", "autopilot", "group", "camera") else "right",
                         no_wrap=not free, min_width=8 if free else len(col))
    for r in rows:
        state = "LOST" if r.lost else ("armed" if r.armed else "disarmed")
        if not r.planned:
            state += " (not fixed wing: ignored)"
        elif r.position_note and not r.lost:
            state += f" (not planned for: {r.position_note})"
        if r.control == "operator":
            state += " operator"  # set aside: someone else flies it (README, "Operator overrides")
        pos = nums(r.position_m) if r.position_m else "no fix"
        dist = num(r.circle_distance_m, "+.0f") if r.circle_distance_m is not None else "-"
        group = "-" if r.group is None else group_label(r.group)
        table.add_row(str(r.sysid), str(r.link), r.flavour, r.mode, state, pos, group, dist, r.last_upload or "-", r.camera or "-")
    parts: list[RenderableType] = [table]
    if separation:
        sep = Text(f"{len(separation)} separation warning(s):", style="bold red")
        for w in separation:
            sep.append(f"\n  {w}", style="red")
        parts.append(sep)
    if warnings:
        lines = Text(f"{len(warnings)} plan warning(s):", style="bold yellow")
        for w in list(warnings)[:max_warnings]:
            lines.append(f"\n  {w}", style="yellow")
        if len(warnings) > max_warnings:
            lines.append(f"\n  ... and {len(warnings) - max_warnings} more (in the log)", style="yellow")
        parts.append(lines)
    if footer:
        parts.append(Text(footer))
    return Group(*parts)
