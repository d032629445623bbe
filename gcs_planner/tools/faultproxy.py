"""A fault-injection UDP proxy: a bad radio link between a ground station and an aircraft.

It listens on one UDP address for a client (the ground station, or a SITL
that sends with ``--out``) and relays every datagram to a target address
(the SITL's ``udpin`` port, or a ground station's), and every reply back to
the client's last address, as a MAVLink UDP link does.  Each way it drops,
duplicates, delays (a fixed latency plus uniform jitter) and reorders
(holds a datagram back so that later ones overtake it) at configured rates,
all drawn from one seeded ``numpy.random.Generator``: the same traffic and
seed give the same faults.

From tests, as a thread with a clean stop::

    with FaultProxy(target=("127.0.0.1", sitl_port), to_target=Faults(loss=0.3),
                    to_client=Faults(loss=0.3), rng=np.random.default_rng(7)) as proxy:
        link = PymavlinkLink(f"udpout:127.0.0.1:{proxy.address[1]}")
        ...
        proxy.set_faults(to_target=Faults(loss=1.0), to_client=Faults(loss=1.0))  # cut the link

By hand::

    python -m gcs_planner.tools.faultproxy --listen 127.0.0.1:14551 --target 127.0.0.1:14550 \\
        --loss 0.3 [--duplicate 0.05] [--delay-ms 20] [--jitter-ms 10] [--reorder 0.05] [--seed 1]

Every rate option takes one value for both ways or ``TO_TARGET,TO_CLIENT``.
Datagrams are never split or merged.  Errors while forwarding (an ICMP port
unreachable from a target not yet up) are counted, not raised: the proxy is
a network, and networks lose packets.  Opening the sockets raises LinkError.
"""

from __future__ import annotations

__all__ = ["DirectionStats", "FaultProxy", "Faults", "main"]

import argparse
import heapq
import logging
import math
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, LinkError

_log = logging.getLogger(__name__)

_MAX_DATAGRAM = 65535
_POLL_S = 0.02
_BURST = 256


@dataclass(frozen=True, slots=True, kw_only=True)
class Faults:
    """The faults of one direction.

    Attributes
    ----------
    loss : float
        Probability that a datagram is dropped, [0, 1].
    duplicate : float
        Probability that a datagram that is kept is sent twice, [0, 1].
    delay_s : float, s
        Latency added to every datagram.
    jitter_s : float, s
        Extra latency, uniform in [0, jitter_s) per copy.
    reorder : float
        Probability that a copy is held back a further ``reorder_delay_s``, so
        that the datagrams after it overtake it, [0, 1].
    reorder_delay_s : float, s
    """

    loss: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_delay_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise InputError(f"{name} must be a probability in [0, 1], got {v!r}")
        for name in ("delay_s", "jitter_s", "reorder_delay_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 60.0):
                raise InputError(f"{name} must be between 0 and 60 s, got {v!r}")


@dataclass(slots=True)
class DirectionStats:
    """Counters of one direction (mutable)."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    overflow: int = 0
    send_errors: int = 0


def _resolve(addr: tuple[str, int], what: str) -> tuple[str, int]:
    host, port = addr
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise LinkError(f"fault proxy {what} {host}:{port}: bad port")
    return host, port


class FaultProxy:
    """A UDP relay with seeded faults each way, run in a background thread.

    Parameters
    ----------
    target : (host, port)
        Where datagrams from the client go.
    listen : (host, port)
        Where the client sends; port 0 picks a free one (see :attr:`address`).
    to_target, to_client : Faults
        The faults of each direction.
    rng : numpy.random.Generator
        Every random decision.
    clock : callable() -> float
        Monotonic seconds (delays are scheduled on it).
    max_queued : int
        Datagrams held for delay at most; more are dropped (``overflow``).

    Raises
    ------
    LinkError
        A socket cannot be opened or bound.
    """

    def __init__(
        self,
        *,
        target: tuple[str, int],
        listen: tuple[str, int] = ("127.0.0.1", 0),
        to_target: Faults = Faults(),
        to_client: Faults = Faults(),
        rng: np.random.Generator,
        clock: Callable[[], float] = time.monotonic,
        max_queued: int = 10_000,
    ) -> None:
        host_t, port_t = _resolve(target, "target")
        try:
            self.target = (socket.gethostbyname(host_t or "127.0.0.1"), port_t)
        except OSError as exc:
            raise LinkError(f"fault proxy target {host_t}:{port_t}: {exc}") from exc
        self._faults = {"to_target": to_target, "to_client": to_client}
        self._rng = rng
        self._clock = clock
        self._max_queued = max_queued
        self.stats = {"to_target": DirectionStats(), "to_client": DirectionStats()}
        self.client: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._counter = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        host, port = _resolve(listen, "listen")
        try:
            self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._front.bind((host, port))
            self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._back.bind((host if host not in ("", "0.0.0.0") else "127.0.0.1", 0))
        except OSError as exc:
            self._close_sockets()
            raise LinkError(f"fault proxy: cannot bind {host}:{port}: {exc.strerror or exc}") from exc
        for s in (self._front, self._back):
            s.setblocking(False)

    # ------------------------------------------------------------------ control

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the client should send to."""
        return self._front.getsockname()

    def faults(self) -> dict[str, Faults]:
        """The faults in force, by direction."""
        with self._lock:
            return dict(self._faults)

    def set_faults(self, *, to_target: Faults | None = None, to_client: Faults | None = None) -> None:
        """Change the faults while running (e.g. cut the link with loss 1.0)."""
        with self._lock:
            if to_target is not None:
                self._faults["to_target"] = to_target
            if to_client is not None:
                self._faults["to_client"] = to_client

    def start(self) -> FaultProxy:
        if self._thread is not None:
            raise RuntimeError("fault proxy already started")
        self._thread = threading.Thread(target=self._run, name="faultproxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (within one poll period) and close the sockets."""
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise RuntimeError("fault proxy thread did not stop")
        self._close_sockets()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close_sockets(self) -> None:
        for name in ("_front", "_back"):
            s = getattr(self, name, None)
            if s is not None:
                s.close()

    # ------------------------------------------------------------------ relay

    def _run(self) -> None:
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = self._clock()
            wait = _POLL_S
            if self._queue:
                wait = min(wait, max(0.0, self._queue[0][0] - now))
            try:
                ready, _, _ = select.select(socks, [], [], wait)
            except (OSError, ValueError):  # closed under us by stop()
                return
            for s in ready:
                self._drain(s)
            self._deliver_due(self._clock())

    def _drain(self, sock: socket.socket) -> None:
        for _ in range(_BURST):
            try:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ICMP errors surface here on Linux
                _log.debug("fault proxy: receive error %s", exc)
                return
            if sock is self._front:
                if self.client != addr:
                    _log.info("fault proxy: client %s:%d", addr[0], addr[1])
                    self.client = addr
                self._relay("to_target", data)
            elif addr == self.target:
                self._relay("to_client", data)

    def _relay(self, direction: str, data: bytes) -> None:
        st = self.stats[direction]
        st.received += 1
        with self._lock:
            f = self._faults[direction]
        rng = self._rng
        if f.loss > 0.0 and rng.random() < f.loss:
            st.dropped += 1
            return
        copies = 1
        if f.duplicate > 0.0 and rng.random() < f.duplicate:
            copies = 2
            st.duplicated += 1
        now = self._clock()
        for _ in range(copies):
            delay = f.delay_s + (rng.uniform(0.0, f.jitter_s) if f.jitter_s > 0.0 else 0.0)
            if f.reorder > 0.0 and rng.random() < f.reorder:
                delay += f.reorder_delay_s
                st.reordered += 1
            if delay <= 0.0 and not self._queue:
                self._send(direction, data)
                continue
            if len(self._queue) >= self._max_queued:
                st.overflow += 1
                continue
            self._counter += 1
            heapq.heappush(self._queue, (now + delay, self._counter, direction, data))

    def _deliver_due(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            self._send(direction, data)

    def _send(self, direction: str, data: bytes) -> None:
        st = self.stats[direction]
        if direction == "to_target":
            sock, dest = self._back, self.target
        else:
            sock, dest = self._front, self.client
            if dest is None:
                st.dropped += 1
                return
        try:
            sock.sendto(data, dest)
            st.forwarded += 1
        except OSError as exc:
            st.send_errors += 1
            _log.debug("fault proxy: send to %s failed: %s", dest, exc)


# --------------------------------------------------------------------------- CLI


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT")
    return host or "127.0.0.1", int(port)


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number or TO_TARGET,TO_CLIENT") from None
    if len(values) == 1:
        values *= 2
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number or TO_TARGET,TO_CLIENT")
    return values[0], values[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gcs_planner.tools.faultproxy",
        description="UDP proxy that drops, duplicates, delays and reorders datagrams each way (seeded).",
    )
    p.add_argument("--listen", type=_hostport, required=True, metavar="HOST:PORT", help="where the client sends (port 0: any)")
    p.add_argument("--target", type=_hostport, required=True, metavar="HOST:PORT", help="where datagrams are relayed")
    zero = (0.0, 0.0)
    p.add_argument("--loss", type=_pair, default=zero, metavar="P[,P]", help="drop probability (to target[,to client])")
    p.add_argument("--duplicate", type=_pair, default=zero, metavar="P[,P]", help="duplicate probability")
    p.add_argument("--delay-ms", type=_pair, default=zero, metavar="MS[,MS]", help="added latency")
    p.add_argument("--jitter-ms", type=_pair, default=zero, metavar="MS[,MS]", help="uniform extra latency")
    p.add_argument("--reorder", type=_pair, default=zero, metavar="P[,P]", help="probability a datagram is held back")
    p.add_argument("--reorder-delay-ms", type=_pair, default=(50.0, 50.0), metavar="MS[,MS]", help="how long (default 50)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stats-every", type=float, default=10.0, metavar="S", help="print counters every S seconds (0: never)")
    return p


def _faults_from_args(args: argparse.Namespace, i: int) -> Faults:
    return Faults(
        loss=args.loss[i],
        duplicate=args.duplicate[i],
        delay_s=args.delay_ms[i] / 1000.0,
        jitter_s=args.jitter_ms[i] / 1000.0,
        reorder=args.reorder[i],
        reorder_delay_s=args.reorder_delay_ms[i] / 1000.0,
    )


def _stats_line(proxy: FaultProxy) -> str:
    parts = []
    for name, st in proxy.stats.items():
        parts.append(
            f"{name}: {st.received} in, {st.forwarded} out, {st.dropped} dropped, "
            f"{st.duplicated} duplicated, {st.reordered} reordered"
        )
    return "; ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        proxy = FaultProxy(
            target=args.target,
            listen=args.listen,
            to_target=_faults_from_args(args, 0),
            to_client=_faults_from_args(args, 1),
            rng=np.random.default_rng(args.seed),
        )
    except (InputError, LinkError) as exc:
        print(f"faultproxy: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    host, port = proxy.address
    f = proxy.faults()
    print(f"faultproxy: listening on {host}:{port}, relaying to {args.target[0]}:{args.target[1]}", flush=True)
    print(f"faultproxy: to target {f['to_target']}; to client {f['to_client']}", flush=True)
    proxy.start()
    try:
        next_report = time.monotonic() + args.stats_every
        while not stop.wait(0.2):
            if args.stats_every > 0 and time.monotonic() >= next_report:
                next_report += args.stats_every
                print(f"faultproxy: {_stats_line(proxy)}", flush=True)
    finally:
        proxy.stop()
    print(f"faultproxy: {_stats_line(proxy)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
