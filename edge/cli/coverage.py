"""``watchpose coverage DATASET``: the virtual balls of a dataset as a picture (like the
paper's Figure 10) and the coverage figures as JSON.

The balls are rebuilt from the dataset's kept samples with the shell, λ, reach and region
settings recorded in its manifest (``gates``, i.e. the session's ``[collect]`` table);
options on the command line override them (e.g. a different ``--reach`` to ask how well a
dataset covers at a coarser grain). Samples in the object frame use the ball centre of
the manifest's object calibration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge import geometry
from edge.collection.balls import RegionSpec, VirtualBalls, shell_key
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.overlay import GREY, draw_sphere
from edge.collection.processor import CollectConfig
from edge.errors import ConfigError, InputError
from edge.files import check_writable, write_json
from edge.host.hookspecs import Subcommands

# View directions of the picture's columns (from the ball centre towards the viewer) and
# the world "up" shown upwards in each.
VIEWS: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float]], ...] = (
    ("top (+z)", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    ("front (-y)", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    ("side (+x)", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ("oblique", (1.0, -1.0, 0.8), (0.0, 0.0, 1.0)),
)


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "coverage",
        help="picture and figures of a dataset's virtual balls",
        description=(
            "Draw the virtual balls of a dataset (one row per distance shell, kept "
            "viewpoints as red dots, uncovered targets as grey dots, the edge of the "
            "reachable region as a yellow line; orthographic views from above, the front, "
            "the side and obliquely) and print the coverage per shell as JSON. Coverage is "
            "the share of the targets in the reachable region (collect.region) that lie "
            "within reach of a kept viewpoint."
        ),
    )
    # DATASET is required; nargs="?" only so that `coverage --json DATASET` (argparse gives
    # the folder to --json) still works, hence the usage line written out
    p.usage = (
        "watchpose coverage [-h] DATASET [--out PNG] [--json [FILE]] [--shells M,M,...] "
        "[--reach CHORD] [--region {upper,full,cone}] [--size PX]"
    )
    p.add_argument(
        "dataset", nargs="?", metavar="DATASET", help="dataset folder (written by the dataset sink)"
    )
    p.add_argument("--out", metavar="PNG", help="picture file (default DATASET/coverage.png)")
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="FILE",
        help="where the figures go as JSON: stdout (the default, also --json alone or "
        "--json -) or FILE",
    )
    p.add_argument("--shells", metavar="M,M,...", help="override the shell radii (metres)")
    p.add_argument(
        "--reach", type=float, metavar="CHORD", help="override the coverage reach (chord)"
    )
    p.add_argument(
        "--region", choices=["upper", "full", "cone"], help="override the reachable region"
    )
    p.add_argument(
        "--size", type=int, default=260, metavar="PX", help="pixels per ball view (default 260)"
    )
    p.set_defaults(func=run)


def collect_settings(manifest: dict[str, Any], args: argparse.Namespace) -> CollectConfig:
    """The ``[collect]`` settings recorded in the manifest, with command-line overrides."""
    kwargs = CollectConfig.recorded(manifest)
    if args.shells:
        try:
            kwargs["shells"] = [float(x) for x in args.shells.split(",") if x.strip()]
        except ValueError:
            raise ConfigError(
                f"--shells must be comma-separated metres, got {args.shells!r}"
            ) from None
        kwargs.pop("shell_intervals_m", None)
        if len(kwargs.get("lambdas", [])) not in (0, 1, len(kwargs["shells"])):
            kwargs.pop("lambdas")
    if args.reach is not None:
        kwargs["reach"] = args.reach
    if args.region is not None:
        kwargs["region"] = args.region
    try:
        cfg = CollectConfig(**kwargs)
    except TypeError as exc:
        raise InputError(f"{args.dataset}: manifest gates are malformed: {exc}") from exc
    cfg.validate()
    return cfg


def rebuild_balls(dataset: Any, cfg: CollectConfig) -> tuple[VirtualBalls, dict[str, int]]:
    """Balls filled with the dataset's samples (no λ gate: they were kept already)."""
    frames = {s.pose_frame for s in dataset.samples()}
    if len(frames) > 1:
        raise InputError(f"{dataset.root}: samples mix pose frames {sorted(frames)}")
    centre = np.asarray(cfg.ball_centre_m, dtype=np.float64)
    if frames == {"object"}:
        calib = dataset.object_calibration
        if calib is None:
            raise InputError(f"{dataset.root}: object-frame samples but no object calibration")
        centre = ObjectCalibration.from_dict(calib).ball_centre_object
    balls = cfg.build_balls(centre)
    counts = {"samples": 0, "outside_shells": 0}
    for s in dataset.samples():
        counts["samples"] += 1
        if not balls.add_position(s.pose.position):
            counts["outside_shells"] += 1
    return balls, counts


# the picture's layout (pixels): label column, column titles, legend lines
LABEL_W, HEAD_H, FOOT_H = 150, 30, 46
LEGEND = (
    "red dots: kept viewpoints, grey dots: uncovered targets (darker: far side)",
    "yellow line: edge of the reachable region ({region})",
)


def region_words(region: RegionSpec) -> str:
    """The reachable region in words, as the picture's legend and the README name it."""
    axis = ", ".join(f"{a:g}" for a in region.axis)
    if region.kind == "full":
        return "the whole sphere"
    if region.kind == "upper":
        return f"the hemisphere around [{axis}]"
    return f"{region.half_angle_deg:g}° cone around [{axis}]"


def render_picture(balls: VirtualBalls, size: int = 260) -> np.ndarray:
    """One row per shell, one column per view in :data:`VIEWS` (BGR image), the edge of
    the balls' reachable region drawn, the :data:`LEGEND` below."""
    label_w, head_h, foot_h = LABEL_W, HEAD_H, FOOT_H
    rows, cols = len(balls.balls), len(VIEWS)
    img = np.full((head_h + rows * size + foot_h, label_w + cols * size, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for j, (name, _, _) in enumerate(VIEWS):
        cv2.putText(img, name, (label_w + j * size + 10, 21), font, 0.55, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
    for i, ball in enumerate(balls.balls):
        y = head_h + i * size
        lines = [f"shell {ball.radius_m:g} m", f"coverage {ball.coverage:.1%}",
                 f"kept {ball.n_kept}", f"lambda {ball.lam:g}"]  # fmt: skip
        for k, text in enumerate(lines):
            cv2.putText(img, text, (8, y + size // 2 - 30 + 22 * k), font, 0.5, (0, 0, 0), 1,
                        cv2.LINE_AA)  # fmt: skip
        for j, (_, eye, up) in enumerate(VIEWS):
            R_wc = geometry.look_at(np.asarray(eye, float), np.zeros(3), up=up)
            roi = img[y : y + size, label_w + j * size : label_w + (j + 1) * size]
            roi[:] = (30, 30, 30)
            draw_sphere(roi, ball, R_wc.T, point_radius=2, region=balls.region)
            cv2.rectangle(roi, (0, 0), (size - 1, size - 1), GREY, 1)
    words = region_words(balls.region)
    for k, text in enumerate(LEGEND):
        y = img.shape[0] - foot_h + 18 + 20 * k
        cv2.putText(img, text.format(region=words), (label_w, y), font, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
    return img


def _dataset_and_json(args: argparse.Namespace) -> tuple[str, str | None]:
    """DATASET and the --json target; ``coverage --json DATASET`` (argparse gives the
    folder to --json) means the figures on stdout."""
    dataset, target = args.dataset, args.json
    if dataset is None and target not in (None, "-") and Path(target).is_dir():
        dataset, target = target, "-"
    if dataset is None:
        raise ConfigError("coverage needs a DATASET folder (see `watchpose coverage --help`)")
    return dataset, target


def run(args: argparse.Namespace) -> int:
    from edge.dataset.format import Dataset

    args.dataset, json_target = _dataset_and_json(args)
    if args.size < 64:
        raise ConfigError(f"--size must be at least 64 pixels, got {args.size}")
    root = Path(args.dataset)
    dataset = Dataset.open(root)  # a folder that is not a dataset is said as that, first
    out = Path(args.out) if args.out else root / "coverage.png"
    check_writable(out, "--out")
    if json_target not in (None, "-"):
        check_writable(json_target, "--json")
    cfg = collect_settings(dataset.manifest, args)
    balls, counts = rebuild_balls(dataset, cfg)
    picture = render_picture(balls, args.size)
    try:
        written = cv2.imwrite(str(out), picture)
    except cv2.error:
        written = False
    if not written:
        raise ConfigError(f"--out {out}: cannot write the picture there (a .png or .jpg name)")
    figures = {
        "dataset": str(root),
        "picture": str(out),
        "units": "coverage: share of target directions within reach; lambda, reach: chords "
        "on the unit ball; radius_m, interval_m: metres",
        "region": dataclasses.asdict(cfg.region_spec()),
        **counts,
        "shells": balls.coverage(),
        "coverage": {shell_key(b.radius_m): round(b.coverage, 6) for b in balls.balls},
    }
    if json_target in (None, "-"):
        sys.stdout.write(json.dumps(figures, indent=2, default=list) + "\n")
    else:
        write_json(json_target, figures, "--json", default=list)
    return 0
