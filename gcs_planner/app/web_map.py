"""The live web map wired to a daemon: ``--web``, ``--web-token``, ``--web-control`` (README, "Live web map").

:func:`open_web_map` checks the token rules and starts the
:class:`~gcs_planner.web.server.WebServer` (its own thread) before the daemon
is built, so that a bad address or token file fails at once;
:meth:`WebMap.attach` then serves the daemon and returns the
:class:`~gcs_planner.web.state.StatePublisher` the caller runs on the
daemon's loop (``Daemon.run``'s ``on_step``, or the demo's ``on_daemon``
hook).  The
controls are parsed where they arrive
(:meth:`~.controls.ControlRequest.from_json`, ``source`` ``web HOST:PORT`` of
the requester) and queued to the daemon's :class:`~.controls.ControlQueue`.

Token rules: a loopback address serves read-only without a token; any other
address, and ``--web-control`` even on loopback, need one: ``--web-token
FILE``'s, or one generated here (:attr:`WebMap.generated`: the CLI prints it
once).
"""

from __future__ import annotations

__all__ = ["WebMap", "open_web_map", "start_web_map"]

import logging
from concurrent.futures import Future
from typing import Any

from .controls import ControlRequest
from .daemon import Daemon
from ..web.server import WebServer, generate_token, is_loopback, parse_address, read_token
from ..web.state import StateHub, StatePublisher

_log = logging.getLogger("gcs_planner.web")


class WebMap:
    """A web map: bound first (:func:`open_web_map`, before the daemon is built, so that a bad address or
    token file fails at once), then :meth:`attach`-ed to the daemon.

    Attributes
    ----------
    server : WebServer
    hub : StateHub
    control : bool
        ``--web-control``.
    generated : bool
        The token was generated (not read from ``--web-token``): tell the user.
    publisher : StatePublisher or None
        After :meth:`attach`: call it on the daemon's loop on every pass.
    """

    def __init__(self, server: WebServer, hub: StateHub, *, control: bool, generated: bool) -> None:
        self.server = server
        self.hub = hub
        self.control = control
        self.generated = generated
        self.publisher: StatePublisher | None = None

    @property
    def url(self) -> str:
        """The page's address, with the token when one is needed."""
        return self.server.url()

    def attach(self, daemon: Daemon, *, source: str = "daemon", tile_url: str | None = None) -> StatePublisher:
        """Serve ``daemon``: its scene and a first state now; returns the publisher to run on its loop."""
        publisher = StatePublisher(daemon, self.hub, source=source, tile_url=tile_url)
        publisher.publish()  # the page has a state at once
        if self.control:
            def submit(doc: Any, who: str) -> Future[str]:
                return daemon.controls.submit(ControlRequest.from_json(doc, source=who))

            self.server.submit = submit
        self.publisher = publisher
        bound = self.server.bound
        assert bound is not None
        _log.info("web map listening on %s: %s (%s%s)", bound.text, self.server.url(with_token=False),
                  "controls on" if self.control else "read-only",
                  ", token required" if self.server.token else "",
                  extra={"fields": {"event": "web", "address": bound.text, "control": self.control,
                                    "token": self.server.token is not None}})
        return publisher

    def stop(self) -> None:
        self.server.stop()


def open_web_map(*, address: str | None, token_file: str | None = None, control: bool = False) -> WebMap:
    """Check the token rules (module docstring) and bind the map's server; :meth:`WebMap.attach` it next.

    Raises
    ------
    WebError
        A bad ``--web`` address, an unreadable or empty token file, or an address that cannot be bound.
    """
    addr = parse_address(address)
    token = read_token(token_file) if token_file else None
    generated = False
    if token is None and (control or not is_loopback(addr.host)):
        token, generated = generate_token(), True
    hub = StateHub()
    server = WebServer(hub, addr, token=token, control=control)
    server.start()
    return WebMap(server, hub, control=control, generated=generated)


def start_web_map(daemon: Daemon, *, address: str | None, token_file: str | None = None, control: bool = False,
                  source: str = "daemon", tile_url: str | None = None) -> WebMap:
    """:func:`open_web_map`, then :meth:`WebMap.attach` to ``daemon`` (call on the daemon's loop thread)."""
    web = open_web_map(address=address, token_file=token_file, control=control)
    try:
        web.attach(daemon, source=source, tile_url=tile_url)
    except BaseException:
        web.stop()
        raise
    return web
