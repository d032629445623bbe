"""Assembling a running ground station from a scenario and connection strings.

The CLI (``gcs-planner --connect ...``), ``demo`` and the end-to-end tests
build the daemon the same way, here: links, the track source, the track
table, the fleet, the optional telemetry log and the plan writer.
"""

from __future__ import annotations

__all__ = ["build_daemon", "write_plan_json"]

import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from .daemon import Daemon, DaemonOptions
from .errors import GcsPlannerError, LinkError
from .fleet import Fleet
from .mavlink.link import Link, PymavlinkLink
from .mavlink.mission_protocol import RetryPolicy
from .mavlink.signing import SignatureVerifier, SigningPolicy, load_key
from .mavlink.tlog import TlogWriter
from .model import Plan, Scenario
from .plan_json import plan_to_json
from .tracks.feed import TrackIngest, open_track_source
from .tracks.table import TrackTable, TrackTableSettings

_log = logging.getLogger("gcs_planner.daemon")


def write_plan_json(scenario: Scenario) -> Callable[[Path, Plan], None]:
    """A plan writer for ``--plan-out``: one JSON document per plan."""

    def write(path: Path, plan: Plan) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(plan_to_json(plan, scenario), allow_nan=False) + "\n", encoding="utf-8")

    return write


def build_daemon(
    scenario: Scenario,
    *,
    connect: Sequence[str] = (),
    links: Sequence[Link] = (),
    tracks: str | None = None,
    takeoff: bool = False,
    plan_out: str | Path | None = None,
    tlog: str | Path | None = None,
    sysid: int | None = None,
    clock: Callable[[], float] = time.monotonic,
    protocol_clock: Callable[[], float] = time.monotonic,
    wallclock: Callable[[], float] = time.time,
) -> Daemon:
    """A daemon over ``connect`` (connection strings) and/or ready ``links``.

    Raises
    ------
    LinkError
        A connection string or track source that cannot be opened (the links
        already opened are closed again).
    """
    own = sysid if sysid is not None else scenario.link.sysid
    opened: list[Link] = []
    writer = None
    source = None
    try:
        for spec in connect:
            opened.append(PymavlinkLink(spec, source_system=own, source_component=190))
        if tracks:
            t = scenario.tracks
            source = open_track_source(tracks, max_datagram_bytes=t.max_datagram_bytes)
        if tlog:
            writer = TlogWriter(tlog, wallclock)
    except GcsPlannerError:
        for link in opened:
            link.close()
        if source is not None:
            source.close()
        raise
    all_links = [*opened, *links]
    if not all_links:
        raise LinkError("no link: give at least one --connect")
    if scenario.link.signing_key:
        key = load_key(scenario.link.signing_key)
        verifier = SignatureVerifier(key, wall_clock=wallclock)  # one for all links: a replay on any is caught
        for i, link in enumerate(opened):
            link.enable_signing(SigningPolicy(key=key, require=scenario.link.require_signing, link_id=i % 256), verifier=verifier)
        _log.info("MAVLink signing on (key %s)%s", key.fingerprint, ", unsigned messages dropped" if scenario.link.require_signing else "")
    d = scenario.daemon
    fleet = Fleet(all_links, own_sysid=own, heartbeat_timeout_s=scenario.link.heartbeat_timeout_s, tlog=writer)
    t = scenario.tracks
    table = TrackTable(TrackTableSettings(timeout_s=t.timeout_s, gate_m=t.gate_m))
    ingest = TrackIngest(scenario.origin, table, allow=t.allow, rate_limit_lines_s=t.rate_limit_lines_s)
    options = DaemonOptions(
        takeoff=takeoff,
        verify=d.verify_uploads,
        replan_track_change=d.replan_track_change,
        replan_on_loss=d.replan_on_loss,
        circle_tolerance_m=d.circle_tolerance_m,
        policy=RetryPolicy(timeout_s=d.upload_timeout_s, retries=d.upload_retries),
        upload_attempts=d.upload_attempts,
    )
    out = Path(plan_out) if plan_out else None
    return Daemon(
        scenario,
        fleet,
        source,
        ingest,
        options=options,
        clock=clock,
        protocol_clock=protocol_clock,
        plan_out=out,
        plan_writer=write_plan_json(scenario) if out else None,
    )
