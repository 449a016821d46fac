"""A live view *station*: the web server, its hub, the session it shows and the launcher.

One station serves one address. A ``collect --live-view`` session opens its own and
closes it at the end. ``watchpose serve`` opens one that outlives its sessions (the
*shared* station, :func:`shared`): the live-view sink of every session it starts attaches
to it instead of opening another, so the page stays up between runs.

What a page may send (JSON text messages):

* ``{"type": "command", "name": "pause", "args": {}, "id": 7}`` — one of the host's
  commands (:data:`edge.COMMANDS`), submitted through the session's command channel
  (``ctx.control``); every page gets the ``{"type": "ack", …}`` with ``id``, ``ok`` and the
  message, once the loop applied it;
* ``{"type": "start", "mode": "collect"}`` / ``{"type": "stop_run"}`` — under
  ``watchpose serve``: start a run, or stop the running one.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol

from edge import COMMANDS, Ack, Command, WatchPoseError
from plugins.liveview.hub import Client, Hub
from plugins.liveview.options import ServerOptions
from plugins.liveview.server import LiveServer

log = logging.getLogger("watchpose.liveview")


class Controls(Protocol):
    """The session's command channel (:class:`edge.host.control.ControlChannel`)."""

    def submit(self, command: Command) -> Future[Ack]: ...


class Launcher(Protocol):
    """What ``watchpose serve`` gives the station: runs started and stopped from the page;
    the station sets ``on_change`` and the launcher calls it when a run ends."""

    on_change: Callable[[], None] | None

    def modes(self) -> list[str]: ...

    def start(self, mode: str) -> str: ...

    def stop(self) -> str: ...

    def status(self) -> dict[str, Any]: ...


class Station:
    """See the module docstring; ``controls`` False makes the page view-only."""

    def __init__(self, options: ServerOptions | None = None) -> None:
        o = options or ServerOptions()
        self.hub = Hub(
            jpeg_quality=o.jpeg_quality, max_width=o.max_width, max_in_flight=o.max_in_flight
        )
        self.controls_enabled = o.controls
        self.control: Controls | None = None
        self.launcher: Launcher | None = None
        self._lock = threading.Lock()
        try:
            self.server = LiveServer(
                self.hub,
                o,
                on_message=self.on_message,
                hello=self.hello,
            )
        except BaseException:
            self.hub.close()
            raise

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> None:
        """Serve; the address is logged without the token, and the URL with the token is
        printed once on standard output — never logged (the log may end in a journal) —
        when the token was generated (the operator has no other way to learn it) or
        standard output is a terminal. A token given by file, environment or config is
        not printed into a pipe or a service's journal."""
        self.server.start()
        s = self.server
        log.info("live view: %s%s", s.address, " (access token required)" if s.token else "")
        if s.generated_token:
            print(f"live view: {s.url}  (access token generated for this run)", flush=True)
        elif s.token and sys.stdout.isatty():
            print(f"live view: {s.url}", flush=True)
        elif not s.token:
            print(f"live view: {s.address}", flush=True)

    def close(self) -> None:
        self.server.close()

    def hello(self) -> dict[str, Any]:
        """The first message a page gets: what it may do and the clock offset
        (``mono_to_unix_ns``: add to a ``t_ns`` on this process's monotonic clock to get
        Unix time — the bench uses it to measure capture-to-display latency)."""
        launcher = self.launcher
        return {
            "type": "hello",
            "controls": self.controls_enabled,
            "commands": list(COMMANDS),
            "launcher": None
            if launcher is None
            else {"modes": launcher.modes(), **launcher.status()},
            "mono_to_unix_ns": time.time_ns() - time.monotonic_ns(),
        }

    # -- the session shown --------------------------------------------------------------

    def attach(self, session: dict[str, Any], control: Controls | None) -> None:
        with self._lock:
            self.control = control
        self.hub.set_session(
            {
                "type": "session",
                "running": True,
                "controls": self.controls_enabled and control is not None,
                **session,
            }
        )

    def detach(self, summary: dict[str, Any]) -> None:
        with self._lock:
            self.control = None
        self.hub.status = {"type": "ended", "summary": summary}
        self.hub.set_session(None)
        self.hub.broadcast({"type": "ended", "summary": summary})
        self.launcher_status()

    def launcher_status(self) -> None:
        launcher = self.launcher
        if launcher is not None:
            self.hub.broadcast({"type": "launcher", "modes": launcher.modes(), **launcher.status()})

    # -- what pages send ----------------------------------------------------------------

    def on_message(self, client: Client, obj: dict[str, Any]) -> None:
        kind = obj.get("type")
        if kind == "command":
            self._command(client, obj)
        elif kind in ("start", "stop_run"):
            self._launch(client, obj)
        else:
            self.hub.send_to(client, {"type": "error", "message": f"unknown message type {kind!r}"})

    def _refuse(self, client: Client, obj: dict[str, Any], message: str) -> None:
        self.hub.send_to(
            client,
            {
                "type": "ack",
                "id": obj.get("id"),
                "name": obj.get("name"),
                "ok": False,
                "message": message,
            },
        )

    def _command(self, client: Client, obj: dict[str, Any]) -> None:
        name = obj.get("name")
        args = obj.get("args") or {}
        if not self.controls_enabled:
            self._refuse(client, obj, "this live view is view-only (sink.live-view.controls)")
            return
        with self._lock:
            control = self.control
        if control is None:
            self._refuse(client, obj, "no session is running")
            return
        if not isinstance(name, str) or not isinstance(args, dict):
            self._refuse(client, obj, "a command has a name and an args object")
            return
        future = control.submit(Command(name, dict(args), source=f"web {client.peer}"))

        def done(f: Future[Ack]) -> None:
            ack = f.result()
            self.hub.broadcast(
                {
                    "type": "ack",
                    "id": obj.get("id"),
                    "name": name,
                    "ok": ack.ok,
                    "message": ack.message,
                    "frame": ack.frame,
                }
            )

        future.add_done_callback(done)

    def _launch(self, client: Client, obj: dict[str, Any]) -> None:
        launcher = self.launcher
        if launcher is None or not self.controls_enabled:
            self._refuse(client, obj, "runs are started with `watchpose serve`")
            return
        try:
            if obj.get("type") == "start":
                message = launcher.start(str(obj.get("mode", "collect")))
            else:
                message = launcher.stop()
            ok = True
        except WatchPoseError as exc:
            message, ok = str(exc), False
        self.hub.broadcast(
            {
                "type": "ack",
                "id": obj.get("id"),
                "name": obj.get("type"),
                "ok": ok,
                "message": message,
            }
        )
        self.launcher_status()


# the station of `watchpose serve`, which every session's live-view sink attaches to
_shared: Station | None = None
_shared_lock = threading.Lock()


def shared() -> Station | None:
    return _shared


def set_shared(station: Station | None) -> None:
    global _shared
    with _shared_lock:
        _shared = station
