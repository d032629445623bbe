"""The HOST:PORT part of a connection string, with messages that say what is wrong.

One parser for every connection string the project reads: the ground
station's MAVLink links (``--connect udp:HOST:PORT``), the track feed
(``--tracks udpin:HOST:PORT``) and ``gcs-sitl``'s endpoints (``--out`` and
``--listen``).  No sockets are opened here.
"""

from __future__ import annotations

__all__ = ["PORT_MAX", "parse_host_port"]

import re

from ..errors import LinkError

PORT_MAX = 65535
_INTEGER = re.compile(r"[+-]?[0-9]+")


def parse_host_port(rest: str, *, spec: str, form: str, default_host: str, allow_any_port: bool = False) -> tuple[str, int]:
    """Split ``HOST:PORT`` (the part of a connection string after the scheme).

    Parameters
    ----------
    rest : str
        ``127.0.0.1:14550``, ``:14550`` (the default host), ``[::1]:14550``.
    spec : str
        The whole string as the user gave it, with the option if useful
        (``--connect udp:127.0.0.1:70000``): every message starts with it.
    form : str
        The expected form for the message, e.g. ``udp:HOST:PORT``.
    default_host : str
        The host when none is given.
    allow_any_port : bool
        Accept port 0 (the OS picks a free one): only for a socket that listens.

    Returns
    -------
    (host, port) : (str, int)

    Raises
    ------
    LinkError
        ``--connect udp:127.0.0.1:70000: port 70000 is out of range 1-65535``
        and the like: no colon, no port, a port that is not a whole number,
        or one out of range.
    """
    host, sep, port = rest.rpartition(":")
    if not sep:
        raise LinkError(f"{spec}: expected {form} (no ':' before a port)")
    text = port.strip()
    low = 0 if allow_any_port else 1
    span = f"1-{PORT_MAX}"
    if not text:
        raise LinkError(f"{spec}: no port after the last ':' (expected {form})")
    if not _INTEGER.fullmatch(text):
        raise LinkError(f"{spec}: port {text!r} is not a whole number (expected {form}, port {span})")
    number = int(text)
    if number == 0 and not allow_any_port:
        raise LinkError(f"{spec}: port 0 is out of range {span} (port 0, any free port, is only for a listening socket)")
    if not low <= number <= PORT_MAX:
        raise LinkError(f"{spec}: port {number} is out of range {span}")
    return (host.strip("[]") or default_host), number
