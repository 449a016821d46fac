"""``watchpose map DATASET… --out DIR``: the object's 3D feature map from collected views.

The datasets' images, their labelled poses (the marker's by default) and intrinsics go
through :func:`edge.localization.build_map` (features, pairs by pose, epipolar-verified
matches, tracks, triangulation, bundle adjustment with the labels as priors); the map
folder is written to ``--out`` and the refined poses into each dataset as its
``refined`` label set (``--no-refined-labels``: not). See docs/models.md, "The feature
map". A dataset without intrinsics, a folder that is not a dataset, or datasets of two
objects are one line and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from edge.errors import ConfigError, InputError
from edge.files import check_creatable
from edge.host.hookspecs import Subcommands


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "map",
        help="build the object's 3D feature map from collected datasets",
        description="Build the per-object 3D feature map that the feature-map estimator "
        "localizes against: local features of every view, matched between views chosen by "
        "their known poses, verified against the known epipolar geometry, triangulated and "
        "bundle-adjusted (points and poses, the labels as priors). Writes DIR (manifest, "
        "arrays, COLMAP text model) and, into each dataset, the refined poses as the "
        "'refined' label set beside the marker's.",
    )
    p.add_argument("datasets", nargs="+", metavar="DATASET", help="collected dataset folder(s)")
    p.add_argument("--out", required=True, help="the map folder to write (created)")
    p.add_argument(
        "--labels",
        default="marker",
        choices=("marker", "refined"),
        help="label set whose poses are the known poses and priors",
    )
    p.add_argument("--feature", default="orb", choices=("orb", "sift"), help="local features")
    p.add_argument("--features", type=int, default=3000, help="keypoints per image")
    p.add_argument(
        "--fast-threshold", type=int, default=5, help="ORB's FAST threshold (grey levels)"
    )
    p.add_argument("--pairs", type=int, default=8, help="view pairs per view (by pose)")
    p.add_argument(
        "--prior-rotation-deg",
        type=float,
        default=0.1,
        help="σ of the labels' rotation (the marker's, docs/trackers.md)",
    )
    p.add_argument(
        "--prior-t-fraction",
        type=float,
        default=0.002,
        help="σ of the labels' marker position in the camera, as a fraction of the distance",
    )
    p.add_argument("--object-id", default=None, help="override the datasets' object id")
    p.add_argument(
        "--no-refined-labels", action="store_true", help="do not write the refined label set"
    )
    p.add_argument("--json", default=None, help="also write the build report to this file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from edge.dataset import Dataset
    from edge.localization import FeatureParams, PriorSigmas, build_map

    out = Path(args.out)
    check_creatable(out, "--out", folder=True)
    if args.json:
        check_creatable(args.json, "--json")
    if args.features < 100:
        raise ConfigError(f"--features must be ≥ 100, got {args.features}")
    if args.pairs < 1:
        raise ConfigError(f"--pairs must be ≥ 1, got {args.pairs}")
    if not (args.fast_threshold >= 1 and args.prior_rotation_deg > 0 and args.prior_t_fraction > 0):
        raise ConfigError(
            "--fast-threshold must be ≥ 1, --prior-rotation-deg and --prior-t-fraction > 0"
        )
    datasets = []
    for path in args.datasets:
        if not Path(path).is_dir():
            raise ConfigError(f"{path}: no such dataset folder")
        try:
            datasets.append(Dataset.open(path))
        except InputError as exc:
            raise ConfigError(str(exc)) from exc
    existing = out / "featuremap.json"
    if existing.is_file():  # never replace the map of another object
        try:
            other = json.loads(existing.read_text()).get("object_id")
        except (OSError, ValueError):
            other = None
        ours = args.object_id or datasets[0].object_id
        if other is not None and ours is not None and other != ours:
            raise ConfigError(f"--out {out}: holds the map of object {other!r}, not {ours!r}")
    feature = FeatureParams(
        kind=args.feature, max_features=args.features, orb_fast_threshold=args.fast_threshold
    )
    prior = PriorSigmas(rotation_deg=args.prior_rotation_deg, t_fraction=args.prior_t_fraction)
    bars: dict[str, Any] = {}

    def progress(stage: str, done: int, total: int) -> None:
        if args.no_progress:
            return
        from tqdm import tqdm

        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(total=total, desc=stage, unit="step", leave=False)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    try:
        report = build_map(
            datasets,
            out,
            labels=args.labels,
            feature=feature,
            prior=prior,
            pairs_per_view=args.pairs,
            object_id=args.object_id,
            write_refined=not args.no_refined_labels,
            progress=progress,
        )
    finally:
        for bar in bars.values():
            bar.close()
    if args.json:
        Path(args.json).write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    print(report.summary(), file=sys.stdout)
    return 0
