"""``watchpose export DATASET --format F --out DIR``: a dataset (raw or post-processed)
in the format training or reconstruction code reads: Cambridge Landmarks, 7-Scenes,
COLMAP text, nerfstudio, kapture 1.1; each in its own conventions (docs/postprocess.md).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from edge.cli.postprocess import open_dataset
from edge.files import check_creatable

if TYPE_CHECKING:
    from edge.host.hookspecs import Subcommands


def register(subparsers: Subcommands) -> None:
    from edge.postprocess.exports import FORMATS
    from edge.postprocess.split import RULES

    p = subparsers.add_parser(
        "export",
        help="export a dataset to Cambridge / 7-Scenes / COLMAP / nerfstudio / kapture",
        description="Write the dataset's images and poses in another format's own "
        "conventions (pose direction, axes, pixel centres, units), with a train/test split.",
    )
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--format", required=True, help=" | ".join(FORMATS))
    p.add_argument("--out", required=True, help="output folder (new or empty)")
    p.add_argument(
        "--split",
        default="random:0.2",
        help=f"train/test rule: {', '.join(RULES)} — e.g. random:0.2[:SEED], shell:1.0, "
        "time:0.2, viewpoints:0.2[:SEED] (default random:0.2)",
    )
    p.add_argument("--unit", default="m", help="length unit of the poses: m (default) | mm")
    p.add_argument(
        "--labels",
        default="marker",
        choices=("marker", "refined"),
        help="label set of the poses (default marker; refined: after watchpose map)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from edge.dataset.labels import with_labels
    from edge.errors import ConfigError, InputError
    from edge.postprocess.exports import export

    try:
        ds = with_labels(open_dataset(args.dataset), args.labels)
    except InputError as exc:
        raise ConfigError(str(exc)) from exc
    check_creatable(args.out, "--out", folder=True)  # a bad --out is exit 2, before any write
    print(export(ds, args.out, args.format, args.split, args.unit).line())
    return 0
