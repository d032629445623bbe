"""The MAVLink link boundary: send and receive whole messages, nothing else.

One interface, :class:`Link`, and two implementations:

* :class:`PymavlinkLink` - a real link over a connection string as pymavlink
  and MAVProxy users know them (``udp:``/``udpin:`` listen, ``udpout:`` send,
  ``tcp:`` connect, ``tcpin:`` serve, a serial device ``/dev/ttyUSB0,57600``),
  speaking MAVLink 2 with the ``ardupilotmega`` dialect as a given source
  system and component.
* :class:`MemoryLink` - an in-memory pair for tests (:meth:`MemoryLink.pair`).
  Messages travel as real encoded bytes through pymavlink's codec, so CRCs,
  sequence numbers and field rounding are honest; faults (drop, duplicate,
  delay/reorder) can be scripted per message type.

Importing this module selects MAVLink 2 for pymavlink (``MAVLINK20=1`` and the
``ardupilotmega`` dialect), as MAVProxy does.

Malformed frames (bad prefix, CRC errors) never reach the caller: ``recv``
skips them, counts them in ``stats.bad_frames`` and logs them at debug level.
Messages with unknown ids are returned (type ``UNKNOWN_<id>``) so a dispatcher
can log and ignore them.

MAVLink 2 signing (:mod:`gcs_planner.mavlink.signing`): give a link a
:class:`~gcs_planner.mavlink.signing.SigningPolicy` (``signing=`` or
:meth:`enable_signing`) and it signs everything ``send`` encodes; incoming
frames are verified (signature first, then the replay check), and with
``require=True`` whatever is not validly signed is dropped and counted in
``stats.dropped_unsigned``.  ``write`` sends raw bytes as they are (unsigned
unless they were signed before).
"""

from __future__ import annotations

__all__ = [
    "Fault",
    "Link",
    "LinkStats",
    "MavMessage",
    "MemoryLink",
    "PymavlinkLink",
    "mavlink2",
    "open_link",
]

import errno
import logging
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from ..errors import LinkError  # noqa: E402
from .hostport import parse_host_port  # noqa: E402
from .signing import LinkSigning, SignatureVerifier, SigningPolicy  # noqa: E402

mavutil.set_dialect("ardupilotmega")

MavMessage = mavlink2.MAVLink_message

_log = logging.getLogger(__name__)


@runtime_checkable
class Link(Protocol):
    """A bidirectional MAVLink message link.

    ``send`` encodes with the link's own source system and component; ``write``
    puts raw bytes on the wire (pre-encoded frames from another source system,
    or deliberately malformed bytes in tests).
    """

    def send(self, msg: MavMessage) -> None: ...

    def write(self, data: bytes) -> None: ...

    def recv(self, timeout_s: float = 0.0) -> MavMessage | None: ...

    def close(self) -> None: ...


@dataclass(slots=True)
class LinkStats:
    """Counters of one link end (mutable)."""

    sent: int = 0
    received: int = 0
    bad_frames: int = 0
    dropped_unsigned: int = 0


def _codec(source_system: int, source_component: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav


def _is_bad(msg: MavMessage) -> bool:
    return msg.get_type() == "BAD_DATA"


# --------------------------------------------------------------------------- pymavlink


class _TcpServer(mavutil.mavtcpin):
    """pymavlink's ``tcpin:`` with end-of-stream detection, so a client that
    disconnects is replaced by the next one (as ArduPilot's TCP ports do)."""

    def recv(self, n: int | None = None) -> bytes:  # noqa: D401 - pymavlink signature
        if not self.port:
            try:
                self.port, _addr = self.listen.accept()
            except (BlockingIOError, InterruptedError):
                return b""
            self.port.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)
            self.port.setblocking(False)
            self.fd = self.port.fileno()
        try:
            data = self.port.recv(n or self.mav.bytes_needed())
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno not in (errno.ECONNRESET, errno.EPIPE, errno.ETIMEDOUT):
                raise
            data = b""
        if not data:
            _log.info("tcpin %s: client disconnected", self.listen_addr)
            self.port.close()
            self.port = None
            self.fd = self.listen.fileno()
        return data


_RECONNECT_FIRST_S = 0.5
_RECONNECT_MAX_S = 10.0
_CONNECT_TIMEOUT_S = 5.0


class _Reconnect:
    """When to try a dead stream link again, and what to say about it.

    An outage is reported once (a WARNING line); attempts follow after
    ``first_s``, doubling to ``max_s`` (as MAVProxy retries a link).  The
    outage ends, with an INFO line, when the new connection delivers data: a
    peer that accepts and closes again at once stays one outage, with the
    attempts backing off.
    """

    def __init__(self, name: str, clock: Callable[[], float], *, first_s: float = _RECONNECT_FIRST_S, max_s: float = _RECONNECT_MAX_S) -> None:
        self.name = name
        self.clock = clock
        self.first_s = first_s
        self.max_s = max_s
        self.wait_s = first_s
        self.next_try_s = 0.0
        self.down_since_s: float | None = None
        self.attempts = 0
        self.outages = 0

    def lost(self, why: str) -> None:
        now = self.clock()
        if self.down_since_s is None:
            self.down_since_s = now
            self.outages += 1
            _log.warning(
                "link %s: %s; reconnecting (after %.1f s, doubling to %.0f s)", self.name, why, self.first_s, self.max_s
            )
        else:
            _log.debug("link %s: %s", self.name, why)
        self.failed()

    def failed(self) -> None:
        self.next_try_s = self.clock() + self.wait_s
        self.wait_s = min(self.max_s, 2.0 * self.wait_s)

    def due(self) -> bool:
        return self.clock() >= self.next_try_s

    def attempt(self) -> None:
        self.attempts += 1

    def traffic(self) -> None:
        """Data arrived: an outage in progress is over."""
        if self.down_since_s is not None:
            _log.info("link %s: reconnected after %.1f s", self.name, self.clock() - self.down_since_s)
            self.down_since_s = None
            self.wait_s = self.first_s


class _TcpClient(mavutil.mavtcp):
    """pymavlink's ``tcp:`` that never prints, reconnecting with backoff.

    pymavlink's own client prints ``EOF on TCP socket`` on stdout at every
    read of a closed connection and never reconnects (without
    ``autoreconnect``, whose connect blocks and sleeps).  This one reports a
    closed or reset connection once (:class:`_Reconnect`), reconnects without
    blocking (non-blocking connect, polled at every ``recv`` and ``write``)
    and drops what is sent while it is down, as a radio out of range does.
    The first connection is made at once: a refusal then is the user's error.
    """

    def __init__(self, device: str, *, name: str, source_system: int, source_component: int, clock: Callable[[], float]) -> None:
        self.reconnect_state = _Reconnect(name, clock)
        self._connecting: tuple[socket.socket, float] | None = None
        self.dropped_while_down = 0
        super().__init__(device, source_system=source_system, source_component=source_component, retries=1)

    def do_connect(self) -> None:  # the first connection (pymavlink calls it from __init__)
        self.port = socket.create_connection(self.destination_addr, timeout=_CONNECT_TIMEOUT_S)
        self._ready(self.port)

    def _ready(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)
        self.port = sock
        self.fd = sock.fileno()
        if hasattr(self, "mav"):  # a partial frame of the old connection is not continued by the new one
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _lost(self, why: str) -> None:
        if self.port is not None:
            self.port.close()
        self.port = None
        self.fd = None
        self.reconnect_state.lost(why)

    def _poll_connect(self) -> None:
        """Advance a reconnection without blocking."""
        rs = self.reconnect_state
        if self._connecting is None:
            if not rs.due():
                return
            rs.attempt()
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setblocking(False)
            try:
                err = sock.connect_ex(self.destination_addr)
            except OSError as exc:  # a name that no longer resolves
                sock.close()
                _log.debug("link %s: reconnect: %s", rs.name, exc)
                rs.failed()
                return
            if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY):
                sock.close()
                _log.debug("link %s: reconnect: %s", rs.name, os.strerror(err))
                rs.failed()
                return
            self._connecting = (sock, rs.clock())
        sock, started = self._connecting
        _, writable, _ = select.select([], [sock], [], 0)
        if not writable:
            if rs.clock() - started > _CONNECT_TIMEOUT_S:
                self._connecting = None
                sock.close()
                _log.debug("link %s: reconnect timed out", rs.name)
                rs.failed()
            return
        self._connecting = None
        err = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            sock.close()
            _log.debug("link %s: reconnect: %s", rs.name, os.strerror(err))
            rs.failed()
            return
        _log.debug("link %s: TCP connected again", rs.name)
        self._ready(sock)

    def recv(self, n: int | None = None) -> bytes:  # noqa: D401 - pymavlink signature
        if self.port is None:
            self._poll_connect()
            if self.port is None:
                return b""
        try:
            data = self.port.recv(n or self.mav.bytes_needed())
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            self._lost(f"TCP connection failed: {exc.strerror or exc}")
            return b""
        if not data:
            self._lost("TCP connection closed by the peer")
            return b""
        self.reconnect_state.traffic()
        return data

    def write(self, buf: bytes) -> None:
        if self.port is None:
            self._poll_connect()
            if self.port is None:
                self.dropped_while_down += 1
                return
        try:
            self.port.send(buf)
        except (BlockingIOError, InterruptedError):
            self.dropped_while_down += 1
        except OSError as exc:
            self._lost(f"TCP connection failed: {exc.strerror or exc}")

    def close(self) -> None:
        if self._connecting is not None:
            self._connecting[0].close()
            self._connecting = None
        if self.port is not None:
            self.port.close()
            self.port = None


def _open_serial(connection: str, *, source_system: int, source_component: int, clock: Callable[[], float]) -> mavutil.mavfile:
    """A serial device ``DEVICE[,BAUD]`` (57600 baud when not given), as pymavlink opens it."""
    device, _, baud_text = connection.partition(",")
    baud_text = baud_text.strip()
    if baud_text and not baud_text.isdigit() or (baud_text and int(baud_text) <= 0):
        raise LinkError(f"{connection}: baud rate {baud_text!r} is not a positive whole number (expected DEVICE,BAUD, e.g. /dev/ttyUSB0,57600)")
    baud = int(baud_text) if baud_text else 57600
    try:
        import serial  # noqa: F401, PLC0415 - pyserial: pymavlink imports it only for serial links
    except ImportError as exc:
        raise LinkError(f"{connection}: serial links need pyserial (pip install pyserial)") from exc
    if not device.upper().startswith("COM") and not os.path.exists(device):
        raise LinkError(f"{connection}: serial device {device} does not exist (is the radio plugged in?)")
    try:
        return _Serial(device, baud=baud, name=connection, source_system=source_system, source_component=source_component, clock=clock)
    except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise LinkError(f"{connection}: cannot open serial device {device}: {why}") from exc


class _Serial(mavutil.mavserial):
    """pymavlink's serial link that never prints: a device that fails (a USB
    radio unplugged) is reported once and reopened with backoff (:class:`_Reconnect`)."""

    def __init__(self, device: str, *, baud: int, name: str, source_system: int, source_component: int, clock: Callable[[], float]) -> None:
        self.reconnect_state = _Reconnect(name, clock)
        super().__init__(device, baud=baud, source_system=source_system, source_component=source_component)

    def _dead(self, why: str) -> None:
        self.portdead = True
        self.reconnect_state.lost(f"serial device failed: {why}")

    def _reopen(self) -> None:
        import serial  # noqa: PLC0415

        rs = self.reconnect_state
        if not rs.due():
            return
        rs.attempt()
        try:
            port = serial.Serial(self.device, self.baud, timeout=0, dsrdtr=False, rtscts=False, xonxoff=False)
        except (OSError, ValueError) as exc:
            _log.debug("link %s: reopen: %s", rs.name, exc)
            rs.failed()
            return
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - the old handle of a vanished device
            pass
        self.port = port
        self.fd = port.fileno()
        self.portdead = False

    def recv(self, n: int | None = None) -> bytes:  # noqa: D401 - pymavlink signature
        if self.portdead:
            self._reopen()
            if self.portdead:
                return b""
        try:
            data = super().recv(n)
        except Exception as exc:  # noqa: BLE001 - pyserial raises several types for an unplugged device
            self._dead(str(exc))
            return b""
        if data:
            self.reconnect_state.traffic()
        return data

    def write(self, buf: bytes) -> int:
        if self.portdead:
            return -1
        try:
            return self.port.write(bytes(buf))
        except Exception as exc:  # noqa: BLE001
            self._dead(str(exc))
            return -1


def _split_hostport(rest: str, scheme: str) -> tuple[str, int]:
    return parse_host_port(
        rest, spec=f"{scheme}:{rest}", form=f"{scheme}:HOST:PORT", default_host="0.0.0.0",
        allow_any_port=scheme in ("udp", "udpin", "tcpin"),  # listening sockets: port 0 picks a free one
    )


class PymavlinkLink:
    """A real MAVLink 2 link over a pymavlink connection string.

    Parameters
    ----------
    connection : str
        ``udp:HOST:PORT`` or ``udpin:HOST:PORT`` (listen; replies go to the last
        sender), ``udpout:HOST:PORT`` (send there), ``tcp:HOST:PORT`` (connect),
        ``tcpin:HOST:PORT`` (serve one client at a time), or a serial device
        ``/dev/ttyUSB0,57600``.
    source_system, source_component : int
        Identity stamped on every message ``send`` encodes.
    signing : SigningPolicy, optional
        Sign what ``send`` encodes and screen what arrives (module docstring).
    clock : callable returning seconds
        Times the reconnection backoff of ``tcp:`` and serial links.

    Raises
    ------
    LinkError
        The connection string is malformed (the message says what is wrong,
        e.g. a port out of range), or the socket or device cannot be opened
        (the OS error is chained).

    Notes
    -----
    Nothing here prints (pymavlink's own TCP and serial links do, on stdout).
    A ``tcp:`` connection that the peer closes or resets, and a serial device
    that fails, are reported once as a WARNING log line and reconnected
    without blocking, after 0.5 s and then doubling to 10 s between attempts
    (as MAVProxy retries a link); what is sent meanwhile is dropped.  An INFO
    line says when data flows again.
    """

    def __init__(
        self,
        connection: str,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningPolicy | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.connection = connection
        self.source_component = source_component
        self.stats = LinkStats()
        self.signing: LinkSigning | None = None
        scheme, _, rest = connection.partition(":")
        try:
            if scheme == "tcpin":
                _split_hostport(rest, scheme)
                self._conn = _TcpServer(rest, source_system=source_system, source_component=source_component)
            elif scheme == "tcp":
                _split_hostport(rest, scheme)
                self._conn = _TcpClient(
                    rest, name=connection, source_system=source_system, source_component=source_component, clock=clock
                )
            elif scheme in ("udp", "udpin", "udpout"):
                _split_hostport(rest, scheme)
                self._conn = mavutil.mavlink_connection(
                    connection,
                    source_system=source_system,
                    source_component=source_component,
                    input=scheme != "udpout",
                    retries=1,
                )
            elif connection.startswith("/") or connection.upper().startswith("COM"):
                self._conn = _open_serial(connection, source_system=source_system, source_component=source_component, clock=clock)
            else:
                raise LinkError(f"{connection}: unknown connection string (udp:, udpin:, udpout:, tcp:, tcpin: or a serial device)")
        except LinkError:
            raise
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise LinkError(f"{connection}: cannot open: {why}") from exc
        self._conn.mav.robust_parsing = True
        self.mav: mavlink2.MAVLink = self._conn.mav
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self._pending: deque[MavMessage] = deque()
        if signing is not None:
            self.enable_signing(signing)

    def enable_signing(self, policy: SigningPolicy, *, verifier: SignatureVerifier | None = None) -> None:
        """Sign from now on, and screen incoming frames under ``policy``.

        ``verifier``: one shared by several links (a replay on any is caught).
        """
        self.signing = LinkSigning(policy, name=self.connection, verifier=verifier)
        self.signing.configure(self._conn.mav)

    @property
    def address(self) -> tuple[str, int] | None:
        """The local (host, port) the socket is bound to, when it is a socket."""
        sock = getattr(self._conn, "listen", None) or getattr(self._conn, "port", None)
        if isinstance(sock, socket.socket):
            return sock.getsockname()
        return None

    def send(self, msg: MavMessage) -> None:
        """Encode ``msg`` with this link's identity (and signature) and send it."""
        if self.signing is not None:
            self.signing.before_send(self._conn.mav)
        self._conn.mav.send(msg)
        self.stats.sent += 1

    def write(self, data: bytes) -> None:
        """Send raw bytes (already-encoded frames)."""
        self._conn.write(data)
        self.stats.sent += 1

    def recv(self, timeout_s: float = 0.0) -> MavMessage | None:
        """The next valid message, waiting at most ``timeout_s`` seconds of wall time.

        Returns
        -------
        message or None
            None when nothing valid arrived in time.
        """
        deadline = time.monotonic() + timeout_s if timeout_s > 0 else 0.0
        while True:
            msg = self._recv_datagram() if self._datagrams else self._conn.recv_msg()
            if msg is not None:
                if _is_bad(msg):
                    self.stats.bad_frames += 1
                    _log.debug("%s: dropped malformed frame: %s", self.connection, msg.reason)
                    continue
                if self.signing is not None and not self.signing.admit(msg):
                    self.stats.dropped_unsigned += 1
                    continue
                self.stats.received += 1
                return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._conn.select(remaining)

    def _recv_datagram(self) -> MavMessage | None:
        """The next message of a UDP link, parsing each datagram on its own.

        A UDP datagram carries whole frames, so whatever partial frame is left
        at its end is dropped: a sender (hostile or broken) that ends a
        datagram inside a frame cannot make the parser swallow the next
        sender's genuine frame, as one shared stream parser would.
        """
        while not self._pending:
            data = self._conn.recv()
            if not data:
                return None
            self._pending.extend(self.mav.parse_buffer(data) or ())
            if self.mav.buf_len() > 0:
                self.stats.bad_frames += 1
                _log.debug("%s: dropped a partial frame at the end of a datagram", self.connection)
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
            self.mav.have_prefix_error = False
        return self._pending.popleft()

    def close(self) -> None:
        self._conn.close()


def open_link(
    connection: str,
    *,
    source_system: int = 255,
    source_component: int = 190,
    signing: SigningPolicy | None = None,
) -> PymavlinkLink:
    """Open a :class:`PymavlinkLink` (see its parameters)."""
    return PymavlinkLink(connection, source_system=source_system, source_component=source_component, signing=signing)


# --------------------------------------------------------------------------- in memory


FaultKind = Literal["drop", "duplicate", "delay"]


@dataclass(slots=True)
class Fault:
    """A scripted fault on frames one end sends.

    Attributes
    ----------
    kind : "drop", "duplicate" or "delay"
        ``delay`` holds the frame back until ``after`` later frames have been
        delivered, which reorders them.
    msg_type : str or None
        Only frames of this message type (``MISSION_ACK``); None for any.
    count : int
        How many matching frames it still applies to.
    after : int
        For ``delay``: how many later frames overtake the held one.
    """

    kind: FaultKind
    msg_type: str | None = None
    count: int = 1
    after: int = 1


@dataclass(slots=True)
class _Held:
    data: bytes
    wait: int


@dataclass(slots=True, eq=False)
class _Pipe:
    frames: deque[bytes] = field(default_factory=deque)
    cond: threading.Condition = field(default_factory=threading.Condition)
    closed: bool = False


class MemoryLink:
    """One end of an in-memory link; build both ends with :meth:`pair`.

    Every message is encoded to bytes with this end's codec and parsed by the
    peer's, exactly as over a socket.  ``inject`` scripts faults on what this
    end sends.
    """

    def __init__(self, *, source_system: int, source_component: int, inbox: _Pipe, outbox: _Pipe) -> None:
        self.mav = _codec(source_system, source_component)
        self.source_component = source_component
        self._parser = _codec(source_system, source_component)
        self._inbox = inbox
        self._outbox = outbox
        self._pending: deque[MavMessage] = deque()
        self._faults: list[Fault] = []
        self._held: list[_Held] = []
        self.stats = LinkStats()
        self.sent_types: list[str] = []
        self.signing: LinkSigning | None = None

    def enable_signing(self, policy: SigningPolicy, *, verifier: SignatureVerifier | None = None) -> None:
        """Sign from now on, and screen incoming frames under ``policy`` (see PymavlinkLink)."""
        self.signing = LinkSigning(policy, name=f"memory link {self.mav.srcSystem}", verifier=verifier)
        self.signing.configure(self.mav)

    @classmethod
    def pair(
        cls,
        *,
        a_system: int = 255,
        a_component: int = 190,
        b_system: int = 1,
        b_component: int = 1,
    ) -> tuple[MemoryLink, MemoryLink]:
        """Two connected ends: (ground station side, vehicle side) by default."""
        ab, ba = _Pipe(), _Pipe()
        a = cls(source_system=a_system, source_component=a_component, inbox=ba, outbox=ab)
        b = cls(source_system=b_system, source_component=b_component, inbox=ab, outbox=ba)
        return a, b

    def inject(self, kind: FaultKind, *, msg_type: str | None = None, count: int = 1, after: int = 1) -> None:
        """Script a fault on the next ``count`` frames of ``msg_type`` this end sends."""
        self._faults.append(Fault(kind=kind, msg_type=msg_type, count=count, after=after))

    def send(self, msg: MavMessage) -> None:
        if self.signing is not None:
            self.signing.before_send(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent_types.append(msg.get_type())
        self._deliver(buf, msg.get_type())

    def write(self, data: bytes) -> None:
        self._deliver(bytes(data), None)

    def _deliver(self, buf: bytes, msg_type: str | None) -> None:
        self.stats.sent += 1
        copies = [buf]
        for fault in self._faults:
            if fault.count > 0 and (fault.msg_type is None or fault.msg_type == msg_type):
                fault.count -= 1
                if fault.kind == "drop":
                    copies = []
                elif fault.kind == "duplicate":
                    copies = [buf, buf]
                else:
                    self._held.append(_Held(data=buf, wait=fault.after))
                    copies = []
                break
        self._faults = [f for f in self._faults if f.count > 0]
        out: list[bytes] = []
        for data in copies:
            out.append(data)
            for held in self._held:
                held.wait -= 1
            out.extend(h.data for h in self._held if h.wait <= 0)
            self._held = [h for h in self._held if h.wait > 0]
        with self._outbox.cond:
            self._outbox.frames.extend(out)
            self._outbox.cond.notify_all()

    def release_held(self) -> None:
        """Deliver every frame held back by a ``delay`` fault now."""
        with self._outbox.cond:
            self._outbox.frames.extend(h.data for h in self._held)
            self._outbox.cond.notify_all()
        self._held = []

    def recv(self, timeout_s: float = 0.0) -> MavMessage | None:
        deadline = time.monotonic() + timeout_s
        while True:
            while self._pending:
                msg = self._pending.popleft()
                if _is_bad(msg):
                    self.stats.bad_frames += 1
                    _log.debug("memory link: dropped malformed frame: %s", msg.reason)
                    continue
                if self.signing is not None and not self.signing.admit(msg):
                    self.stats.dropped_unsigned += 1
                    continue
                self.stats.received += 1
                return msg
            with self._inbox.cond:
                if not self._inbox.frames:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self._inbox.closed:
                        return None
                    self._inbox.cond.wait(remaining)
                    continue
                data = self._inbox.frames.popleft()
            self._pending.extend(self._parser.parse_buffer(data) or ())

    def close(self) -> None:
        with self._outbox.cond:
            self._outbox.closed = True
            self._outbox.cond.notify_all()
