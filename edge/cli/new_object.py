"""``watchpose new-object NAME``: from an object nobody has seen to a registered pose model
and a live check, in one command, each stage timed and resumable.

Stages (each one is an existing command, run in-process with the flags below; the state
file ``WORK/state.json`` records which are done, so rerunning the same command after a
stop — Ctrl-C, ``kill -9``, a crash — resumes at the stage that was running):

1. ``calibrate`` — ``calibrate-object`` (scripted on the simulator: ``--from-sim SCENE``;
   interactive on a real camera; or ``--object-calibration FILE``);
2. ``collect`` — ``collect`` until every shell reaches the coverage goal (the
   ``new-object-goal`` sink ends the session; on the simulator the guided operator
   follows the hints unattended), at most ``--max-collect-frames``; resumed with
   ``--resume``;
3. ``map`` — ``map``: the object's 3D feature map from the collected views and their
   marker labels (bundle-adjusted; the refined poses become the dataset's ``refined``
   label set);
4. ``postprocess`` — ``postprocess`` (marker inpainted, rotations × zooms);
5. ``train`` — ``train`` (checkpoint per epoch; a rerun continues it with ``--resume``);
   ``--no-regressor`` skips this stage and the one before: the entry holds the map alone;
6. ``register`` — the map, the model and their card (with the object calibration and
   every file's SHA-256) copied into the registry as ``REGISTRY/NAME/``, atomically, then
   loaded through the estimators;
7. ``heldout`` — simulator only: ``sim render`` of random views 0.5–2 m never used in
   training or mapping, ``eval`` on them: the feature map without the marker, the
   regressor without and with it;
8. ``live`` — ``localize`` with the registered entry and the marker tracker, once per
   estimator: the live error against the marker and the latency;
9. ``report`` — ``WORK/report.json`` and ``report.md``: coverage per shell, images kept,
   label accuracy (simulator; the marker's and the map's refined labels), both
   estimators' errors held-out and live, where on the balls the regressor is weak, the
   time per stage.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import shutil
import time
from pathlib import Path
from typing import Any

from edge.cli.collect import parse_floats
from edge.collection.object_calibration import ObjectCalibration
from edge.errors import ConfigError, WatchPoseError
from edge.files import check_creatable, read_json, write_json_atomic
from edge.host.hookspecs import Subcommands
from edge.pipeline import goal
from edge.pipeline.report import build_report, write_report
from edge.pipeline.state import STATE_NAME, RunState

log = logging.getLogger("watchpose.new_object")

STAGES = (
    "calibrate", "collect", "map", "postprocess", "train", "register", "heldout", "live", "report",
)  # fmt: skip
# the collection's goal and density: measured against collect's λ 0.2 and goal 0.8 in three
# pairs of runs, the denser collection was 10–34 % better inside the collected region
# (docs/new-object.md, runs 6–12)
GOAL_COVERAGE = 0.9
LAMBDA = "0.1"
# the collection's region by default: the whole ball above the object's floor (the object
# frame's +z half), where the held-out views lie and the user can stand; a run limited to
# the main job's 65° cone left half of them unseen (docs/new-object.md, run 17)
REGION_UPPER = ("collect.region=upper", "collect.region_axis=[0.0, 0.0, 1.0]")
# what new-object gives `watchpose train` before --train-args (which may override any of it)
TRAIN_DEFAULTS = ("--freeze-blocks", "15", "--epochs", "15")
HELDOUT_SEED = 7
LIVE_SEED = 3


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "new-object",
        help="from a new object to a registered pose model and a live check, in one command",
        description=__doc__.split("\n\n", 1)[1]
        + "\nExample on the simulator (unattended, the config's pump-plinth scene; about 12 "
        "minutes on 2 cores):\n"
        "  watchpose new-object pump-42 --camera sim --config configs/demo.toml\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", metavar="NAME", help="the object's id (dataset object_id, registry key)")
    g = p.add_argument_group("run")
    g.add_argument("--work", type=Path, metavar="DIR",
                   help="work folder with the state file (default runs/new-object/NAME)")  # fmt: skip
    g.add_argument("--registry", type=Path, metavar="DIR",
                   help="model registry to register into (default: the user registry, "
                        "$WATCHPOSE_HOME/models or ~/.local/share/watchpose/models)")  # fmt: skip
    g.add_argument("--restart", action="store_true", help="discard WORK's state and start over")
    g = p.add_argument_group("camera and collection")
    g.add_argument("--camera", default="sim", help="camera plugin (default sim)")
    g.add_argument(
        "--scene", help="simulator scene (with --camera sim; default: the config's, else pump-room)"
    )
    g.add_argument("--tracker", default="aruco", help="marker tracker (default aruco)")
    g.add_argument("--config", "-c", metavar="FILE", help="TOML config for collect and localize")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="config override for collect and localize (repeatable)")  # fmt: skip
    g.add_argument("--object-calibration", metavar="FILE",
                   help="use this object calibration instead of running calibrate-object")  # fmt: skip
    g.add_argument("--goal-coverage", type=float, default=GOAL_COVERAGE,
                   help=f"coverage every shell must reach (default {GOAL_COVERAGE:g})")  # fmt: skip
    g.add_argument("--lambda", dest="lam", default=LAMBDA, metavar="L[,L,...]",
                   help=f"viewpoint density λ per shell (default {LAMBDA}, denser than collect's "
                        "0.2; it replaces the config's collect.lambdas)")  # fmt: skip
    g.add_argument("--region", choices=("upper", "config"), default="upper",
                   help="the part of the balls to cover: 'upper' (default) the whole ball above "
                        "the object's floor (object frame z up; it replaces the config's "
                        "collect.region), 'config' the config's")  # fmt: skip
    g.add_argument(
        "--max-collect-frames",
        type=int,
        default=6000,
        help="the collection ends here if the goal is not met (default 6000)",
    )
    g.add_argument("--stall-frames", type=int, default=600,
                   help="or after this many frames without a new sample (default 600; 0 = never)")  # fmt: skip
    g = p.add_argument_group("post-processing and training (the commands' own flags)")
    g.add_argument("--postprocess-args", default="", metavar="ARGS",
                   help="extra flags for `watchpose postprocess`, e.g. \"--zooms 2\"")  # fmt: skip
    g.add_argument("--no-regressor", action="store_true",
                   help="no post-processing and no regressor: the entry holds the feature map "
                        "alone (localization without a coarse prior)")  # fmt: skip
    g.add_argument("--map-args", default="", metavar="ARGS",
                   help="extra flags for `watchpose map`, e.g. \"--features 4000\"")  # fmt: skip
    g.add_argument("--train-args", default="", metavar="ARGS",
                   help="extra flags for `watchpose train` after new-object's "
                   f"({' '.join(TRAIN_DEFAULTS)}), e.g. \"--epochs 30\"")  # fmt: skip
    g = p.add_argument_group("checks")
    g.add_argument("--heldout-views", type=int, default=200,
                   help="random views 0.5-2 m for the held-out error (simulator; 0 = none)")  # fmt: skip
    g.add_argument("--heldout-size", default="1280x720", metavar="WxH",
                   help="their render size (default 1280x720, the live camera's)")  # fmt: skip
    g.add_argument("--live-frames", type=int, default=60, help="frames of the live check")
    g.add_argument("--live-size", default="1280x720", metavar="WxH",
                   help="simulator frame size of the live check (default 1280x720)")  # fmt: skip
    p.set_defaults(func=run)


# -- running the stages' commands ----------------------------------------------------------


def command(args: argparse.Namespace, argv: list[str]) -> None:
    """Run ``watchpose ARGV`` in-process on this run's plugin host. A usage or config
    error of the command surfaces as its own one-line :class:`ConfigError`; a failure
    (exit 1) as :class:`WatchPoseError`."""
    from edge.cli.app import build_parser

    host = args.host
    print(f"    $ watchpose {' '.join(shlex.quote(a) for a in argv)}", flush=True)
    parser = getattr(args, "stage_parser", None)
    if parser is None:  # built once per run (≈ 1 s: every command and plugin flag)
        parser = args.stage_parser = build_parser(host)
    sub = parser.parse_args(argv)  # bad flags (--train-args …): one line, exit 2
    sub.host = host
    sub.argv = argv
    rc = int(sub.func(sub) or 0)
    if rc in (130, 143):  # the stage's session ended by Ctrl-C / SIGTERM: so does the run
        raise KeyboardInterrupt
    if rc != 0:
        raise WatchPoseError(f"`watchpose {argv[0]}` failed (exit {rc})")


def _config_scene(path: str | None) -> str:
    """The simulator scene the config names (``[camera.sim] scene``), else pump-room."""
    from edge.host.config import read_file

    scene = ((read_file(path).get("camera") or {}).get("sim") or {}).get("scene") if path else None
    return str(scene or "pump-room")


def _size(text: str, flag: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"{flag} must be WIDTHxHEIGHT, e.g. 1280x720; got {text!r}") from None
    if w < 16 or h < 16:
        raise ConfigError(f"{flag}: {w}x{h} is too small")
    return w, h


class Run:
    """One new-object run: paths, settings and the stage bodies."""

    def __init__(self, args: argparse.Namespace) -> None:
        from edge.dataset import check_object_id
        from edge.localization import user_registry

        self.args = args
        self.name = check_object_id(args.name, "NAME")
        self.sim = args.camera == "sim"
        self.scene = args.scene or (_config_scene(args.config) if self.sim else None)
        if args.scene and not self.sim:
            raise ConfigError("--scene is for --camera sim")
        if not 0.0 < args.goal_coverage <= 1.0:
            raise ConfigError(f"--goal-coverage must be in (0, 1], got {args.goal_coverage}")
        parse_floats(args.lam, "--lambda")  # a bad value is refused now, not after calibrating
        keys = [o.split("=", 1)[0].strip() for o in args.overrides]
        if "collect.lambdas" in keys:
            raise ConfigError("--set collect.lambdas: give new-object's --lambda instead")
        if args.region == "upper" and any(k.startswith("collect.region") for k in keys):
            raise ConfigError("--set collect.region…: give new-object's --region config to use "
                              "the config's region")  # fmt: skip
        if args.max_collect_frames < 1 or args.live_frames < 1:
            raise ConfigError("--max-collect-frames and --live-frames must be ≥ 1")
        if args.heldout_views < 0 or args.stall_frames < 0:
            raise ConfigError("--heldout-views and --stall-frames must be ≥ 0")
        self.heldout_size = _size(args.heldout_size, "--heldout-size")
        self.live_size = _size(args.live_size, "--live-size")
        if args.object_calibration and not Path(args.object_calibration).is_file():
            raise ConfigError(f"--object-calibration {args.object_calibration}: no such file")
        self.work = Path(args.work or Path("runs") / "new-object" / self.name)
        self.registry = Path(args.registry or user_registry())
        check_creatable(self.work, "--work", folder=True)
        check_creatable(self.registry, "--registry", folder=True)
        self.postprocess_args = shlex.split(args.postprocess_args)
        self.map_args = shlex.split(args.map_args)
        self.train_args = [*TRAIN_DEFAULTS, *shlex.split(args.train_args)]
        w = self.work
        self.calibration = w / "object_calibration.json"
        self.dataset = w / "dataset"
        self.collect_summary = w / "collect_summary.json"
        self.collect_frames = w / "collect_frames.json"
        self.label_truth = w / "label_truth.jsonl"
        self.train_data = w / "train_data"
        self.model_dir = w / "model"
        self.map_dir = w / "map"
        self.map_report = w / "map_report.json"
        self.entry = self.registry / self.name
        self.heldout = w / "heldout"
        self.live_dir = w / "live"
        self.live_summary = w / "live_summary.json"
        self.live_map_dir = w / "live-map"
        self.live_map_summary = w / "live_map_summary.json"

    def settings(self) -> dict[str, Any]:
        """What must not change between a run and its resumption."""
        a = self.args
        return {
            "camera": a.camera,
            "scene": self.scene,
            "tracker": a.tracker,
            "config": a.config,
            "overrides": list(a.overrides),
            "object_calibration": a.object_calibration,
            "goal_coverage": a.goal_coverage,
            "lambda": a.lam,
            "region": a.region,
            "max_collect_frames": a.max_collect_frames,
            "stall_frames": a.stall_frames,
            "postprocess_args": self.postprocess_args,
            "map_args": self.map_args,
            "regressor": not a.no_regressor,
            "train_args": self.train_args,
            "heldout_views": a.heldout_views,
            "heldout_size": list(self.heldout_size),
            "live_frames": a.live_frames,
            "live_size": list(self.live_size),
            "registry": str(self.registry.resolve()),
        }

    def _session_flags(self, config: bool = True) -> list[str]:
        out = ["--camera", self.args.camera, "--tracker", self.args.tracker]
        if config and self.args.config:
            out += ["--config", self.args.config]
        for o in self.args.overrides:
            out += ["--set", o]
        return out

    # -- stages ------------------------------------------------------------------------

    def calibrate(self) -> dict[str, Any]:
        if self.args.object_calibration:
            ObjectCalibration.load(self.args.object_calibration)  # a bad file: one line
            shutil.copyfile(self.args.object_calibration, self.calibration)
            return {"object_calibration": str(self.calibration), "source": "given"}
        argv = ["calibrate-object", "--tracker", self.args.tracker, "--output",
                str(self.calibration)]  # fmt: skip
        if self.sim:  # the scripted run on its own trajectory; --set still applies (size)
            argv += ["--from-sim", str(self.scene)]
        else:
            argv += ["--camera", self.args.camera, "--work", str(self.work / "calibration-views")]
            argv += ["--config", self.args.config] if self.args.config else []
        for o in self.args.overrides:
            argv += ["--set", o]
        command(self.args, argv)
        out: dict[str, Any] = {"object_calibration": str(self.calibration)}
        check = self.calibration.with_suffix(".check.json")
        if check.is_file():
            out["check"] = read_json(check, "calibration check")
        return out

    def collect_argv(self, max_frames: int, resume: bool) -> list[str]:
        """The ``collect`` command of the collection stage (checked up front by
        :func:`check_stage_flags`, run by :meth:`collect`)."""
        argv = ["collect", *self._session_flags(), "--sink", "dataset", "--sink", goal.SINK_NAME,
                "--out", str(self.dataset), "--max-frames", str(max_frames),
                "--summary-json", str(self.collect_summary),
                "--set", f"collect.object_calibration={self.calibration}",
                "--set", f"collect.object_id={self.name}",
                "--set", f"collect.goal_coverage={self.args.goal_coverage}",
                "--lambda", self.args.lam,
                "--set", f"sink.{goal.SINK_NAME}.truth_file={self.label_truth}",
                "--set", f"sink.{goal.SINK_NAME}.frames_file={self.collect_frames}",
                "--set", f"sink.{goal.SINK_NAME}.stall_frames={self.args.stall_frames}"]  # fmt: skip
        if self.args.region == "upper":
            for o in REGION_UPPER:
                argv += ["--set", o]
        if self.sim:
            argv += ["--scene", str(self.scene), "--trajectory", "guided"]
        if resume:
            argv.append("--resume")
        return argv

    def collect(self) -> dict[str, Any]:
        goal.register(self.args.host)
        resume = (self.dataset / "manifest.json").is_file()
        # --max-collect-frames is the whole collection's: an attempt after an interruption
        # gets what the earlier attempts left (the goal sink counts every frame)
        done = goal.frames_counted(self.collect_frames) if resume else 0
        left = self.args.max_collect_frames - done
        if left <= 0:
            print(f"    the collection already took {done} frames (--max-collect-frames "
                  f"{self.args.max_collect_frames}): it ends here", flush=True)  # fmt: skip
            summary = read_json(self.collect_summary, "collect summary") \
                if self.collect_summary.is_file() else {}  # fmt: skip
            return {"dataset": str(self.dataset), "resumed": resume, "frames_before": done,
                    "goal": summary.get("goal") or "frame limit", "kept": summary.get("accepted")}  # fmt: skip
        command(self.args, self.collect_argv(left, resume))
        summary = read_json(self.collect_summary, "collect summary")
        return {"dataset": str(self.dataset), "resumed": resume, "frames_before": done,
                "goal": summary.get("goal"), "kept": summary.get("accepted")}  # fmt: skip

    def build_map(self) -> dict[str, Any]:
        command(self.args, ["map", str(self.dataset), "--out", str(self.map_dir),
                            "--json", str(self.map_report), "--no-progress", *self.map_args])  # fmt: skip
        return {"map": str(self.map_dir), "report": str(self.map_report)}

    def postprocess(self) -> dict[str, Any]:
        command(self.args, ["postprocess", str(self.dataset), "--out", str(self.train_data),
                            "--no-progress", *self.postprocess_args])  # fmt: skip
        return {"train_data": str(self.train_data)}

    def train(self) -> dict[str, Any]:
        from edge.cli.train import CHECKPOINT, require_torch

        require_torch()  # before anything runs: one line, exit 2

        resume = (self.model_dir / CHECKPOINT).is_file()
        argv = ["train", str(self.train_data), "--out", str(self.model_dir), *self.train_args]
        command(self.args, [*argv, "--resume"] if resume else argv)
        return {"model_dir": str(self.model_dir), "resumed_from_checkpoint": resume}

    def register_model(self) -> dict[str, Any]:
        """Copy map, model and card (with the object calibration, this run's provenance and
        every file's size and SHA-256) into ``REGISTRY/NAME`` through a temporary folder and
        a rename, then load it through both estimators."""
        from edge.dataset import Dataset
        from edge.host.hookspecs import PluginContext
        from edge.localization import CARD_FORMAT, card_files

        self.check_registry_entry()
        self.registry.mkdir(parents=True, exist_ok=True)
        tmp = self.registry / f".tmp-{self.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        if self.args.no_regressor:
            ds = Dataset.open(self.dataset)
            frames = {s.pose_frame for s in ds.samples()}
            card: dict[str, Any] = {
                "format": CARD_FORMAT, "object_id": self.name, "model": None,
                "rigs": [ds.rig.name] if ds.rig is not None else [],
                "frame": frames.pop() if len(frames) == 1 else "mcs",
                "rig": ds.rig.to_dict() if ds.rig is not None else None,
            }  # fmt: skip
            files: list[str] = []
        else:
            card = read_json(self.model_dir / "card.json", "model card")
            shutil.copyfile(self.model_dir / card["model"], tmp / card["model"])
            files = [card["model"]]
        shutil.copytree(self.map_dir, tmp / "map")
        card["map"] = "map"
        files += sorted(p.relative_to(tmp).as_posix() for p in (tmp / "map").rglob("*")
                        if p.is_file())  # fmt: skip
        card["files"] = card_files(tmp, files)
        card["object_calibration"] = read_json(self.calibration, "object calibration")
        card["new_object"] = {"work": str(self.work.resolve()), "registered_unix_s": time.time()}
        write_json_atomic(tmp / "card.json", card)
        if self.entry.exists():
            trash = self.registry / f".old-{self.name}"
            shutil.rmtree(trash, ignore_errors=True)
            self.entry.rename(trash)
            tmp.rename(self.entry)
            shutil.rmtree(trash)
        else:
            tmp.rename(self.entry)
        host, card_path = self.args.host, str(self.entry / "card.json")
        loaded = []
        for name in ("feature-map", *(() if self.args.no_regressor else ("onnx",))):
            est = host.create("estimator", name, PluginContext(host=host), {"model": card_path})
            loaded.append(f"{name}: {', '.join(est.objects())}")
            est.close()
        return {"entry": str(self.entry), "model_bytes": card.get("model_bytes"),
                "files": len(files), "loaded": loaded}  # fmt: skip

    def check_registry_entry(self) -> None:
        """Refuse a NAME that an entry new-object did not make already has on the
        registry's search path (a shipped model, a user's own): it would be replaced at
        the register stage, or shadow the shipped one."""
        from edge.localization import find_entry

        entry = find_entry(self.name, self.args.registry)
        if entry is None:
            return
        old = entry / "card.json"
        if not old.is_file() or "new_object" not in read_json(old, "model card"):
            raise ConfigError(
                f"the registry {entry.parent} already has {entry.name}/ not made by "
                "new-object; give another NAME or --registry"
            )

    def heldout_check(self) -> dict[str, Any]:
        w, h = self.heldout_size
        command(self.args, ["sim", "render", "--scene", str(self.scene), "--trajectory", "random",
                            "--frames", str(self.args.heldout_views), "--seed", str(HELDOUT_SEED),
                            "--width", str(w), "--height", str(h), "--clean",
                            "--no-auto-exposure", "--force", "--out", str(self.heldout)])  # fmt: skip
        card = str(self.entry / "card.json")
        out = {}
        runs = [("feature-map", "clean", "eval-map-clean")]
        if not self.args.no_regressor:
            runs += [("onnx", "clean", "eval-clean"), ("onnx", "frames", "eval-marker")]
        for estimator, images, folder in runs:
            command(self.args, ["eval", card, str(self.heldout), "--images", images,
                                "--estimator", estimator, "--out", str(self.work / folder)])  # fmt: skip
            out[folder] = str(self.work / folder)
        return out

    def live(self) -> dict[str, Any]:
        # on the simulator the check uses static random views: the config's camera table
        # (the guided operator's options) does not apply to them, so it is left out
        flags = self._session_flags(config=not self.sim)
        if self.sim:  # without the config: the collection's rig (its file or the dataset's)
            from edge.dataset import Dataset

            rig = Dataset.open(self.dataset).rig
            if rig is not None:
                rig.save(self.work / "rig.json")
                flags += ["--rig", str(self.work / "rig.json")]
        runs = [("feature-map", self.live_map_dir, self.live_map_summary)]
        if not self.args.no_regressor:
            runs.append(("onnx", self.live_dir, self.live_summary))
        out = {}
        for estimator, folder, summary in runs:
            argv = ["localize", *flags, "--estimator", estimator,
                    "--model", str(self.entry / "card.json"),
                    "--out", str(folder), "--max-frames", str(self.args.live_frames),
                    "--summary-json", str(summary),
                    "--set", f"collect.object_calibration={self.calibration}"]  # fmt: skip
            if self.sim:
                w, h = self.live_size
                argv += ["--scene", str(self.scene), "--trajectory", "random",
                         "--set", f"camera.sim.width={w}", "--set", f"camera.sim.height={h}",
                         "--set", f"camera.sim.seed={LIVE_SEED}"]  # fmt: skip
            command(self.args, argv)
            out[estimator] = str(summary)
        return out


def check_stage_flags(args: argparse.Namespace, r: Run) -> None:
    """Check what the stages will be given now, so that a bad value is one line before
    anything runs or is written, not after minutes of collecting: the collection's whole
    config (``--lambda``, the ``--set`` keys and values, ρ, shells, the region, the
    plugins' options) as ``collect`` checks it, with its messages; the flags passed
    through to ``postprocess`` and ``train``; a NAME the registry holds from elsewhere."""
    from edge.cli.app import build_parser
    from edge.cli.collect import collection_flags, out_means_dataset
    from edge.cli.common import host_for, load_config
    from edge.host.parts import check_names, load_intrinsics
    from edge.rig import Rig

    host = args.host
    if not args.no_regressor:  # the train stage needs torch: say so now, not after collecting
        from edge.cli.train import require_torch

        try:
            require_torch()
        except ConfigError as exc:
            raise ConfigError(f"{exc}; or --no-regressor for the feature map alone") from None
    host.registration("camera", args.camera)  # a wrong name: one line, nothing written
    host.registration("tracker", args.tracker)
    goal.register(host)
    parser = args.stage_parser = build_parser(host)
    sub = parser.parse_args(r.collect_argv(args.max_collect_frames, resume=False))
    cfg = load_config(sub, collection_flags(sub))
    out_means_dataset(cfg)
    check_names(host_for(cfg, sub), cfg)
    if cfg.session.rig:  # files the config names (read from the current folder)
        Rig.load(cfg.session.rig)
    if cfg.session.intrinsics:
        load_intrinsics(cfg.session.intrinsics)
    parser.parse_args(["map", "DATASET", "--out", "OUT", *r.map_args])
    parser.parse_args(["postprocess", "DATASET", "--out", "OUT", *r.postprocess_args])
    parser.parse_args(["train", "DATASET", "--out", "OUT", *r.train_args])
    r.check_registry_entry()


def run(args: argparse.Namespace) -> int:
    r = Run(args)
    check_stage_flags(args, r)
    if args.restart and (r.work / STATE_NAME).exists():
        (r.work / STATE_NAME).unlink()
        for folder in (r.dataset, r.map_dir, r.train_data, r.model_dir, r.heldout, r.live_dir,
                       r.live_map_dir):  # fmt: skip
            shutil.rmtree(folder, ignore_errors=True)
    state = RunState.open(r.work, r.name, STAGES, r.settings())
    bodies = {
        "calibrate": r.calibrate,
        "collect": r.collect,
        "map": r.build_map,
        "postprocess": r.postprocess,
        "train": r.train,
        "register": r.register_model,
        "heldout": r.heldout_check,
        "live": r.live,
    }
    for stage in ("postprocess", "train") if args.no_regressor else ():
        if not state.is_finished(stage):
            state.skip(stage, "--no-regressor")
    if (not r.sim or args.heldout_views == 0) and not state.is_finished("heldout"):
        state.skip("heldout", "no ground truth off the simulator" if not r.sim else "0 views")
    print(f"new-object {r.name}: work folder {r.work} (state {r.work / STATE_NAME})", flush=True)
    try:
        run_stages(r, state, bodies)
    except KeyboardInterrupt:
        print(f"new-object {r.name}: interrupted; rerun the same command to resume", flush=True)
        return 130
    print((r.work / "report.md").read_text())
    print(json.dumps({"report": str(r.work / "report.json")}))
    return 0


def run_stages(r: Run, state: RunState, bodies: dict[str, Any]) -> None:
    """Every stage not finished yet, in order, each recorded in the state file."""
    for i, name in enumerate(STAGES, 1):
        st = state.stages[name]
        head = f"[{i}/{len(STAGES)}] {name}"
        if state.is_finished(name):
            what = f"skipped ({st.note})" if st.status == "skipped" else "done earlier"
            print(f"{head}: {what} ({st.total_seconds:.1f} s)", flush=True)
            continue
        again = " (resuming an interrupted attempt)" if st.status == "running" else ""
        print(f"{head}{again} …", flush=True)
        with state.running(name) as rec:
            if name == "report":
                report = build_report(r.work, state, r.registry, r.name)
                rec.outputs = {k: str(v) for k, v in write_report(r.work, report).items()}
            else:
                rec.outputs = bodies[name]()
        print(f"{head}: done in {st.seconds:.1f} s", flush=True)
