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
"""

from __future__ import annotations

import hmac
import http.cookies
import ipaddress
import json
import logging
import secrets
import socket
import struct
import threading
import urllib.parse
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import TYPE_CHECKING, Any

from edge import ConfigError
from plugins.liveview.hub import Client, Hub
from plugins.liveview.ws import WebSocket, accept_key, valid_key

if TYPE_CHECKING:
    from plugins.liveview.options import ServerOptions

log = logging.getLogger("watchpose.liveview")

COOKIE = "watchpose_token"
SEND_TIMEOUT_S = 10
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
    ) -> None:
        host, port, token, allowed_origins = (
            options.host, options.port, options.token, options.allowed_origins
        )  # fmt: skip
        self.hub = hub
        self.host = host
        self.loopback = is_loopback(host)
        self.generated_token = not token and not self.loopback
        self.token = token or ("" if self.loopback else secrets.token_urlsafe(18))
        self.allowed_origins = {o.rstrip("/") for o in allowed_origins}
        self.on_message = on_message or (lambda client, obj: None)
        self.hello = hello or (lambda: {"type": "hello"})
        self.assets = load_assets()
        self.requests = 0
        self.refused = 0
        handler = _handler_class(self)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        server_cls = type(
            "Server", (ThreadingHTTPServer,), {"address_family": family, "daemon_threads": True}
        )
        try:
            self.httpd = server_cls((host, port), handler)
        except OSError as exc:
            raise ConfigError(
                f"sink.live-view: cannot listen on {host}:{port}: {exc.strerror or exc} "
                "(another live view running? sink.live-view.port=0 picks a free port)"
            ) from None
        self.port = int(self.httpd.server_address[1])
        self._thread = threading.Thread(
            target=self.httpd.serve_forever,
            kwargs={"poll_interval": 0.2},
            name="liveview-http",
            daemon=True,
        )

    @property
    def url(self) -> str:
        """The page's address (with the token when one is set)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        base = f"http://{host}:{self.port}/"
        return base + (f"?token={self.token}" if self.token else "")

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2.0)

    # -- checks ------------------------------------------------------------------------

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

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("live view http: " + format, *args)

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
            if not server.host_ok(self.headers.get("Host")):
                self._refuse(403, "host not allowed")
                return
            ok, from_query = server.token_ok(query, self.headers.get("Cookie"))
            if not ok:
                self._refuse(401, "access token required: open the address printed at start")
                return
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
