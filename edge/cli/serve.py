"""``watchpose serve``: the device's web page, up between sessions; runs start from it.

The live view (the ``live-view`` sink, or the sink named by ``--view``) opens its page as
the process's shared one (``sink.serve(launcher)``); every session started here — from
the page's *Start* buttons, or at once with ``--start`` (a device that boots straight
into its web view) — shows on that page, and its *Stop* ends it. Runs take the settings
of ``--config`` / ``--set`` like ``watchpose collect``; each writes to its own folder
``RUNS/MODE-YYYYmmdd-HHMMSS``.

Modes: ``collect`` (:func:`edge.cli.collect.build_session`) and any other sub-command
module that offers ``build_session(host, cfg) -> Session`` and is listed in
:data:`MODES` (``localize`` once it exists).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edge.cli.common import add_session_arguments, host_for, load_config
from edge.errors import ConfigError, InputError
from edge.host.control import Command
from edge.host.hookspecs import PluginContext, Subcommands
from edge.host.loop import Session
from edge.host.registry import PluginHost

log = logging.getLogger("watchpose.serve")

# sub-command modules a run can be started from; used when they offer build_session
MODES = ("collect", "localize")


def available_modes() -> dict[str, Callable[..., Session]]:
    """``mode → build_session`` for the modes whose module exists and offers it."""
    out = {}
    for mode in MODES:
        try:
            module = importlib.import_module(f"edge.cli.{mode}")
        except ImportError:
            continue
        build = getattr(module, "build_session", None)
        if callable(build):
            out[mode] = build
    return out


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "serve",
        help="keep the live view page up and start or stop runs from it",
        description=(
            "Serve the device's live view page and keep it up between sessions; the page's "
            "Start buttons start a run (collect, localize) with the settings of --config / "
            "--set, Stop ends it. Each run writes to RUNS/MODE-DATE-TIME. The page is on "
            "127.0.0.1 unless --host says otherwise; off loopback an access token of at "
            "least 16 characters is required (--token-file FILE or the WATCHPOSE_TOKEN "
            "environment variable, or one generated and printed once).\n\n"
            "  watchpose serve --config configs/demo.toml --start collect\n"
            "  watchpose serve --host 0.0.0.0 --port 8321   # a phone on the device's network"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_session_arguments(p)
    g = p.add_argument_group("serve")
    g.add_argument("--runs", metavar="DIR", default="runs", help="where runs write (default runs/)")
    g.add_argument(
        "--host", dest="bind", help="address to listen on (sink.live-view.host; default 127.0.0.1)"
    )
    g.add_argument("--port", type=int, help="port (sink.live-view.port; default 8321, 0 = any)")
    g.add_argument(
        "--token-file",
        metavar="FILE",
        help="read the access token from FILE (sink.live-view.token_file; or set WATCHPOSE_TOKEN)",
    )
    g.add_argument(
        "--token",
        help="access token (sink.live-view.token); visible to every user in `ps`: prefer "
        "--token-file or WATCHPOSE_TOKEN",
    )
    g.add_argument(
        "--view", default="live-view", metavar="SINK", help="the sink that serves the page"
    )
    g.add_argument("--start", metavar="MODE", help="start a run of MODE at once (collect, …)")
    g.add_argument("--once", action="store_true", help="exit when the first run has ended")
    p.set_defaults(func=run)


class Launcher:
    """Starts and stops the runs of ``watchpose serve`` (one at a time, each on its own
    thread); the page's station is told of every change through :attr:`on_change`."""

    def __init__(self, args: argparse.Namespace, view: str) -> None:
        self.args = args
        self.view = view
        self.builders = available_modes()
        self.on_change: Callable[[], None] | None = None
        self.session: Session | None = None
        self.mode: str | None = None
        self.out: Path | None = None
        self.last = ""
        self.runs = 0
        self.finished = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def modes(self) -> list[str]:
        return list(self.builders)

    def status(self) -> dict[str, Any]:
        return {"running": self.mode, "out": str(self.out) if self.out else None, "last": self.last}

    def start(self, mode: str) -> str:
        with self._lock:
            if self.session is not None:
                raise InputError(f"a {self.mode} run is going: stop it first")
            build = self.builders.get(mode)
            if build is None:
                raise InputError(f"no run mode {mode!r}; modes: " + ", ".join(self.builders))
            out = Path(self.args.runs) / f"{mode}-{time.strftime('%Y%m%d-%H%M%S')}"
            cfg = load_config(self.args, {"session.out": str(out)})
            if self.view not in cfg.session.sinks:
                cfg.session.sinks.append(self.view)
            host = host_for(cfg, self.args)
            session = build(host, cfg)  # ConfigError: one line on the page, nothing started
            self.session, self.mode, self.out = session, mode, out
            self.runs += 1
            self._thread = threading.Thread(
                target=self._run, args=(session, mode), name=f"run-{mode}"
            )
            self._thread.start()
        log.info("serve: %s run started → %s", mode, out)
        return f"{mode} started → {out}"

    def _run(self, session: Session, mode: str) -> None:
        try:
            summary = session.run()
            self.last = (
                f"{mode} ended: {summary.end_reason}, {summary.processed} frames, "
                f"{summary.kept_words()}"
            )
        except Exception as exc:  # a run that fails must not take the page down
            log.exception("serve: the %s run failed", mode)
            self.last = f"{mode} failed: {exc}"
        with self._lock:
            self.session, self.mode = None, None
        log.info("serve: %s", self.last)
        if self.on_change is not None:
            self.on_change()
        self.finished.set()

    def stop(self) -> str:
        session = self.session
        if session is None:
            raise InputError("no run is going")
        session.control.submit(Command("stop", source="serve"))
        return f"stopping the {self.mode} run"

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)


def run(args: argparse.Namespace) -> int:
    flags: dict[str, Any] = {}
    if args.token is not None:
        log.warning("serve: --token is visible to every user in `ps`; use --token-file or "
                    "WATCHPOSE_TOKEN")  # fmt: skip
    for key, attr in (("host", "bind"), ("port", "port"), ("token", "token"),
                      ("token_file", "token_file")):  # fmt: skip
        value = getattr(args, attr)
        if value is not None:
            flags[f"sink.{args.view}.{key}"] = value
    args.overrides = list(args.overrides) + [
        f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in flags.items()
    ]
    cfg = load_config(args)
    host: PluginHost = host_for(cfg, args)
    ctx = PluginContext(host=host, config=cfg.to_dict())
    view = host.create("sink", args.view, ctx, cfg.options("sink", args.view))
    if not callable(getattr(view, "serve", None)):
        raise ConfigError(f"sink '{args.view}' cannot serve a page (it has no serve())")
    launcher = Launcher(args, args.view)
    if not launcher.modes():
        raise ConfigError("no run mode is installed")
    if args.start and args.start not in launcher.modes():  # before the page is up
        raise ConfigError(f"--start {args.start!r}: no such run mode; modes: "
                          + ", ".join(launcher.modes()))  # fmt: skip
    view.serve(launcher)  # prints the page's address (with the token only where safe)
    print(f"watchpose serve: the page is up; runs write to {args.runs}", flush=True)
    stop = threading.Event()

    def on_signal(
        signum: int, _frame: object
    ) -> None:  # Ctrl-C / SIGTERM: end the run cleanly, then the page
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():  # signals reach only main
        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.start:
            launcher.start(args.start)
        while not stop.is_set():
            if args.once and launcher.runs and launcher.finished.is_set():
                break
            stop.wait(0.2)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if launcher.session is not None:
            launcher.stop()
        launcher.join(timeout=30.0)
        view.shutdown()
    print(f"watchpose serve: {launcher.last or 'no run'}", flush=True)
    return 0
