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
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from ..errors import LinkError  # noqa: E402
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


def _split_hostport(rest: str, scheme: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not (0 <= int(port) <= 65535):
        raise LinkError(f"{scheme}:{rest}: expected {scheme}:HOST:PORT")
    return host or "0.0.0.0", int(port)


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

    Raises
    ------
    LinkError
        The connection string is malformed, or the socket or device cannot be
        opened (the OS error is chained).
    """

    def __init__(
        self,
        connection: str,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningPolicy | None = None,
    ) -> None:
        self.connection = connection
        self.stats = LinkStats()
        self.signing: LinkSigning | None = None
        scheme, _, rest = connection.partition(":")
        try:
            if scheme == "tcpin":
                _split_hostport(rest, scheme)
                self._conn = _TcpServer(rest, source_system=source_system, source_component=source_component)
            elif scheme in ("udp", "udpin", "udpout", "tcp"):
                _split_hostport(rest, scheme)
                self._conn = mavutil.mavlink_connection(
                    connection,
                    source_system=source_system,
                    source_component=source_component,
                    input=scheme != "udpout",
                    retries=1,
                )
            elif connection.startswith("/") or connection.upper().startswith("COM"):
                device, _, baud = connection.partition(",")
                self._conn = mavutil.mavlink_connection(
                    device,
                    baud=int(baud) if baud else 57600,
                    source_system=source_system,
                    source_component=source_component,
                )
            else:
                raise LinkError(f"{connection}: unknown connection string (udp:, udpin:, udpout:, tcp:, tcpin: or a serial device)")
        except LinkError:
            raise
        except (OSError, ValueError) as exc:
            raise LinkError(f"{connection}: cannot open: {exc}") from exc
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
