"""The live view's web server: one page and its assets, a WebSocket, a snapshot.

Standard library only (:mod:`http.server` + :mod:`plugins.liveview.ws`), in the device's
process. What it serves:

==================  ==============================================================
``/``               the page (``page/index.html``); ``/app.js``, ``/style.css``
``/ws``             the WebSocket: frames, state, alerts; commands from the page
``/snapshot.jpg``   the newest frame the page was sent, as JPEG
``/state.json``     the running session's description and the server's counters
==================  ==============================================================

Anything else is 404 — the assets are a fixed list read once from the package, so no
path (``/../``, ``%2e%2e``, absolute, encoded) can reach another file.

Security: the server binds to 127.0.0.1 by default. Bound to any other address it needs
an access token (``token``, or one generated and printed at start). With a token, every
request — page, assets, snapshot, WebSocket — must carry it, as ``?token=…`` (the page's
first load; the server then sets an HttpOnly, SameSite=Strict cookie so the assets and
the socket carry it) or that cookie, else 401; so the controls, which travel over the
socket, need it too. Without a token (loopback only) the ``Host`` header must name the
loopback address or ``localhost`` (no DNS rebinding). A WebSocket upgrade must come with
an ``Origin`` that is the page's own (``http://`` + ``Host``) or one of
``allowed_origins``, else 403 (no cross-site socket).

Against a crowd on the network: a connection that has not authenticated is closed after
:data:`IDLE_TIMEOUT_S` without a byte, and at most :data:`MAX_PENDING` such connections are
held at once (more are closed on accept); a token off loopback has at least
:data:`MIN_TOKEN_CHARS` characters (a generated one 128 random bits); an address that
sends 10 wrong tokens within a minute gets 429 for a minute
(:class:`plugins.liveview.ratelimit.FailureLimiter`). The token is never logged: request
lines are logged (at debug) with it replaced by ``…``.
"""

from __future__ import annotations

import hmac
import http.cookies
import ipaddress
import json
import logging
import math
import os
import re
import secrets
import socket
import struct
import threading
import time
import urllib.parse
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import TYPE_CHECKING, Any

from edge import ConfigError
from plugins.liveview.hub import Client, Hub
from plugins.liveview.ratelimit import FailureLimiter
from plugins.liveview.ws import WebSocket, accept_key, valid_key

if TYPE_CHECKING:
    from plugins.liveview.options import ServerOptions

log = logging.getLogger("watchpose.liveview")

COOKIE = "watchpose_token"
SEND_TIMEOUT_S = 10
# a connection that sends nothing for this long before it is authenticated is closed
IDLE_TIMEOUT_S = 10.0
# connections accepted but not yet authenticated, at most (600 idle sockets were 606
# server threads before this cap: a denial of service by anyone on the network)
MAX_PENDING = 64
MIN_TOKEN_CHARS = 16
TOKEN_BYTES = 16  # a generated token: 128 random bits
_TOKEN_IN_TEXT = re.compile(r"(token=)[^&\s\"';]*")


def redact(text: str) -> str:
    """``text`` with every ``token=VALUE`` (query or cookie) replaced by ``token=…``."""
    return _TOKEN_IN_TEXT.sub(r"\1…", text)


class _Server(ThreadingHTTPServer):
    """A threading HTTP server that holds at most ``max_pending`` connections that have
    not authenticated (one thread each); beyond that a new connection is closed at once."""

    daemon_threads = True
    max_pending = MAX_PENDING

    def server_activate(self) -> None:
        self._pending: set[Any] = set()
        self._pending_lock = threading.Lock()
        self.turned_away = 0
        super().server_activate()

    def process_request(self, request: Any, client_address: Any) -> None:
        with self._pending_lock:
            if len(self._pending) >= self.max_pending:
                self.turned_away += 1
                self.shutdown_request(request)
                return
            self._pending.add(request)
        super().process_request(request, client_address)

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.authenticated(request)

    def authenticated(self, request: Any) -> None:
        """``request`` passed the checks (or ended): it no longer counts as pending."""
        with self._pending_lock:
            self._pending.discard(request)

    @property
    def pending(self) -> int:
        with self._pending_lock:
            return len(self._pending)


ASSETS = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
CSP = (
    "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
    "style-src 'self'; script-src 'self'; frame-ancestors 'none'; base-uri 'none'"
)


TOKEN_ENV = "WATCHPOSE_TOKEN"


def resolve_token(token: str = "", token_file: str = "", env: dict[str, str] | None = None) -> str:
    """The access token from, in this order, ``token`` (config), the first line of
    ``token_file`` (``--token-file``: kept out of ``ps`` and shell history), or the
    ``WATCHPOSE_TOKEN`` environment variable; ``""`` when none is set. An unreadable or
    empty token file is one :class:`ConfigError`."""
    if token:
        return token
    if token_file:
        try:
            with open(token_file, encoding="utf-8") as fh:
                value = fh.readline().strip()
        except (OSError, UnicodeDecodeError) as exc:
            why = getattr(exc, "strerror", None) or exc
            raise ConfigError(
                f"sink.live-view.token_file {token_file}: cannot read: {why}"
            ) from None
        if not value:
            raise ConfigError(f"sink.live-view.token_file {token_file}: holds no token")
        return value
    return (os.environ if env is None else env).get(TOKEN_ENV, "").strip()


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def load_assets() -> dict[str, bytes]:
    """The page's files, read once from the package (the only files ever served)."""
    page = resources.files("plugins.liveview") / "page"
    return {name: (page / name).read_bytes() for name, _ in set(ASSETS.values())}


class LiveServer:
    """The HTTP + WebSocket server around a :class:`Hub`.

    ``on_message(client, obj)`` receives what pages send besides frame acks (commands,
    launcher requests); ``hello()`` gives the first message a page gets.
    """

    def __init__(
        self,
        hub: Hub,
        options: ServerOptions,
        on_message: Callable[[Client, dict[str, Any]], None] | None = None,
        hello: Callable[[], dict[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        max_pending: int = MAX_PENDING,
    ) -> None:
        host, port, token, allowed_origins = (
            options.host, options.port, options.token, options.allowed_origins
        )  # fmt: skip
        self.hub = hub
        self.idle_timeout_s = idle_timeout_s
        self.host = host
        self.loopback = is_loopback(host)
        if token and not self.loopback and len(token) < MIN_TOKEN_CHARS:
            raise ConfigError(
                f"sink.live-view.token: off loopback the access token needs at least "
                f"{MIN_TOKEN_CHARS} characters, got {len(token)} (leave it empty to have one "
                "generated)"
            )
        self.generated_token = not token and not self.loopback
        self.token = token or ("" if self.loopback else secrets.token_urlsafe(TOKEN_BYTES))
        self.limiter = FailureLimiter(clock=clock)
        self.allowed_origins = {o.rstrip("/") for o in allowed_origins}
        self.on_message = on_message or (lambda client, obj: None)
        self.hello = hello or (lambda: {"type": "hello"})
        self.assets = load_assets()
        self.requests = 0
        self.refused = 0
        handler = _handler_class(self)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        server_cls = type("Server", (_Server,), {"address_family": family})
        try:
            self.httpd = server_cls((host, port), handler)
        except OSError as exc:
            raise ConfigError(
                f"sink.live-view: cannot listen on {host}:{port}: {exc.strerror or exc} "
                "(another live view running? sink.live-view.port=0 picks a free port)"
            ) from None
        self.httpd.max_pending = max_pending
        self.port = int(self.httpd.server_address[1])
        self._thread = threading.Thread(
            target=self.httpd.serve_forever,
            kwargs={"poll_interval": 0.2},
            name="liveview-http",
            daemon=True,
        )

    @property
    def address(self) -> str:
        """The page's address without the token (what may be logged)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def url(self) -> str:
        """The page's address with the token when one is set (never logged)."""
        return self.address + (f"?token={self.token}" if self.token else "")

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self.hub.close()
        if self._thread.is_alive():  # shutdown() waits for serve_forever: only if it runs
            self.httpd.shutdown()
            self._thread.join(timeout=2.0)
        self.httpd.server_close()

    # -- checks ------------------------------------------------------------------------

    def token_presented(self, query: dict[str, list[str]], cookie_header: str | None) -> bool:
        """The request carried a token (right or wrong): a wrong one counts as a failure."""
        return "token" in query or f"{COOKIE}=" in (cookie_header or "")

    def token_ok(self, query: dict[str, list[str]], cookie_header: str | None) -> tuple[bool, bool]:
        """``(authorised, from_query)``: no token set, or the right one in the query or the
        cookie (compared in constant time)."""
        if not self.token:
            return True, False
        for given in query.get("token", []):
            if hmac.compare_digest(given.encode(), self.token.encode()):
                return True, True
        if cookie_header:
            jar = http.cookies.SimpleCookie()
            try:
                jar.load(cookie_header)
            except http.cookies.CookieError:
                return False, False
            morsel = jar.get(COOKIE)
            if morsel is not None and hmac.compare_digest(
                morsel.value.encode(), self.token.encode()
            ):
                return True, False
        return False, False

    def host_ok(self, host_header: str | None) -> bool:
        """Without a token only loopback names may be in ``Host`` (DNS rebinding)."""
        if self.token:
            return True
        if not host_header:
            return False
        name = host_header.rsplit(":", 1)[0] if not host_header.endswith("]") else host_header
        return is_loopback(name.strip("[]"))

    def origin_ok(self, origin: str | None, host_header: str | None) -> bool:
        """A WebSocket's ``Origin`` is the page's own or an allowed one."""
        if not origin:
            return False
        origin = origin.rstrip("/")
        if origin in self.allowed_origins:
            return True
        return bool(host_header) and hmac.compare_digest(origin, f"http://{host_header}")


def _handler_class(server: LiveServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "watchpose-liveview"
        sys_version = ""
        protocol_version = "HTTP/1.1"
        timeout = server.idle_timeout_s  # per read, until a WebSocket takes the connection

        def log_message(self, format: str, *args: Any) -> None:
            if log.isEnabledFor(logging.DEBUG):
                log.debug("live view http: %s", redact(format % args))

        def _plain(self, code: int, text: str, extra: dict[str, str] | None = None) -> None:
            body = (text + "\n").encode()
            self.send_response(code)
            self.send_header("Content-Type", "text/plain; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            for k, v in (extra or {}).items():
                self.send_header(k, v)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def _refuse(self, code: int, text: str) -> None:
            server.refused += 1
            self._plain(code, text)

        def do_POST(self) -> None:
            self._refuse(405, "method not allowed")

        do_PUT = do_DELETE = do_PATCH = do_OPTIONS = do_POST

        def do_HEAD(self) -> None:
            self.do_GET()

        def do_GET(self) -> None:
            server.requests += 1
            url = urllib.parse.urlsplit(self.path)
            query = urllib.parse.parse_qs(url.query)
            peer = str(self.client_address[0])
            wait = server.limiter.retry_after(peer)
            if wait > 0:
                server.refused += 1
                self._plain(429, "too many wrong access tokens; try again later",
                            {"Retry-After": str(math.ceil(wait))})  # fmt: skip
                return
            if not server.host_ok(self.headers.get("Host")):
                self._refuse(403, "host not allowed")
                return
            cookie = self.headers.get("Cookie")
            ok, from_query = server.token_ok(query, cookie)
            if not ok:
                if server.token_presented(query, cookie):
                    server.limiter.failed(peer)
                self._refuse(401, "access token required: open the address printed at start")
                return
            self.server.authenticated(self.connection)  # type: ignore[attr-defined]
            path = url.path
            if path == "/ws":
                self._websocket()
            elif path in ASSETS:
                name, ctype = ASSETS[path]
                self._send(200, ctype, server.assets[name], set_cookie=from_query)
            elif path == "/snapshot.jpg":
                jpeg = server.hub.latest_jpeg()
                if jpeg is None:
                    self._plain(404, "no frame yet")
                else:
                    self._send(200, "image/jpeg", jpeg)
            elif path == "/state.json":
                body = json.dumps(
                    {
                        "session": server.hub.session,
                        "status": server.hub.status,
                        "clients": server.hub.clients,
                        "frames_offered": server.hub.frames_offered,
                        "frames_encoded": server.hub.frames_encoded,
                    },
                    default=str,
                ).encode()
                self._send(200, "application/json", body)
            else:
                self._plain(404, "not found")

        def _send(self, code: int, ctype: str, body: bytes, set_cookie: bool = False) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("Referrer-Policy", "no-referrer")
            self.send_header("X-Frame-Options", "DENY")
            self.send_header("Content-Security-Policy", CSP)
            if set_cookie and server.token:
                self.send_header(
                    "Set-Cookie", f"{COOKIE}={server.token}; Path=/; HttpOnly; SameSite=Strict"
                )
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def _websocket(self) -> None:
            h = self.headers
            if (
                "websocket" not in (h.get("Upgrade") or "").lower()
                or "upgrade" not in (h.get("Connection") or "").lower()
            ):
                self._plain(426, "this address takes WebSocket upgrades", {"Upgrade": "websocket"})
                return
            if not server.origin_ok(h.get("Origin"), h.get("Host")):
                self._refuse(403, "origin not allowed")
                return
            key = h.get("Sec-WebSocket-Key")
            if h.get("Sec-WebSocket-Version") != "13" or not valid_key(key):
                self._plain(400, "bad WebSocket handshake", {"Sec-WebSocket-Version": "13"})
                return
            assert key is not None
            self.send_response(101, "Switching Protocols")
            self.send_header("Upgrade", "websocket")
            self.send_header("Connection", "Upgrade")
            self.send_header("Sec-WebSocket-Accept", accept_key(key))
            self.end_headers()
            self.wfile.flush()
            self.close_connection = True
            self.connection.settimeout(None)
            self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # a page that stops reading is dropped after SEND_TIMEOUT_S (reads never time out)
            self.connection.setsockopt(
                socket.SOL_SOCKET, socket.SO_SNDTIMEO, struct.pack("ll", SEND_TIMEOUT_S, 0)
            )
            ws = WebSocket(self.connection, self.rfile)
            peer = f"{self.client_address[0]}:{self.client_address[1]}"
            server.hub.serve_client(ws, peer, server.hello(), server.on_message)

    return Handler
