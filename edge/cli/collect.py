"""``watchpose collect``: run a collection session (camera → tracker → gates → sinks)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from edge.cli.common import add_session_arguments, host_for, load_config, run_session
from edge.collection.processor import CollectionProcessor, processor_factory
from edge.errors import ConfigError
from edge.files import check_creatable
from edge.host.config import Config
from edge.host.hookspecs import Subcommands
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "collect",
        help="run a collection session",
        description=(
            "Run a collection session: frames from --camera go through --tracker (without "
            "one, the tracker of the camera's own marker when the camera knows it, as the "
            "simulator does), the WatchPose gates (tracking reliability, distance shell, "
            "viewpoint density lambda, motion, blur rho) decide which frames become samples, "
            "and the sinks store them: --out DIR writes them as a dataset (sink 'dataset'). "
            "The camera must give its intrinsics or take --intrinsics FILE. Ctrl-C ends the "
            "session cleanly, keeping what was collected (exit code 130).\n\n"
            "Example on the simulator:\n"
            "  watchpose collect --camera sim --tracker aruco --out runs/demo --max-frames 300\n"
            "With the simulated IMU paired to the simulated camera (speed warnings):\n"
            "  watchpose collect --camera sim --tracker aruco --motion-source sim-imu"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_session_arguments(p)
    g = p.add_argument_group("collection")
    g.add_argument(
        "--shells", metavar="M,M,...", help="distance shells in metres (default 0.5,1.0,2.0)"
    )
    g.add_argument(
        "--lambda",
        dest="lam",
        metavar="L[,L,...]",
        help="min viewpoint distance per shell on the unit ball",
    )
    g.add_argument(
        "--rho", type=float, metavar="R", help="blur threshold (Crete metric; default 0.5)"
    )
    g.add_argument("--resume", action="store_true", help="continue the dataset in --out")
    g.add_argument(
        "--live-view",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="add the live view (sink 'live-view'): the web page at http://127.0.0.1:8321/ "
        "(address, token: [sink.live-view]) with the AR view, balls, coverage and controls; "
        "also DIR/live_view.avi + live_view.jpg (sink.live-view.video=false turns them off)",
    )
    p.add_argument("--summary-json", metavar="FILE", help="also write the session summary as JSON")
    p.set_defaults(func=run)


def parse_floats(text: str | None, flag: str) -> list[float] | None:
    """``"0.5,1,2"`` → ``[0.5, 1.0, 2.0]``; one ConfigError naming ``flag`` otherwise."""
    if text is None:
        return None
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise ConfigError(f"{flag}: expected comma-separated numbers, got {text!r}")
    return values


def collection_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The collection flags as dotted config keys (plugins map their own flags)."""
    flags: dict[str, Any] = {}
    if args.shells is not None:
        flags["collect.shells"] = parse_floats(args.shells, "--shells")
    if args.lam is not None:
        flags["collect.lambdas"] = parse_floats(args.lam, "--lambda")
    if args.rho is not None:
        flags["collect.rho"] = args.rho
    return flags


def make_processor_factory(
    cfg: Config, resume: bool
) -> Callable[[SessionInfo], CollectionProcessor] | None:
    """The collection processor when a tracker runs; None (tracking only) otherwise. With
    ``--motion-source`` the processor builds the motion monitor the source feeds."""
    if not cfg.session.tracker:
        return None
    return processor_factory(cfg, resume=resume)


def out_means_dataset(cfg: Config) -> str:
    """``--out DIR`` (``session.out``) means the dataset sink: added when not named. The
    note to log once the session has opened (see :class:`edge.host.parts.SessionParts`)
    or ""."""
    if cfg.session.out and "dataset" not in cfg.session.sinks:
        cfg.session.sinks.append("dataset")
        return f"--out {cfg.session.out}: the dataset sink writes the kept samples there"
    return ""


def set_live_view(cfg: Config, on: bool | None) -> None:
    """``--live-view`` / ``--no-live-view``: add or remove the ``live-view`` sink."""
    sinks = cfg.session.sinks
    if on and "live-view" not in sinks:
        sinks.append("live-view")
    elif on is False and "live-view" in sinks:
        sinks.remove("live-view")


def build_session(host: PluginHost, cfg: Config, resume: bool = False) -> Session:
    """A collection session from a checked config (nothing opened yet). The session puts its
    command channel on the plugin context (``ctx.control``) so a sink — the live view — can
    pause, stop or retune it. ``watchpose serve`` builds its runs with this. A config
    without a tracker takes the one of the camera's own marker (the simulator's) or is
    refused asking for ``--tracker``; the processor refuses a camera without intrinsics
    when the session opens."""
    parts = build_parts(host, cfg, need_tracker=True)
    return Session(
        host, cfg, parts, processor_factory=make_processor_factory(cfg, resume), resume=resume
    )


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args, collection_flags(args))
    out_note = out_means_dataset(cfg)
    set_live_view(cfg, args.live_view)
    if args.summary_json:
        check_creatable(args.summary_json, "--summary-json")  # e.g. in --out
    host = host_for(cfg, args)
    session = build_session(host, cfg, args.resume)
    if out_note:
        session.parts.notes.append(out_note)
    if not cfg.session.sinks:
        session.parts.notes.append(
            "no sink: kept samples are counted, not written (--out DIR writes a dataset)"
        )
    return run_session(session, args.summary_json)
