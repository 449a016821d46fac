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
from edge.collection.balls import VirtualBalls, shell_key
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.overlay import GREY, draw_sphere
from edge.collection.processor import CollectConfig
from edge.errors import ConfigError, InputError

# View directions of the picture's columns (from the ball centre towards the viewer) and
# the world "up" shown upwards in each.
VIEWS: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float]], ...] = (
    ("top (+z)", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    ("front (-y)", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    ("side (+x)", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ("oblique", (1.0, -1.0, 0.8), (0.0, 0.0, 1.0)),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "coverage",
        help="picture and figures of a dataset's virtual balls",
        description=(
            "Draw the virtual balls of a dataset (one row per distance shell, kept "
            "viewpoints as red dots, uncovered targets grey; orthographic views from "
            "above, the front, the side and obliquely) and print the coverage per shell "
            "as JSON."
        ),
    )
    p.add_argument("dataset", help="dataset folder (written by the dataset sink)")
    p.add_argument("--out", metavar="PNG", help="picture file (default DATASET/coverage.png)")
    p.add_argument("--json", metavar="FILE", help="write the figures here (default: stdout)")
    p.add_argument("--shells", metavar="M,M,...", help="override the shell radii (metres)")
    p.add_argument("--reach", type=float, help="override the coverage reach (chord)")
    p.add_argument(
        "--region", choices=["upper", "full", "cone"], help="override the reachable region"
    )
    p.add_argument("--size", type=int, default=260, help="pixels per ball view (default 260)")
    p.set_defaults(func=run)


def collect_settings(manifest: dict[str, Any], args: argparse.Namespace) -> CollectConfig:
    """The ``[collect]`` settings recorded in the manifest, with command-line overrides."""
    recorded = manifest.get("gates") or {}
    names = {f.name for f in dataclasses.fields(CollectConfig)}
    kwargs = {k: v for k, v in recorded.items() if k in names and k != "object_calibration"}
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
        shell, vp, _ = balls.locate(s.pose.position)
        if shell is None:
            counts["outside_shells"] += 1
            continue
        balls.add(shell, vp)
    return balls, counts


def render_picture(balls: VirtualBalls, size: int = 260) -> np.ndarray:
    """One row per shell, one column per view in :data:`VIEWS` (BGR image)."""
    label_w, head_h, foot_h = 150, 30, 24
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
            draw_sphere(roi, ball, R_wc.T, point_radius=2)
            cv2.rectangle(roi, (0, 0), (size - 1, size - 1), GREY, 1)
    cv2.putText(img, "red: kept viewpoints (dark red: far side)   white dots: uncovered targets",
                (label_w, img.shape[0] - 8), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)  # fmt: skip
    return img


def run(args: argparse.Namespace) -> int:
    from edge.dataset.format import Dataset

    root = Path(args.dataset)
    dataset = Dataset.open(root)
    cfg = collect_settings(dataset.manifest, args)
    balls, counts = rebuild_balls(dataset, cfg)
    out = Path(args.out) if args.out else root / "coverage.png"
    if args.size < 64:
        raise ConfigError(f"--size must be at least 64 pixels, got {args.size}")
    picture = render_picture(balls, args.size)
    if not cv2.imwrite(str(out), picture):
        raise InputError(f"cannot write the coverage picture to {out}")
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
    text = json.dumps(figures, indent=2, default=list)
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        sys.stdout.write(text + "\n")
    return 0
