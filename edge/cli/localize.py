"""``watchpose localize``: regress the camera pose of every frame with a pose model, live."""

from __future__ import annotations

import argparse
from typing import Any

from edge.cli.common import add_session_arguments, host_for, load_config, run_session
from edge.files import check_creatable
from edge.host.config import Config
from edge.host.hookspecs import Subcommands
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.localization.processor import LocalizeConfig, make_estimator, processor_factory


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "localize",
        help="localize the camera live with a pose model (ONNX)",
        description=(
            "Localize live: every frame from --camera goes through the pose model (the "
            "estimator plugin, default 'onnx' with the shipped registry), which regresses "
            "the camera pose from the image alone. With --tracker the marker's pose is the "
            "ground truth: the live error is shown, and viewpoints where it is large are "
            "marked 'collect more here' on the virtual balls (written to "
            "OUT/collect_more.json). The live view (--sink live-view) draws the marker's "
            "box from the predicted pose (green) beside the tracked one (blue).\n\n"
            "Example on the simulator with the shipped model:\n"
            "  watchpose localize --camera sim --tracker aruco --sink live-view --out "
            "runs/loc \\\n"
            "      --set camera.sim.width=1280 --set camera.sim.height=720 --max-frames 200"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_session_arguments(p)
    g = p.add_argument_group("localization")
    g.add_argument(
        "--model",
        metavar="M",
        help="the object's registry entry (an object id, a card or an entry folder), or an "
        ".onnx file or a registry folder for the onnx estimator (estimator.NAME.model of the "
        "estimator that runs; default: the registry's search path)",
    )
    g.add_argument(
        "--estimator",
        metavar="NAME",
        help="estimator plugin: feature-map, onnx, … (default auto: the object's feature map "
        "when its registry entry has one, else the onnx regressor)",
    )
    g.add_argument("--threads", type=int, metavar="N", help="the estimator's threads (default 1)")
    g.add_argument(
        "--smoothing", type=float, metavar="S", help="smoothing time constant in s (0 = off)"
    )
    p.add_argument("--summary-json", metavar="FILE", help="also write the session summary as JSON")
    p.set_defaults(func=run)


def localize_flags(args: argparse.Namespace, estimators: list[str]) -> dict[str, Any]:
    """The localization flags as dotted config keys; ``--model`` and ``--threads`` go to
    the estimator that runs (the flag's, else the config's; for ``auto`` each candidate)."""
    flags: dict[str, Any] = {
        "localize.estimator": args.estimator,
        "localize.smoothing_s": args.smoothing,
    }
    for name in estimators:
        flags[f"estimator.{name}.model"] = args.model
        flags[f"estimator.{name}.threads"] = args.threads
    return flags


def drop_dataset_sink(cfg: Config) -> str:
    """A config made for collecting (``sinks = ["dataset"]``) names the dataset sink;
    localizing keeps no samples, so it is left out rather than writing an empty dataset.
    The note to show, or ""."""
    if "dataset" not in cfg.session.sinks:
        return ""
    cfg.session.sinks.remove("dataset")
    return "localize keeps no samples: the config's dataset sink is left out"


def run(args: argparse.Namespace) -> int:
    first: LocalizeConfig = load_config(args).section("localize")
    chosen = args.estimator or first.estimator
    candidates = first.auto_estimators if chosen == "auto" else [chosen]
    cfg = load_config(args, localize_flags(args, candidates))
    note = drop_dataset_sink(cfg)
    if args.summary_json:
        check_creatable(args.summary_json, "--summary-json")  # e.g. in --out
    host = host_for(cfg, args)
    parts = build_parts(host, cfg)
    estimator, name = make_estimator(host, parts.ctx, cfg)
    session = Session(host, cfg, parts, processor_factory=processor_factory(cfg, estimator))
    session.parts.notes.append(f"estimator {name}: {', '.join(estimator.objects())}")
    if note:
        session.parts.notes.append(note)
    try:
        return run_session(session, args.summary_json)
    finally:
        estimator.close()
