"""Assembling a running ground station from a scenario, its runtime configuration and connection strings.

The CLI (``gcs-planner --connect ...``), ``demo`` and the end-to-end tests
build the daemon the same way, here: links, the track source, the track
table, the fleet, the optional telemetry log and the plan writer.

The daemon's clock (plans, track ages; README, "The ground station") is one of
:class:`ScaledClock` (``--clock wall``, ``--speedup K``: K times wall time) or
:class:`FeedClock` (``--clock feed``: the track feed's record times).  MAVLink
timeouts always run on wall time: the links are real sockets.
"""

from __future__ import annotations

__all__ = ["FeedClock", "ScaledClock", "build_daemon", "make_clock", "write_plan_json"]

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from .daemon import Daemon, DaemonOptions
from .mission_record import MissionRecord, default_record_path
from .plan_runner import PlanRunner
from ..errors import GcsPlannerError, InputError, LinkError
from ..mavlink.fleet import Fleet
from ..mavlink.forward import Forwarder, open_forwarder
from ..mavlink.link import Link, PymavlinkLink
from ..mavlink.mission_protocol import RetryPolicy
from ..mavlink.signing import SignatureVerifier, SigningPolicy, load_key
from ..mavlink.tlog import TlogWriter
from ..planning.radius import RadiusLoop
from ..model import Plan
from ..config.runtime_config import RuntimeConfig
from ..scenario import Scenario
from ..exports.plan_json import plan_to_json
from ..tracks.feed import TrackIngest, open_track_source
from ..tracks.tracker import MultiTargetTracker

_log = logging.getLogger("gcs_planner.app.daemon")


class ScaledClock:
    """Wall time times ``rate``, from zero (``--clock wall --speedup K``).

    Parameters
    ----------
    rate : float
        Daemon seconds per wall second (positive).
    wall : callable returning seconds
        The wall clock (``time.monotonic``).
    """

    def __init__(self, rate: float = 1.0, *, wall: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"--speedup must be a positive number, got {rate}")
        self.rate = float(rate)
        self._wall = wall
        self._t0 = wall()

    def __call__(self) -> float:
        return self.rate * (self._wall() - self._t0)


class FeedClock:
    """The daemon's clock following the track feed's record times (``--clock feed``; mutable).

    Every valid feed record's ``t_s`` (the simulator's or the sensor's time)
    moves the clock forward to it; between records, and while the feed is
    silent, the clock runs at ``rate`` times wall time (``--speedup``, 1 by
    default), so that tracks still age and plans still come when the feed
    stops.  It never goes back: a record older than the clock's reading is
    stamped in the past, and after an extrapolation that ran ahead of the feed
    the clock waits for the feed to catch up.  A jump of the feed's time
    backwards by more than ``max_back_s`` (the simulator restarted) or forwards
    by more than ``max_jump_s`` re-anchors the clock at its current reading
    (logged).

    Parameters
    ----------
    rate : float
        Daemon seconds per wall second between records.
    wall : callable returning seconds
    max_back_s, max_jump_s : float, s
    """

    def __init__(self, *, rate: float = 1.0, wall: Callable[[], float] = time.monotonic,
                 max_back_s: float = 5.0, max_jump_s: float = 600.0) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"--speedup must be a positive number, got {rate}")
        self.rate = float(rate)
        self._wall = wall
        self.max_back_s = max_back_s
        self.max_jump_s = max_jump_s
        self._anchor_value = 0.0  # the clock's value at _anchor_wall
        self._anchor_wall = wall()
        self._last = 0.0  # the highest reading given (monotonic)
        self._feed_t: float | None = None  # the newest feed time seen
        self._offset = 0.0  # daemon time = feed time + offset
        self.reanchors = 0

    def __call__(self) -> float:
        v = self._anchor_value + self.rate * (self._wall() - self._anchor_wall)
        if v > self._last:
            self._last = v
        return self._last

    @property
    def feed_time_s(self) -> float | None:
        """The newest feed time seen (s), None before the first record."""
        return self._feed_t

    def observe(self, t_s: float) -> float:
        """A record's feed time: advance the clock to it; returns the record's daemon time (s)."""
        t = float(t_s)
        if self._feed_t is None or t < self._feed_t - self.max_back_s or t > self._feed_t + self.max_jump_s:
            if self._feed_t is not None:
                self.reanchors += 1
                _log.info("track feed clock: the feed's time jumped from %.1f s to %.1f s; the clock goes on from %.1f s",
                          self._feed_t, t, self())
            self._offset = self() - t
            self._feed_t = t
        if t > self._feed_t:
            self._feed_t = t
        daemon_t = t + self._offset
        if t >= self._feed_t and daemon_t >= self._anchor_value:
            self._anchor_value = daemon_t
            self._anchor_wall = self._wall()
        return daemon_t


def make_clock(kind: str, *, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic) -> Callable[[], float]:
    """The daemon's clock for ``--clock wall|feed`` and ``--speedup``."""
    if kind == "wall":
        return ScaledClock(speedup, wall=wall)
    if kind == "feed":
        return FeedClock(rate=speedup, wall=wall)
    raise InputError(f"--clock must be 'wall' or 'feed', got {kind!r}")


def write_plan_json(scenario: Scenario) -> Callable[[Path, Plan], None]:
    """A plan writer for ``--plan-out``: one JSON document per plan."""

    def write(path: Path, plan: Plan) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(plan_to_json(plan, scenario), allow_nan=False) + "\n", encoding="utf-8")

    return write


def build_daemon(
    scenario: Scenario,
    runtime: RuntimeConfig,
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
    record: MissionRecord | None = None,
    runner: PlanRunner | None = None,
    forward: Sequence[str] = (),
) -> Daemon:
    """A daemon over ``connect`` (connection strings) and/or ready ``links``.

    ``scenario`` is the planning problem; ``runtime`` gives the link identity
    and signing key (``link``), the track feed (``tracks``) and the planning
    loop (``daemon``) settings (its ``sitl`` is not used here).

    ``clock`` is the daemon's clock (:func:`make_clock`); a :class:`FeedClock`
    is also handed to the track ingest, which advances it with every record.

    ``record``: what this ground station uploaded; by default the file
    ``daemon.mission_record`` (:func:`~gcs_planner.app.mission_record.default_record_path`
    when the config does not say), read now.

    ``runner``: where plans are computed (by default a worker thread,
    :class:`~gcs_planner.app.plan_runner.ThreadPlanRunner`; lock-step tests
    pass the inline one).

    ``forward``: ``--forward`` endpoints (``udp:HOST:PORT``, ``tcpin:HOST:PORT``):
    other ground stations that see the aircraft's traffic and ours, and talk
    to the aircraft (:mod:`gcs_planner.mavlink.forward`); closed with the fleet.

    Raises
    ------
    LinkError
        A connection string, forward endpoint or track source that cannot be
        opened (whatever was already opened is closed again).
    """
    link_settings = runtime.link
    own = sysid if sysid is not None else link_settings.sysid
    opened: list[Link] = []
    writer = None
    source = None
    forwarder: Forwarder | None = None
    try:
        for spec in connect:
            try:
                opened.append(PymavlinkLink(spec, source_system=own, source_component=190))
            except LinkError as exc:  # name the option, as the track feed's errors do
                raise LinkError(f"--connect {exc}") from exc.__cause__
        if forward:
            forwarder = open_forwarder(forward)
        if tracks:
            t = runtime.tracks
            source = open_track_source(tracks, max_datagram_bytes=t.max_datagram_bytes)
        if tlog:
            writer = TlogWriter(tlog, wallclock)
    except GcsPlannerError:
        for link in opened:
            link.close()
        if source is not None:
            source.close()
        if forwarder is not None:
            forwarder.close()
        raise
    all_links = [*opened, *links]
    if not all_links:
        if forwarder is not None:
            forwarder.close()
        raise LinkError("no link: give at least one --connect")
    if link_settings.signing_key is not None:
        key = load_key(link_settings.signing_key.reveal())
        verifier = SignatureVerifier(key, wall_clock=wallclock)  # one for all links: a replay on any is caught
        for i, link in enumerate(opened):
            link.enable_signing(SigningPolicy(key=key, require=link_settings.require_signing, link_id=i % 256), verifier=verifier)
        _log.info("MAVLink signing on (key %s)%s", key.fingerprint, ", unsigned messages dropped" if link_settings.require_signing else "")
    d = runtime.daemon
    fleet = Fleet(all_links, own_sysid=own, heartbeat_timeout_s=link_settings.heartbeat_timeout_s,
                  position_timeout_s=link_settings.position_timeout_s, tlog=writer, forwarder=forwarder)
    t = runtime.tracks
    ingest = TrackIngest(scenario.origin, MultiTargetTracker(t.tracker), allow=t.allow, rate_limit_lines_s=t.rate_limit_lines_s,
                         format=source.format if source is not None else "json",
                         stream=source.stream if source is not None else False,
                         feed_clock=clock if isinstance(clock, FeedClock) else None)
    options = DaemonOptions(
        takeoff=takeoff,
        verify=d.verify_uploads,
        replan_track_change=d.replan_track_change,
        replan_on_loss=d.replan_on_loss,
        circle_tolerance_m=d.circle_tolerance_m,
        policy=RetryPolicy(timeout_s=d.upload_timeout_s, retries=d.upload_retries),
        upload_attempts=d.upload_attempts,
        take_over=d.take_over,
        radius_loop=RadiusLoop(enabled=d.radius_correction),
        point_cameras=d.point_cameras,
    )
    if record is None:
        record = MissionRecord(Path(d.mission_record) if d.mission_record else default_record_path(), wallclock=wallclock)
        _log.debug("mission record %s: %d aircraft", record.path, len(record.aircraft))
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
        record=record,
        runner=runner,
    )
