"""Forwarding the aircraft's MAVLink traffic to other ground stations (``--forward``).

As MAVProxy's ``--out`` and mavlink-router do: every frame heard from an
aircraft is sent on, byte for byte, to each forward endpoint, and what the
ground stations there send comes back to be written to the aircraft's links
(the routing is :class:`~gcs_planner.mavlink.fleet.Fleet`'s: by
``target_system``).  Two kinds of endpoint:

* ``udp:HOST:PORT`` (also ``udpout:``): send to a ground station that listens
  there (QGroundControl and Mission Planner on UDP 14550, MAVProxy with
  ``--master udpin:HOST:PORT``); its answers come back on the same socket.
* ``tcpin:HOST:PORT``: listen; any number of ground stations connect
  (MAVProxy ``--master tcp:HOST:PORT``, QGroundControl's TCP link), each gets
  the traffic and may send.

Frames are never re-encoded: a frame is forwarded as its raw bytes (a
pymavlink message's ``get_msgbuf()``, the MAVLink 2 signature included), so a
frame the other ground station signs reaches the aircraft with its signature,
and a frame the aircraft signs reaches the other ground station with its own.
Frames from an endpoint are parsed (for their target and type) by a codec
without a key, which accepts signed and unsigned frames alike: judging the
signature is the aircraft's business.  Malformed bytes are dropped (counted).

Written here by hand, because pymavlink does not do it: pymavlink's ``udpout``
swallows every socket error (a ground station not listening yet is never
told), and its ``tcpin`` serves one client at a time and blocks in ``send``
on a slow one.  Here an endpoint that fails (ECONNREFUSED from a UDP peer not
listening, a TCP peer gone) is logged once as a WARNING line and used again
(UDP: every datagram is a new try; TCP: the port keeps listening), with an INFO
line when it works again; each TCP client has a bounded output buffer
(``buffer_bytes``): a slow one loses whole frames (counted, one WARNING line
per episode, an INFO line with the count when it has caught up) instead of
stalling the daemon's loop.  Nothing here blocks.

Frames are sent in batches: the frames queued for an endpoint go out together
(one UDP datagram of at most ``_DATAGRAM_BYTES``, whole frames only, as
QGroundControl, Mission Planner, MAVProxy and mavlink-router all read them;
one TCP send), and the endpoints are sent to and read at most every
``period_s`` (10 ms; a full datagram goes at once).
Every socket call of the daemon's loop lets the planning thread take the
interpreter lock, and getting it back can wait up to the interpreter's switch
interval (5 ms): a send per frame (hundreds a second) would slow the loop's
mission transfers by far more than the work itself costs.
"""

from __future__ import annotations

__all__ = ["DEFAULT_BUFFER_BYTES", "DEFAULT_PERIOD_S", "Forwarder", "PeerFrame", "changes_aircraft", "open_forwarder"]

import errno
import logging
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..errors import LinkError
from .hostport import parse_host_port
from .link import MavMessage, mavlink2

M = mavlink2
_log = logging.getLogger(__name__)

DEFAULT_BUFFER_BYTES = 256 * 1024  # a TCP client's unsent bytes at most (about 5 s of three aircraft's telemetry)
_MAX_DATAGRAM = 65535
_DATAGRAM_BYTES = 1400  # a batch per UDP datagram at most: no IP fragmentation on an Ethernet or Wi-Fi path
DEFAULT_PERIOD_S = 0.01  # the endpoints' I/O at most this often (and a full datagram at once)
_WOULD_BLOCK = (BlockingIOError, InterruptedError)

#: COMMAND_LONG / COMMAND_INT commands that change what an aircraft does.
_CHANGING_COMMANDS = frozenset({
    M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_COMPONENT_ARM_DISARM,
})
#: Messages that change an aircraft's mode, mission or current item by themselves.
_CHANGING_MESSAGES = frozenset({"SET_MODE", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ITEM",
                                "MISSION_ITEM_INT"})


def changes_aircraft(msg: MavMessage) -> str | None:
    """What ``msg`` (sent by a ground station) changes on an aircraft, or None.

    Returns
    -------
    str or None
        The message type (``MISSION_COUNT``), or for a command the message and
        the command (``COMMAND_LONG MAV_CMD_DO_SET_MODE``); None for a message
        that only asks (telemetry, downloads, parameters, heartbeats).
    """
    kind = msg.get_type()
    if kind in _CHANGING_MESSAGES:
        return kind
    if kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command in _CHANGING_COMMANDS:
        entry = M.enums["MAV_CMD"].get(msg.command)
        return f"{kind} {entry.name if entry is not None else msg.command}"
    return None


@dataclass(frozen=True, slots=True, kw_only=True)
class PeerFrame:
    """One frame a forward endpoint's ground station sent.

    Attributes
    ----------
    source : str
        Where it came from: ``udp:127.0.0.1:14550``, ``tcpin:127.0.0.1:5760 (client 127.0.0.1:40222)``.
    msg : MavMessage
        Parsed for routing only; ``msg.get_msgbuf()`` is the frame as received.
    """

    source: str
    msg: MavMessage


def _parser() -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=0, srcComponent=0)  # no key: signed frames pass as they are
    mav.robust_parsing = True
    return mav


def _reset(mav: mavlink2.MAVLink) -> None:
    """Forget a partial frame (the end of a datagram, a closed connection)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class _Peer:
    """What every endpoint counts, and its one-line failure reporting."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.sent = 0
        self.received = 0
        self.bad_frames = 0
        self.dropped = 0
        self.failing: str | None = None

    def _parse(self, mav: mavlink2.MAVLink, data: bytes, source: str, out: list[PeerFrame]) -> None:
        for msg in mav.parse_buffer(data) or ():
            if msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            self.received += 1
            out.append(PeerFrame(source=source, msg=msg))

    def _failed(self, why: str) -> None:
        if self.failing is None:
            _log.warning("--forward %s: %s; trying again with every datagram", self.name, why)
        self.failing = why

    def _works(self) -> None:
        if self.failing is not None:
            _log.info("--forward %s: works again", self.name)
            self.failing = None


class _UdpPeer(_Peer):
    """``udp:HOST:PORT``: a connected UDP socket (only that peer's datagrams come in; ECONNREFUSED is reported)."""

    def __init__(self, spec: str, host: str, port: int) -> None:
        super().__init__(spec)
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
            self.sock = socket.socket(family, kind, proto)
        except OSError as exc:
            raise LinkError(f"--forward {spec}: cannot open: {exc.strerror or exc}") from exc
        try:
            self.sock.setblocking(False)
            self.sock.connect(addr)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--forward {spec}: cannot open: {exc.strerror or exc}") from exc
        self.mav = _parser()
        self.out = bytearray()
        self.out_frames = 0

    def send(self, frame: bytes | bytearray) -> None:
        if len(self.out) + len(frame) > _DATAGRAM_BYTES:
            self.flush()
        self.out += frame
        self.out_frames += 1

    def flush(self) -> None:
        """Send the queued frames as one datagram."""
        if not self.out:
            return
        data, frames = bytes(self.out), self.out_frames
        self.out.clear()
        self.out_frames = 0
        for attempt in range(2):
            try:
                self.sock.send(data)
            except _WOULD_BLOCK:
                self.dropped += frames  # the socket's send buffer is full: a datagram lost, as on the radio
                return
            except OSError as exc:
                # ECONNREFUSED reports an earlier datagram's ICMP "port unreachable" (and clears it):
                # this one was not sent, so it is tried once more
                if attempt == 0 and exc.errno == errno.ECONNREFUSED:
                    self._failed(f"{exc.strerror} (is the ground station listening there?)")
                    continue
                self.dropped += frames
                self._failed(f"send failed: {exc.strerror or exc}")
                return
            self.sent += frames
            return

    def poll(self, out: list[PeerFrame], max_frames: int) -> None:
        while len(out) < max_frames:
            try:
                data = self.sock.recv(_MAX_DATAGRAM)
            except _WOULD_BLOCK:
                return
            except OSError as exc:
                if exc.errno != errno.ECONNREFUSED:
                    _log.debug("--forward %s: receive: %s", self.name, exc)
                self._failed(f"{exc.strerror or exc} (is the ground station listening there?)")
                return
            self._works()
            self._parse(self.mav, data, self.name, out)
            _reset(self.mav)  # a datagram holds whole frames

    def close(self) -> None:
        self.flush()
        self.sock.close()


class _TcpClient(_Peer):
    """One ground station connected to a ``tcpin:`` endpoint, with its bounded output buffer."""

    def __init__(self, server: str, sock: socket.socket, addr: tuple, buffer_bytes: int) -> None:
        super().__init__(f"{server} (client {addr[0]}:{addr[1]})")
        self.sock = sock
        self.buffer_bytes = buffer_bytes
        self.out = bytearray()
        self.mav = _parser()
        self.closed = False
        self.dropping = 0  # frames dropped in the current episode of a full buffer

    def send(self, frame: bytes) -> None:
        if self.closed:
            return
        if len(self.out) + len(frame) > self.buffer_bytes:
            self.dropped += 1
            if self.dropping == 0:
                _log.warning("--forward %s: the ground station reads too slowly: dropping frames (buffer of %d bytes full)",
                             self.name, self.buffer_bytes)
            self.dropping += 1
            return
        self.out += frame
        self.sent += 1

    def flush(self) -> None:
        if self.closed or not self.out:
            return
        try:
            n = self.sock.send(self.out)
        except _WOULD_BLOCK:
            return
        except OSError as exc:
            self._gone(f"send failed: {exc.strerror or exc}", failed=True)
            return
        del self.out[:n]
        if not self.out and self.dropping:
            _log.info("--forward %s: caught up; %d frame(s) dropped meanwhile", self.name, self.dropping)
            self.dropping = 0

    def poll(self, out: list[PeerFrame], max_frames: int) -> None:
        while not self.closed and len(out) < max_frames:
            try:
                data = self.sock.recv(_MAX_DATAGRAM)
            except _WOULD_BLOCK:
                return
            except OSError as exc:
                self._gone(f"connection failed: {exc.strerror or exc}", failed=True)
                return
            if not data:
                self._gone("disconnected", failed=False)
                return
            self._parse(self.mav, data, self.name, out)

    def _gone(self, why: str, *, failed: bool) -> None:
        """The station left (INFO) or its connection failed (one WARNING line); the port listens on for the next."""
        _log.log(logging.WARNING if failed else logging.INFO, "--forward %s: ground station %s; listening on for the next",
                 self.name, why)
        self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.out:
            try:  # what is still queued, if the socket takes it now
                self.sock.send(self.out)
            except OSError:
                pass
        self.sock.close()


class _TcpServer(_Peer):
    """``tcpin:HOST:PORT``: listens; every client that connects is a peer of its own."""

    def __init__(self, spec: str, host: str, port: int, buffer_bytes: int) -> None:
        super().__init__(spec)
        self.buffer_bytes = buffer_bytes
        self.clients: list[_TcpClient] = []
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
            self.sock = socket.socket(family, kind, proto)
        except OSError as exc:
            raise LinkError(f"--forward {spec}: cannot listen: {exc.strerror or exc}") from exc
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(addr)
            self.sock.listen(8)
            self.sock.setblocking(False)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--forward {spec}: cannot listen: {exc.strerror or exc}") from exc

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return host, port

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self.sock.accept()
            except _WOULD_BLOCK:
                return
            except OSError as exc:  # out of file descriptors, and the like: try again next pass
                self._failed(f"accept failed: {exc.strerror or exc}")
                return
            self._works()
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # the kernel's buffer no larger than ours, so that a slow station is noticed within about that much
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.buffer_bytes)
            client = _TcpClient(self.name, sock, addr, self.buffer_bytes)
            self.clients.append(client)
            _log.info("--forward %s: ground station connected", client.name)

    def send(self, frame: bytes) -> None:
        for c in self.clients:
            c.send(frame)

    def flush(self) -> None:
        for c in self.clients:
            c.flush()

    def poll(self, out: list[PeerFrame], max_frames: int) -> None:
        self._accept()
        for c in self.clients:
            c.poll(out, max_frames)
        if any(c.closed for c in self.clients):
            self.dropped += sum(c.dropped for c in self.clients if c.closed)
            self.sent += sum(c.sent for c in self.clients if c.closed)
            self.received += sum(c.received for c in self.clients if c.closed)
            self.clients = [c for c in self.clients if not c.closed]

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.clients = []
        self.sock.close()


class Forwarder:
    """The forward endpoints of one ground station (mutable; owned by the fleet).

    Build it with :func:`open_forwarder`.  ``send`` queues one raw frame for
    every endpoint; ``poll``, at most every ``period_s`` of ``clock``, sends
    what is queued and returns what their ground stations sent (at most
    ``max_frames``); neither blocks.
    """

    def __init__(self, peers: Sequence[_UdpPeer | _TcpServer], *, period_s: float = DEFAULT_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._peers = list(peers)
        self.period_s = period_s
        self._clock = clock
        self._next_io_s = -float("inf")

    @property
    def specs(self) -> list[str]:
        """The endpoints, as given (``udp:127.0.0.1:14550``)."""
        return [p.name for p in self._peers]

    def address(self, index: int) -> tuple[str, int] | None:
        """The local (host, port) of a ``tcpin:`` endpoint (port 0 asks the OS for a free one); None for UDP."""
        peer = self._peers[index]
        return peer.address if isinstance(peer, _TcpServer) else None

    @property
    def clients(self) -> int:
        """Ground stations connected to the ``tcpin:`` endpoints now."""
        return sum(len(p.clients) for p in self._peers if isinstance(p, _TcpServer))

    @property
    def dropped(self) -> int:
        """Frames not delivered to an endpoint (full buffers, failed sends), since the start."""
        return sum(p.dropped + sum(c.dropped for c in getattr(p, "clients", ())) for p in self._peers)

    @property
    def sent(self) -> int:
        return sum(p.sent + sum(c.sent for c in getattr(p, "clients", ())) for p in self._peers)

    def send(self, frame: bytes | bytearray) -> None:
        """Queue one raw MAVLink frame for every endpoint (and every client of each); sent at the next ``poll``."""
        if not frame:
            return
        for p in self._peers:
            p.send(frame)  # appended to each endpoint's queue: a copy there

    def poll(self, *, max_frames: int = 500) -> list[PeerFrame]:
        """Send what is queued and read what the ground stations sent (bounded), when ``period_s`` has passed."""
        now = self._clock()
        if now < self._next_io_s:
            return []
        self._next_io_s = now + self.period_s
        out: list[PeerFrame] = []
        for p in self._peers:
            p.flush()
            p.poll(out, max_frames)
        return out

    def flush(self) -> None:
        """Send what is queued now."""
        for p in self._peers:
            p.flush()

    def close(self) -> None:
        for p in self._peers:
            p.close()


def _open_one(spec: str, buffer_bytes: int) -> _UdpPeer | _TcpServer:
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in ("udp", "udpout", "tcpin"):
        raise LinkError(f"--forward {spec}: expected udp:HOST:PORT (send to a ground station listening there) "
                        f"or tcpin:HOST:PORT (listen for ground stations)")
    host, port = parse_host_port(rest, spec=f"--forward {spec}", form=f"{scheme}:HOST:PORT",
                                 default_host="127.0.0.1" if scheme != "tcpin" else "0.0.0.0",
                                 allow_any_port=scheme == "tcpin")
    if scheme == "tcpin":
        return _TcpServer(spec, host, port, buffer_bytes)
    return _UdpPeer(spec, host, port)


def open_forwarder(specs: Sequence[str], *, buffer_bytes: int = DEFAULT_BUFFER_BYTES, period_s: float = DEFAULT_PERIOD_S,
                   clock: Callable[[], float] = time.monotonic) -> Forwarder:
    """Open every ``--forward`` endpoint (one INFO line each).

    Parameters
    ----------
    specs : sequence of str
        ``udp:HOST:PORT`` / ``udpout:HOST:PORT`` or ``tcpin:HOST:PORT`` (port 0: any free port).
    buffer_bytes : int
        A TCP client's unsent bytes at most; beyond, frames are dropped.
    period_s : float, s
        The endpoints' sends and reads at most this often (0: at every poll).
    clock : callable returning seconds
        Times ``period_s`` (wall time).

    Raises
    ------
    LinkError
        ``--forward tcpin:0.0.0.0:5760: cannot listen: Address already in use`` and the like,
        naming the option and the address (the endpoints already opened are closed again).
    """
    peers: list[_UdpPeer | _TcpServer] = []
    try:
        for spec in specs:
            peers.append(_open_one(spec, buffer_bytes))
    except LinkError:
        for p in peers:
            p.close()
        raise
    for p in peers:
        if isinstance(p, _TcpServer):
            host, port = p.address
            _log.info("forwarding MAVLink: %s (listening on %s:%d for ground stations)", p.name, host, port)
        else:
            _log.info("forwarding MAVLink: %s (sending to the ground station there)", p.name)
    return Forwarder(peers, period_s=period_s, clock=clock)
