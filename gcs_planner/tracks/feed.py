"""Reading the GMTI feed: sources (UDP, TCP, a recorded file) and ingestion.

Sources give raw lines; :class:`TrackIngest` validates each one
(:func:`~gcs_planner.tracks.gmti.parse_line`), gathers each scan's
detections into a dwell in local ENU through the origin and hands it to the
multi-target tracker (:class:`~gcs_planner.tracks.tracker.MultiTargetTracker`).  A bad line is counted and
logged (at most one log line per ``log_every_s`` with the count since) and
never costs the valid lines around it.

Connection strings: ``udpin:HOST:PORT`` (or ``udp:HOST:PORT``) listens for
datagrams; ``tcp:HOST:PORT`` connects to a server and reads lines;
``tcpin:HOST:PORT`` serves one client at a time; ``file:PATH`` replays a
recorded feed, each scan released when the daemon's clock has advanced as far
as the record's ``t_s`` has since the first record.

STANAG 4607 (:mod:`~gcs_planner.tracks.stanag4607`): the same connection
strings with the prefix ``stanag4607+`` (``stanag4607+udpin:HOST:PORT``,
``stanag4607+tcp:HOST:PORT``, ``stanag4607+tcpin:HOST:PORT``,
``stanag4607+file:PATH``).  A datagram holds one or more whole packets; a TCP
connection is a byte stream; a file is packets back to back, each released
when the daemon's clock has advanced as far as its dwell time has since the
first packet's.  The ingest decodes them into
:class:`~gcs_planner.tracks.dwell.Dwell` objects and hands each to a
consumer; bad packets are counted by reason and logged like bad lines.

Hardening (README, "Security"): the UDP and TCP listeners bind to the address
given (``127.0.0.1`` unless another is given explicitly), an optional
allow-list of sender addresses drops everything else, datagrams and lines
above a size limit are dropped, and a rate limit caps the lines accepted per
second; every drop is counted.
"""

from __future__ import annotations

__all__ = ["STANAG_PREFIX", "DwellConsumer", "FeedStats", "TrackIngest", "TrackSource", "open_track_source"]

import errno
import ipaddress
import json
import logging
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any


from ..errors import LinkError
from ..mavlink.hostport import parse_host_port
from ..model import Origin
from .dwell import Dwell
from .gmti import MAX_LINE_BYTES, Detection, ScanEnd, TrackFormatError, dwell_from_records, parse_line, split_lines
from .stanag4607 import DEFAULT_MAX_PACKET_BYTES, Problem, Stanag4607Decoder, scan_stream
from .tracker import MultiTargetTracker

_RCVBUF_BYTES = 4 << 20  # the UDP feed's receive buffer asked for (Linux caps it at net.core.rmem_max)

_log = logging.getLogger(__name__)

STANAG_PREFIX = "stanag4607+"

DwellConsumer = Callable[[Dwell, float], None]
"""Takes one decoded dwell and its time on the daemon's clock (s)."""


@dataclass(slots=True)
class FeedStats:
    """Counters of one feed (mutable)."""

    lines: int = 0
    detections: int = 0
    scans: int = 0
    malformed: int = 0
    dropped_sender: int = 0
    dropped_size: int = 0
    dropped_rate: int = 0
    packets: int = 0
    dwells: int = 0
    incomplete_scans: int = 0
    unended_scans: int = 0
    out_of_order: int = 0
    last_error: str = ""


class TrackSource:
    """A source of feed lines (base class; see :func:`open_track_source`).

    ``format`` is ``"json"`` (items are lines) or ``"stanag4607"`` (items are
    byte chunks); ``stream`` is true when chunks continue one another per
    sender (TCP: an empty chunk ends the sender's stream).
    """

    spec: str
    format: str = "json"
    stream: bool = False

    def poll(self, now_s: float) -> list[tuple[bytes, str]]:
        """Lines available now, each with its sender (``host:port`` or ``file``)."""
        raise NotImplementedError

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        pass


class _UdpSource(TrackSource):
    def __init__(self, spec: str, host: str, port: int, max_datagram: int, *, raw: bool = False) -> None:
        self.spec = spec
        self.raw = raw
        if raw:
            self.format = "stanag4607"
        self.max_datagram = max_datagram
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        try:  # a scan of 5,000 targets is about 1.5 MB sent at once: more than the default buffer (208 KiB)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF_BYTES)
        except OSError:
            pass  # the system's limit (net.core.rmem_max) caps it anyway
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--tracks {spec}: cannot listen: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        self.oversize = 0

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def poll(self, now_s: float) -> list[tuple[bytes, str]]:
        out: list[tuple[bytes, str]] = []
        for _ in range(1000):  # bounded per call: a flood cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(self.max_datagram + 1)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error for something we never sent
                continue
            sender = f"{addr[0]}:{addr[1]}"
            if len(data) > self.max_datagram:
                self.oversize += 1
                continue
            if self.raw:
                out.append((data, sender))
            else:
                out.extend((ln, sender) for ln in split_lines(data))
        return out

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class _TcpSource(TrackSource):
    """Line reader over TCP, as a client (``tcp:``) or a one-client server (``tcpin:``)."""

    def __init__(self, spec: str, host: str, port: int, *, serve: bool, max_line: int, raw: bool = False) -> None:
        self.spec = spec
        self.raw = raw
        if raw:
            self.format, self.stream = "stanag4607", True
        self.serve = serve
        self.max_line = max_line
        self.buf = b""
        self.conn: socket.socket | None = None
        self.peer = ""
        self.listen: socket.socket | None = None
        self.addr = (host, port)
        self.oversize = 0
        if serve:
            self.listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.listen.bind((host, port))
                self.listen.listen(1)
            except OSError as exc:
                self.listen.close()
                raise LinkError(f"--tracks {spec}: cannot listen: {exc.strerror or exc}") from exc
            self.listen.setblocking(False)
        else:
            self._connect()

    def _connect(self) -> None:
        try:
            self.conn = socket.create_connection(self.addr, timeout=2.0)
        except OSError as exc:
            raise LinkError(f"--tracks {self.spec}: cannot connect: {exc.strerror or exc}") from exc
        self.conn.setblocking(False)
        self.peer = f"{self.addr[0]}:{self.addr[1]}"

    def poll(self, now_s: float) -> list[tuple[bytes, str]]:
        if self.conn is None and self.listen is not None:
            try:
                self.conn, addr = self.listen.accept()
            except (BlockingIOError, InterruptedError):
                return []
            self.conn.setblocking(False)
            self.peer = f"{addr[0]}:{addr[1]}"
            self.buf = b""
        if self.conn is None:
            return []
        out: list[tuple[bytes, str]] = []
        for _ in range(100):
            try:
                chunk = self.conn.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno not in (errno.ECONNRESET, errno.EPIPE, errno.ETIMEDOUT):
                    raise
                chunk = b""
            if not chunk:
                _log.info("track feed %s: %s disconnected", self.spec, self.peer or "server")
                self.conn.close()
                self.conn = None
                if self.raw:
                    out.append((b"", self.peer))  # the end of this sender's stream
                break
            if self.raw:
                out.append((chunk, self.peer))
                continue
            self.buf += chunk
            *lines, self.buf = self.buf.split(b"\n")
            if len(self.buf) > self.max_line:  # a line without end: drop it
                self.oversize += 1
                self.buf = b""
            out.extend((ln, self.peer) for ln in lines if ln.strip())
        return out

    def fileno(self) -> int:
        if self.conn is not None:
            return self.conn.fileno()
        return self.listen.fileno() if self.listen is not None else -1

    def close(self) -> None:
        for s in (self.conn, self.listen):
            if s is not None:
                s.close()


class _PacedFile(TrackSource):
    """A recorded feed's items (bytes, each with its feed time or None), released as the daemon's clock
    advances as far as their feed time has since the first timed item's (an item without a time goes
    with the one before)."""

    def _pace(self, items: list[tuple[bytes, float | None]]) -> None:
        self.items = items
        self.pos = 0
        self.t0_feed: float | None = None
        self.t0_clock: float | None = None

    def poll(self, now_s: float) -> list[tuple[bytes, str]]:
        out: list[tuple[bytes, str]] = []
        while self.pos < len(self.items):
            item, t = self.items[self.pos]
            if t is not None:
                if self.t0_feed is None:
                    self.t0_feed, self.t0_clock = t, now_s
                assert self.t0_clock is not None
                if t - self.t0_feed > now_s - self.t0_clock:
                    break
            out.append((item, "file"))
            self.pos += 1
        return out

    @property
    def finished(self) -> bool:
        return self.pos >= len(self.items)


class _FileSource(_PacedFile):
    """Replay a recorded feed, paced by the records' ``t_s`` against the daemon's clock."""

    def __init__(self, spec: str, path: Path) -> None:
        self.spec = spec
        try:
            lines = path.read_bytes().split(b"\n")
        except OSError as exc:
            raise LinkError(f"--tracks {spec}: cannot read: {exc.strerror or exc}") from exc
        self._pace([(line, _peek_time(line)) for line in lines if line.strip()])


class _StanagFileSource(_PacedFile):
    """Replay a recorded STANAG 4607 file, paced by its dwell times against the daemon's clock.

    The file is cut at packet boundaries (:func:`~gcs_planner.tracks.stanag4607.scan_stream`);
    each packet, and each stretch of bad bytes between packets, is one chunk,
    released when the clock has advanced as far as the packet's first dwell
    time has since the first dwell's (chunks without a dwell go with the one before).
    """

    format = "stanag4607"

    def __init__(self, spec: str, path: Path) -> None:
        from .stanag4607 import decode_packet

        self.spec = spec
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise LinkError(f"--tracks {spec}: cannot read: {exc.strerror or exc}") from exc
        chunks: list[tuple[bytes, float | None]] = []
        pos, day = 0, 0.0
        for off, raw in scan_stream(data, final=True).packets:
            if off > pos:  # bad bytes before this packet
                chunks.append((data[pos:off], None))
            t = None
            pkt = decode_packet(raw)
            if not isinstance(pkt, Problem):
                if pkt.missions:
                    day = 86_400.0 * pkt.missions[-1].reference_date.toordinal()
                if pkt.dwells:
                    t = day + pkt.dwells[0].dwell_time_ms / 1000.0
            chunks.append((raw, t))
            pos = off + len(raw)
        if pos < len(data):
            chunks.append((data[pos:], None))
        self._pace(chunks)


def _peek_time(line: bytes) -> float | None:
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):
        return None
    t = rec.get("t_s") if isinstance(rec, dict) else None
    return float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else None


def _hostport(spec: str, rest: str) -> tuple[str, int]:
    scheme = spec.partition(":")[0]
    return parse_host_port(
        rest, spec=f"--tracks {spec}", form=f"{scheme}:HOST:PORT", default_host="127.0.0.1",
        allow_any_port=scheme in ("udp", "udpin", "tcpin"),  # listening sockets: port 0 picks a free one
    )


def open_track_source(spec: str, *, max_datagram_bytes: int = 65_507, max_line_bytes: int = MAX_LINE_BYTES) -> TrackSource:
    """Open a feed source from a connection string (module docstring).

    Raises
    ------
    LinkError
        A malformed string, a port in use, a server that refuses, an unreadable file.
    """
    if spec.startswith(STANAG_PREFIX):
        inner = spec[len(STANAG_PREFIX):]
        scheme, _, rest = inner.partition(":")
        if scheme in ("udp", "udpin"):
            host, port = _hostport(inner, rest)
            return _UdpSource(spec, host, port, max_datagram_bytes, raw=True)
        if scheme in ("tcp", "tcpin"):
            host, port = _hostport(inner, rest)
            return _TcpSource(spec, host, port, serve=scheme == "tcpin", max_line=max_line_bytes, raw=True)
        if scheme == "file":
            return _StanagFileSource(spec, Path(rest))
        raise LinkError(f"--tracks {spec}: unknown source ({STANAG_PREFIX}udpin:HOST:PORT, {STANAG_PREFIX}tcp:HOST:PORT, "
                        f"{STANAG_PREFIX}tcpin:HOST:PORT or {STANAG_PREFIX}file:PATH)")
    scheme, _, rest = spec.partition(":")
    if scheme in ("udp", "udpin"):
        host, port = _hostport(spec, rest)
        return _UdpSource(spec, host, port, max_datagram_bytes)
    if scheme in ("tcp", "tcpin"):
        host, port = _hostport(spec, rest)
        return _TcpSource(spec, host, port, serve=scheme == "tcpin", max_line=max_line_bytes)
    if scheme == "file":
        return _FileSource(spec, Path(rest))
    raise LinkError(f"--tracks {spec}: unknown source (udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or file:PATH)")


class TrackIngest:
    """Validate the feed and take it into the multi-target tracker (mutable).

    JSON lines are gathered per sender and scan: a scan's detection records
    become one :class:`~gcs_planner.tracks.dwell.Dwell`
    (:func:`~gcs_planner.tracks.gmti.dwell_from_records`) when its scan
    record arrives, stamped with the daemon time of that record, and the
    tracker takes it (:class:`~gcs_planner.tracks.tracker.MultiTargetTracker`:
    records with ids skip association).  A scan whose scan record never comes
    (a feed that sends none, or a lost datagram) is taken when the same
    sender's next scan begins, or ``scan_wait_s`` after its last record, and
    counted and logged.  A scan with no detections is a dwell too: the tracks
    were looked for and not seen.  STANAG 4607 dwells go to the tracker as they
    are decoded.

    Parameters
    ----------
    origin : Origin
        ENU origin for the lat/lon of detections.
    tracker : MultiTargetTracker
        Where the dwells go (on the daemon's clock: each dwell's ``t_s`` is
        its stamp).
    allow : sequence of str, optional
        Sender addresses or networks (``127.0.0.1``, ``10.0.0.0/8``) accepted;
        None accepts every sender.
    rate_limit_lines_s : float
        Most lines accepted per second (token bucket, burst of one second).
    log_every_s : float
        Rate limit of the malformed-line log.
    feed_clock : object with ``observe(t_s) -> float``, optional
        The daemon's clock when it follows the feed (``--clock feed``): every
        valid record's ``t_s`` advances it, and dwells are stamped with the
        daemon time of their own ``t_s`` instead of the time they arrived.
    format : "json" or "stanag4607"
        What the source's items are (its ``format``): JSON lines, or STANAG
        4607 byte chunks (rate-limited per chunk).
    stream : bool
        STANAG 4607 chunks continue one another per sender (TCP; the source's ``stream``).
    dwell_consumer : callable (Dwell, stamp_s) -> None, optional
        Where dwells go instead of ``tracker`` (tests, recorders).
    max_packet_bytes : int
        Largest STANAG 4607 packet accepted.
    scan_wait_s : float, s
        How long after its last record a JSON scan without its scan record is taken as it is.
    """

    def __init__(
        self,
        origin: Origin,
        tracker: MultiTargetTracker,
        *,
        allow: Sequence[str] | None = None,
        rate_limit_lines_s: float = 20_000.0,
        log_every_s: float = 10.0,
        feed_clock: Any = None,
        format: str = "json",
        stream: bool = False,
        dwell_consumer: DwellConsumer | None = None,
        max_packet_bytes: int = DEFAULT_MAX_PACKET_BYTES,
        scan_wait_s: float = 2.0,
    ) -> None:
        if format not in ("json", "stanag4607"):
            raise ValueError(f"unknown feed format {format!r}")
        self.origin = origin
        self.format = format
        self.stream = stream
        self.decoder = Stanag4607Decoder(origin, max_packet_bytes=max_packet_bytes) if format == "stanag4607" else None
        self.tracker = tracker
        self.dwell_consumer: DwellConsumer = dwell_consumer or self._track
        self.feed_clock = feed_clock
        self.scan_wait_s = float(scan_wait_s)
        self.stats = FeedStats()
        self.rate = rate_limit_lines_s
        self._tokens = rate_limit_lines_s
        self._last_refill: float | None = None
        self._allow = [ipaddress.ip_network(a, strict=False) for a in allow] if allow else None
        self._log_every = log_every_s
        self._last_log = -1e18
        self._unlogged = 0
        self._last_scan_log = -1e18
        self._pending: dict[str, _Scan] = {}
        self.last_scan_t_s: float | None = None

    def _track(self, dwell: Dwell, stamp_s: float) -> None:
        before = self.tracker.out_of_order_dwells
        self.tracker.update(replace(dwell, t_s=float(stamp_s)))
        if self.tracker.out_of_order_dwells > before:
            self.stats.out_of_order += 1

    def _allowed(self, sender: str) -> bool:
        if self._allow is None or sender == "file":
            return True
        host = sender.rsplit(":", 1)[0].strip("[]")
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            return False
        return any(ip in net for net in self._allow)

    def feed(self, lines: list[tuple[bytes, str]], now_s: float) -> int:
        """Ingest lines (or STANAG 4607 chunks); returns how many detections were accepted."""
        if self._last_refill is None:
            self._last_refill = now_s
        self._tokens = min(self.rate, self._tokens + (now_s - self._last_refill) * self.rate)
        self._last_refill = now_s
        if self.decoder is not None:
            return self._feed_stanag(lines, now_s)
        accepted = 0
        for line, sender in lines:
            if not self._admit(sender, 1.0):
                continue
            try:
                rec = parse_line(line)
            except TrackFormatError as exc:
                self._malformed(str(exc), now_s)
                continue
            stamp = now_s if self.feed_clock is None else float(self.feed_clock.observe(rec.t_s))
            pending = self._pending.get(sender)
            if pending is not None and pending.scan != rec.scan:
                self._take_unended(sender, now_s)
                pending = None
            if isinstance(rec, ScanEnd):
                self.stats.scans += 1
                self.last_scan_t_s = rec.t_s
                dets = pending.detections if pending is not None else []
                self._pending.pop(sender, None)
                if rec.count != len(dets):
                    self.stats.incomplete_scans += 1
                self._take(dets, rec, stamp)
                continue
            assert isinstance(rec, Detection)
            self.stats.detections += 1
            accepted += 1
            if pending is None:
                pending = self._pending[sender] = _Scan(scan=rec.scan, t_s=rec.t_s, stamp_s=stamp, since_s=now_s)
            pending.detections.append(rec)
            pending.t_s, pending.stamp_s, pending.since_s = max(pending.t_s, rec.t_s), max(pending.stamp_s, stamp), now_s
        return accepted

    def flush(self, now_s: float) -> int:
        """Take every JSON scan whose last record is ``scan_wait_s`` old without its scan record; returns how many."""
        late = [sender for sender, p in self._pending.items() if now_s - p.since_s >= self.scan_wait_s]
        for sender in late:
            self._take_unended(sender, now_s)
        return len(late)

    def _take_unended(self, sender: str, now_s: float) -> None:
        p = self._pending.pop(sender)
        self.stats.unended_scans += 1
        if now_s - self._last_scan_log >= self._log_every:
            _log.warning("track feed: scan %d from %s had no scan record: taken as a dwell at t_s %.3f (%d detection(s))",
                         p.scan, sender, p.t_s, len(p.detections))
            self._last_scan_log = now_s
        self._take(p.detections, ScanEnd(t_s=p.t_s, scan=p.scan, count=len(p.detections)), p.stamp_s)

    def _take(self, detections: list[Detection], end: ScanEnd, stamp_s: float) -> None:
        """One JSON scan's records as a dwell, to the consumer."""
        self.dwell_consumer(dwell_from_records(detections, end, self.origin), stamp_s)
        self.stats.dwells += 1

    def _admit(self, sender: str, cost: float) -> bool:
        """Count an item and say whether it passes the allow-list and the rate limit (``cost`` tokens)."""
        self.stats.lines += 1
        if not self._allowed(sender):
            self.stats.dropped_sender += 1
            return False
        if cost and self._tokens < 1.0:
            self.stats.dropped_rate += 1
            return False
        self._tokens -= cost
        return True

    def _feed_stanag(self, chunks: list[tuple[bytes, str]], now_s: float) -> int:
        assert self.decoder is not None
        accepted = 0
        for data, sender in chunks:
            if not self._admit(sender, 1.0 if data else 0.0):  # an empty chunk (a stream's end) costs nothing
                continue
            before = self.decoder.stats.packets
            dwells = self.decoder.feed(data, stream=sender if self.stream else "", final=not self.stream or not data)
            self.stats.packets += self.decoder.stats.packets - before
            for p in self.decoder.new_problems:
                self._malformed(p.reason, now_s)
            for d in dwells:
                stamp = now_s if self.feed_clock is None else float(self.feed_clock.observe(d.t_s))
                self.stats.dwells += 1
                self.stats.scans += 1
                self.stats.detections += len(d)
                self.last_scan_t_s = d.t_s
                accepted += len(d)
                self.dwell_consumer(d, stamp)
        return accepted

    def _malformed(self, why: str, now_s: float) -> None:
        self.stats.malformed += 1
        self.stats.last_error = why
        self._unlogged += 1
        if now_s - self._last_log >= self._log_every:
            what = "bad STANAG 4607 packet(s)/segment(s)" if self.decoder is not None else "malformed line(s)"
            _log.warning("track feed: %d %s dropped; last: %s", self._unlogged, what, why)
            self._unlogged = 0
            self._last_log = now_s


@dataclass(slots=True)
class _Scan:
    """A JSON scan being read (mutable): its detections so far and the latest time among them."""

    scan: int
    t_s: float
    stamp_s: float
    since_s: float
    detections: list[Detection] = field(default_factory=list)


