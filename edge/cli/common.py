"""Options shared by the commands that build a session from config + flags."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any, cast

from edge.errors import ConfigError
from edge.files import write_json
from edge.host import config as config_mod
from edge.host.loop import Session
from edge.host.registry import PluginHost, factory_options


def add_session_arguments(p: argparse.ArgumentParser) -> None:
    """The config file, ``--set`` overrides and the common session flags."""
    g = p.add_argument_group("session")
    g.add_argument(
        "--config", "-c", metavar="FILE", help="TOML config file (see `watchpose config show`)"
    )
    g.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config key, e.g. --set session.max_frames=100 or "
        "--set camera.NAME.KEY=VALUE (repeatable)",
    )
    g.add_argument("--camera", metavar="NAME", help="camera plugin (see `watchpose plugins`)")
    g.add_argument(
        "--tracker", metavar="NAME", help="tracker plugin, e.g. aruco, apriltag, artoolkit"
    )
    g.add_argument(
        "--sink", dest="sinks", action="append", metavar="NAME", help="sink plugin (repeatable)"
    )
    g.add_argument(
        "--motion-source",
        metavar="NAME",
        help="motion source (IMU) plugin, e.g. sim-imu, wt901; options in [motion_source.NAME]",
    )
    g.add_argument("--rig", metavar="FILE", help="marker rig file (JSON)")
    g.add_argument("--intrinsics", metavar="FILE", help="camera intrinsics (JSON or OpenCV YAML)")
    g.add_argument("--out", metavar="DIR", help="output folder")
    g.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    g.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")


def session_flags(args: argparse.Namespace) -> dict[str, Any]:
    """CLI flags as dotted config keys (None = not given)."""
    return {
        "session.camera": args.camera,
        "session.tracker": args.tracker,
        "session.sinks": args.sinks,
        "session.motion_source": getattr(args, "motion_source", None),
        "session.rig": args.rig,
        "session.intrinsics": args.intrinsics,
        "session.out": args.out,
        "session.max_frames": args.max_frames,
        "session.duration_s": args.duration,
    }


def plugin_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The config keys plugins set from the flags they added to this sub-command
    (``watchpose_config_overrides``; see :func:`edge.cli.app.add_plugin_arguments`).

    Empty when the parser was not built with a plugin host (``args.host``) or knows no
    sub-command name; two plugins setting one key to different values is a ConfigError.
    """
    host = getattr(args, "host", None)
    command = getattr(args, "command_name", None)
    if host is None or command is None:
        return {}
    out: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for plugin, result in host.call_each("watchpose_config_overrides", command=command, args=args):
        for key, value in (result or {}).items():
            if value is None:
                continue
            if key in out and out[key] != value:
                raise ConfigError(
                    f"{key}: plugin {owner[key]!r} sets {out[key]!r}, plugin {plugin!r} "
                    f"sets {value!r}; give one of their flags"
                )
            out[key] = value
            owner[key] = plugin
    return out


def load_config(args: argparse.Namespace, extra: dict[str, Any] | None = None) -> config_mod.Config:
    """The config file, then ``--set``, then the flags: the session's, the command's own
    (``extra``) and those plugins added (:func:`plugin_overrides`), in that order."""
    flags = session_flags(args)
    flags.update(extra or {})
    flags.update(plugin_overrides(args))
    return config_mod.load(args.config, args.overrides, **flags)


def host_for(cfg: config_mod.Config, args: argparse.Namespace | None = None) -> PluginHost:
    """A plugin host honouring the config's ``plugins.load`` allow-list (the CLI's own host
    when the config sets none)."""
    allow = cfg.section("plugins").load
    existing = getattr(args, "host", None)
    if allow is None and existing is not None:
        return cast("PluginHost", existing)
    return PluginHost(load=allow)


def effective_dict(cfg: config_mod.Config, host: PluginHost) -> dict[str, Any]:
    """The config with every selected plugin's option defaults filled in."""
    out = cfg.to_dict()
    s = cfg.session
    chosen = [("camera", s.camera)] + ([("tracker", s.tracker)] if s.tracker else [])
    chosen += [("sink", n) for n in s.sinks]
    if s.motion_source:
        chosen.append(("motion_source", s.motion_source))
    for kind, name in chosen:
        reg = host.registration(kind, name)
        table = {o.name: o.default for o in factory_options(reg.factory) if not o.required}
        table = {k: v for k, v in table.items() if v is not None}
        table.update(cfg.options(kind, name))
        out.setdefault(kind, {})[name] = table
    return out


def run_session(session: Session, summary_json: str | None = None) -> int:
    """Run ``session`` to its end (SIGTERM ends it like Ctrl-C), print its summary, write
    it to ``summary_json`` when given, and return the exit code: 128 + the signal when one
    ended it (Ctrl-C 130, SIGTERM 143), 1 when a camera, sink or tracker failed, else 0.

    Check ``summary_json`` with :func:`edge.files.check_creatable` before the session is
    built, so that a bad name does not cost the session; its missing folders (``--out``'s
    own, say) are made here."""
    signals: list[int] = []

    def on_term(signum: int, _frame: Any) -> None:
        signals.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        summary = session.run()
    finally:
        signal.signal(signal.SIGTERM, previous)
    for line in summary.lines():
        print(line)
    if summary_json:
        Path(summary_json).parent.mkdir(parents=True, exist_ok=True)
        write_json(summary_json, summary.to_dict(), "--summary-json")
    if session.interrupted:
        return 128 + (signals[0] if signals else signal.SIGINT)
    return 1 if summary.end_reason.startswith(("camera", "sink", "tracker")) else 0
