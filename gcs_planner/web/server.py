"""The live web map's HTTP server: aiohttp in its own thread, on its own event loop.

Routes (README, "Live web map"):

``GET /`` and ``GET /static/...``
    The page and its assets (shipped in the package, no token needed).
``GET /api/scene``
    The static part: origin, area, buildings (:func:`~.state.scene_document`),
    plus ``control`` (whether the controls are enabled).
``GET /api/state``
    The newest state document (:class:`~.state.StateHub`; 503 before the first).
``GET /api/events``
    Server-sent events: a ``state`` event with the document whenever a new one
    is published, at most one every :data:`~.state.PUBLISH_PERIOD_S`.
``POST /api/control``
    With controls enabled only (else 403): a JSON request handed to the
    ``submit`` callable, whose future the loop completes; 200 with
    ``{"ok": true, "message": ...}`` or 400 with ``{"ok": false, "message": ...}``.

Every route but the page and its assets needs the token when one is set:
``Authorization: Bearer TOKEN`` or ``?token=TOKEN`` (EventSource sets no
headers); a missing or wrong one is a 401, compared in constant time.
"""

from __future__ import annotations

__all__ = ["WebAddress", "WebServer", "generate_token", "is_loopback", "parse_address", "read_token"]

import asyncio
import hmac
import ipaddress
import json
import logging
import os
import secrets
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from aiohttp import web

from ..errors import ControlError, WebError
from .state import PUBLISH_PERIOD_S, StateHub

_log = logging.getLogger("gcs_planner.web")

DEFAULT_ADDRESS = "127.0.0.1:8080"
_STATIC = ("index.html", "app.js", "style.css")
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}
_CONTROL_TIMEOUT_S = 10.0
_SSE_POLL_S = 0.1
_SSE_KEEPALIVE_S = 15.0

Submit = Callable[[Any, str], "Future[str]"]
"""``submit(doc, source)``: parse a control request (raising ControlError) and queue it; the loop's answer."""


@dataclass(frozen=True, slots=True, kw_only=True)
class WebAddress:
    """Where the server listens (``--web HOST:PORT``; port 0: any free port)."""

    host: str
    port: int

    @property
    def text(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


def parse_address(spec: str | None) -> WebAddress:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6), ``:PORT`` or ``HOST``; None or empty: ``127.0.0.1:8080``.

    Raises
    ------
    WebError
        Not a port number 0-65535.
    """
    text = (spec or "").strip() or DEFAULT_ADDRESS
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        port_text = rest[1:] if rest.startswith(":") else "8080"
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    elif ":" in text:  # a bare IPv6 address
        host, port_text = text, "8080"
    else:
        host, port_text = text, "8080"
    host = host or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise WebError(f"--web {text}: {port_text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise WebError(f"--web {text}: port {port} is not 0-65535")
    return WebAddress(host=host, port=port)


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost`` counts)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def read_token(path: str | Path) -> str:
    """The token held in a file (``--web-token FILE``; surrounding white space dropped).

    Raises
    ------
    WebError
        The file is missing, unreadable or empty (the message names it).
    """
    try:
        token = Path(path).read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise WebError(f"--web-token {path}: cannot read the token: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise WebError(f"--web-token {path}: not a text file") from None
    if not token:
        raise WebError(f"--web-token {path}: the file is empty (it must hold the token)")
    if any(c.isspace() for c in token):
        raise WebError(f"--web-token {path}: the token holds white space (one line, one word)")
    return token


def generate_token() -> str:
    """A fresh random token (URL-safe, 32 bytes of randomness)."""
    return secrets.token_urlsafe(32)


def _static_bytes(name: str) -> bytes:
    return resources.files("gcs_planner.web").joinpath("static", name).read_bytes()


class WebServer:
    """The map's server (module docstring); :meth:`start` binds and returns, :meth:`stop` ends it.

    Parameters
    ----------
    hub : StateHub
    address : WebAddress
    token : str or None
        Required on every route but the page; None: no token (loopback, read-only only).
    control : bool
        ``--web-control``: ``POST /api/control`` is served (else 403).
    submit : callable(doc, source) -> Future[str], optional
        Where control requests go; settable later (:attr:`submit`: until then, 503).
    """

    def __init__(self, hub: StateHub, address: WebAddress, *, token: str | None = None, control: bool = False,
                 submit: Submit | None = None) -> None:
        if token is None and not is_loopback(address.host):
            raise WebError(f"--web {address.text}: not a loopback address: a token is required (--web-token FILE, "
                           f"or let one be generated)")
        if control and token is None:
            raise WebError("--web-control: a token is required (--web-token FILE, or let one be generated)")
        self.hub = hub
        self.address = address
        self.token = token
        self.control = control
        self.submit = submit
        self.bound: WebAddress | None = None
        self.requests = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._stopping: asyncio.Event | None = None
        self._static = {name: _static_bytes(name) for name in _STATIC}

    # ------------------------------------------------------------------ lifecycle

    def start(self, *, timeout_s: float = 10.0) -> WebAddress:
        """Bind and serve in a thread; returns the bound address (the real port when 0 was asked).

        Raises
        ------
        WebError
            The address cannot be bound (in use, not this machine's).
        """
        ready = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            asyncio.set_event_loop(loop)
            try:
                loop.run_until_complete(self._bind())
            except BaseException as exc:  # noqa: BLE001 - handed to start()
                failure.append(exc)
                ready.set()
                loop.close()
                return
            ready.set()
            try:
                loop.run_until_complete(self._serve())
            finally:
                loop.close()

        self._thread = threading.Thread(target=main, name="gcs-web", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise WebError(f"--web {self.address.text}: the server did not start in {timeout_s:.0f} s")
        if failure:
            exc = failure[0]
            self._thread.join(1.0)
            if isinstance(exc, OSError):
                why = os.strerror(exc.errno) if exc.errno else str(exc)
                raise WebError(f"--web {self.address.text}: cannot listen there: {why}") from None
            raise WebError(f"--web {self.address.text}: cannot start the server: {exc}") from None
        assert self.bound is not None
        return self.bound

    def stop(self, *, timeout_s: float = 5.0) -> None:
        """Stop serving (open event streams end); idempotent."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None or not thread.is_alive():
            return
        if self._stopping is not None:
            loop.call_soon_threadsafe(self._stopping.set)
        thread.join(timeout_s)

    def url(self, *, with_token: bool = True) -> str:
        """The page's address (``http://HOST:PORT/``, ``?token=...`` when one is set)."""
        a = self.bound or self.address
        host = "127.0.0.1" if a.host in ("0.0.0.0", "") else ("[::1]" if a.host == "::" else
                                                               f"[{a.host}]" if ":" in a.host else a.host)
        query = f"?token={self.token}" if with_token and self.token else ""
        return f"http://{host}:{a.port}/{query}"

    async def _bind(self) -> None:
        app = web.Application(middlewares=[self._auth])
        app.router.add_get("/", self._page)
        app.router.add_get("/static/{name}", self._asset)
        app.router.add_get("/api/scene", self._scene)
        app.router.add_get("/api/state", self._state)
        app.router.add_get("/api/events", self._events)
        app.router.add_post("/api/control", self._control)
        self._stopping = asyncio.Event()
        runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        site = web.TCPSite(runner, self.address.host, self.address.port)  # SO_REUSEADDR: a restart binds again at once
        try:
            await site.start()
        except BaseException:
            await runner.cleanup()
            raise
        self._runner = runner
        addresses = runner.addresses
        host, port = addresses[0][:2] if addresses else (self.address.host, self.address.port)
        self.bound = WebAddress(host=str(host), port=int(port))

    async def _serve(self) -> None:
        assert self._stopping is not None and self._runner is not None
        await self._stopping.wait()
        await self._runner.cleanup()

    # ------------------------------------------------------------------ handlers

    @web.middleware
    async def _auth(self, request: web.Request, handler: Callable[[web.Request], Any]) -> web.StreamResponse:
        self.requests += 1
        if self.token is not None and request.path.startswith("/api/"):
            given = request.query.get("token", "")
            header = request.headers.get("Authorization", "")
            if header.startswith("Bearer "):
                given = header[len("Bearer "):].strip()
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return web.json_response({"ok": False, "message": "a valid token is required (Authorization: Bearer "
                                          "TOKEN, or ?token=TOKEN)"}, status=401)
        return await handler(request)

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(body=self._static["index.html"], content_type="text/html", charset="utf-8",
                            headers={"Cache-Control": "no-store"})

    async def _asset(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in self._static:
            raise web.HTTPNotFound()
        return web.Response(body=self._static[name], content_type=_TYPES[Path(name).suffix], charset="utf-8",
                            headers={"Cache-Control": "no-store"})

    async def _scene(self, request: web.Request) -> web.Response:
        scene = json.loads(self.hub.scene() or b"{}")
        scene["control"] = self.control
        return web.json_response(scene)

    async def _state(self, request: web.Request) -> web.Response:
        _, data = self.hub.latest()
        if data is None:
            return web.json_response({"ok": False, "message": "no state yet: the daemon is starting"}, status=503)
        return web.Response(body=data, content_type="application/json", headers={"Cache-Control": "no-store"})

    async def _events(self, request: web.Request) -> web.StreamResponse:
        assert self._stopping is not None
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store",
                                           "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        loop = asyncio.get_running_loop()
        sent = 0
        last_send = -1e18
        last_write = loop.time()
        try:
            await resp.write(b"retry: 1000\n\n")
            while not self._stopping.is_set():
                version, data = self.hub.latest()
                now = loop.time()
                if data is not None and version != sent and now - last_send >= PUBLISH_PERIOD_S:
                    await resp.write(b"event: state\ndata: " + data + b"\n\n")
                    sent, last_send, last_write = version, now, now
                elif now - last_write >= _SSE_KEEPALIVE_S:
                    await resp.write(b": keep-alive\n\n")
                    last_write = now
                try:
                    await asyncio.wait_for(self._stopping.wait(), _SSE_POLL_S)
                except TimeoutError:
                    pass
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return resp

    async def _control(self, request: web.Request) -> web.Response:
        if not self.control:
            return web.json_response({"ok": False, "message": "the controls are off: start with --web-control"},
                                     status=403)
        if self.submit is None:
            return web.json_response({"ok": False, "message": "the daemon is starting"}, status=503)
        peer = request.transport.get_extra_info("peername") if request.transport is not None else None
        source = f"web {peer[0]}:{peer[1]}" if peer else "web"
        try:
            doc = await request.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            return web.json_response({"ok": False, "message": "the body is not JSON"}, status=400)
        try:
            future = self.submit(doc, source)
            message = await asyncio.wait_for(asyncio.wrap_future(future), _CONTROL_TIMEOUT_S)
        except ControlError as exc:
            return web.json_response({"ok": False, "message": str(exc)}, status=400)
        except TimeoutError:
            return web.json_response({"ok": False, "message": "the daemon did not answer in time"}, status=503)
        return web.json_response({"ok": True, "message": message})
