"""Open the simulator's sockets: one set of ports per vehicle, or one shared.

Connection specs (as for ArduPilot SITL and MAVProxy):

* ``udp:HOST:PORT`` or ``udpout:HOST:PORT`` - send to a ground station there
  (``--out``);
* ``udpin:HOST:PORT`` - listen; replies go to the last sender (``--listen``);
* ``tcpin:HOST:PORT`` (or ``tcp:HOST:PORT`` given to ``--listen``) - a TCP
  server like ArduPilot's port 5760, one client at a time.

Layout ``per-vehicle`` gives vehicle ``i`` the port ``PORT + 10 i`` of every
spec (ArduPilot's ``-I`` instances: 5760, 5770, 5780); ``shared`` puts every
vehicle on the one port, told apart by sysid.
"""

from __future__ import annotations

__all__ = ["Layout", "open_endpoints", "port_for"]

from collections.abc import Sequence
from typing import Literal

from gcs_planner.errors import LinkError, SitlError
from gcs_planner.mavlink.hostport import PORT_MAX, parse_host_port
from gcs_planner.mavlink.link import PymavlinkLink

from .sim import Simulation

Layout = Literal["per-vehicle", "shared"]


def port_for(spec: str, index: int, layout: Layout) -> str:
    """The connection string of vehicle ``index`` for ``spec`` under ``layout``."""
    scheme, _, rest = spec.partition(":")
    host = rest.rpartition(":")[0]
    try:
        _, port = parse_host_port(
            rest, spec=spec, form=f"{scheme}:HOST:PORT", default_host="",
            allow_any_port=layout == "shared" and scheme in ("udpin", "tcpin"),  # one listening port: 0 picks a free one
        )
    except LinkError as exc:
        raise SitlError(str(exc)) from None
    p = port + (10 * index if layout == "per-vehicle" else 0)
    if p > PORT_MAX:
        raise SitlError(f"{spec}: vehicle {index} would need port {p}, above {PORT_MAX} (per-vehicle ports are PORT + 10 i)")
    return f"{scheme}:{host}:{p}"


def _normalise(spec: str, role: Literal["out", "listen"]) -> str:
    scheme, _, rest = spec.partition(":")
    table = {"out": {"udp": "udpout", "udpout": "udpout", "tcp": "tcp"}, "listen": {"udpin": "udpin", "udp": "udpin", "tcpin": "tcpin", "tcp": "tcpin"}}
    mapped = table[role].get(scheme)
    if mapped is None:
        raise SitlError(f"--{role} {spec}: unsupported scheme {scheme!r} (use {', '.join(sorted(table[role]))})")
    try:  # say what is wrong with the port in the user's own words
        parse_host_port(rest, spec=f"--{role} {spec}", form=f"{scheme}:HOST:PORT", default_host="", allow_any_port=role == "listen")
    except LinkError as exc:
        raise SitlError(str(exc)) from None
    return f"{mapped}:{rest}"


def open_endpoints(
    sim: Simulation, *, outs: Sequence[str] = (), listens: Sequence[str] = (), layout: Layout = "per-vehicle"
) -> list[str]:
    """Open and attach every link; return their connection strings.

    Raises
    ------
    SitlError
        A malformed spec, or a port that cannot be opened (in use).
    """
    opened: list[str] = []
    specs = [_normalise(s, "out") for s in outs] + [_normalise(s, "listen") for s in listens]
    try:
        for spec in specs:
            if layout == "shared":
                link = PymavlinkLink(port_for(spec, 0, layout), source_system=sim.sysids()[0], source_component=1)
                sim.attach(link)
                opened.append(link.connection)
                continue
            for i, sysid in enumerate(sim.sysids()):
                link = PymavlinkLink(port_for(spec, i, layout), source_system=sysid, source_component=1)
                sim.attach(link, [i])
                opened.append(link.connection)
    except LinkError as exc:
        sim.close()
        raise SitlError(str(exc)) from exc
    return opened
