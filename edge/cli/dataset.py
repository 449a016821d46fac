"""``watchpose dataset review|check|flag|unflag|remove|merge|pack|unpack``: the tools a
user wants before training (docs/dataset.md "Tools")."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.cli.postprocess import open_dataset
from edge.collection.balls import VirtualBalls
from edge.errors import ConfigError, InputError
from edge.files import check_creatable
from edge.types import Sample

if TYPE_CHECKING:
    from edge.host.hookspecs import Subcommands


def _indices(text: str) -> list[int]:
    """``"3,7,10-12"`` → [3, 7, 10, 11, 12]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            if "-" in part:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ConfigError(f"indices must be like 3,7,10-12; got {text!r}") from None
    if not out:
        raise ConfigError("give at least one sample index")
    return out


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser("dataset", help="review, check, edit, merge and pack datasets")
    sub = p.add_subparsers(dest="dataset_command", required=True, metavar="COMMAND")
    r = sub.add_parser("review", help="contact sheets per shell (index, pose, gate figures)")
    r.add_argument("dataset")
    r.add_argument("--out", help="folder of the sheets (default DATASET/review)")
    r.add_argument("--cols", type=int, default=6)
    r.add_argument("--width", type=int, default=240, help="tile width in pixels")
    r.set_defaults(func=run_review)
    c = sub.add_parser(
        "check",
        help="missing/corrupt images, CRC, quaternions, poses outside the shells, duplicates",
    )
    c.add_argument("dataset")
    c.add_argument(
        "--labels",
        default="marker",
        choices=("marker", "refined"),
        help="also require this label set (default marker: the journal's poses)",
    )
    c.set_defaults(func=run_check)
    for name, helptext in (("flag", "flag samples by index"), ("unflag", "clear flags")):
        f = sub.add_parser(name, help=helptext)
        f.add_argument("dataset")
        f.add_argument("indices", help="e.g. 3,7,10-12")
        if name == "flag":
            f.add_argument("--reason", default="flagged")
        f.set_defaults(func=run_flag if name == "flag" else run_unflag)
    m = sub.add_parser("remove", help="remove samples by index (or every flagged one)")
    m.add_argument("dataset")
    m.add_argument("indices", nargs="?", default="", help="e.g. 3,7,10-12")
    m.add_argument("--flagged", action="store_true", help="remove every flagged sample")
    m.add_argument("--reason", default="removed")
    m.set_defaults(func=run_remove)
    g = sub.add_parser("merge", help="merge sessions of the same object into a new dataset")
    g.add_argument("datasets", nargs="+")
    g.add_argument("--out", required=True)
    g.set_defaults(func=run_merge)
    k = sub.add_parser("pack", help="one archive (tar + SHA-256 list) to carry a dataset off")
    k.add_argument("dataset")
    k.add_argument("--out", required=True, help="archive file, e.g. run1.tar")
    k.set_defaults(func=run_pack)
    u = sub.add_parser("unpack", help="extract an archive and verify every file")
    u.add_argument("archive")
    u.add_argument("--out", required=True, help="folder to extract into (new or empty)")
    u.set_defaults(func=run_unpack)


def run_review(args: argparse.Namespace) -> int:
    from edge.dataset.review import contact_sheets

    ds = open_dataset(args.dataset)
    if args.cols < 1 or args.width < 64:
        raise ConfigError("--cols must be >= 1 and --width >= 64")
    out = args.out or Path(args.dataset) / "review"
    check_creatable(out, "--out", folder=True)
    paths = contact_sheets(ds, out, args.cols, args.width)
    for p in paths:
        print(p)
    return 0


def shell_locator(manifest: dict[str, Any]) -> Callable[[Sample], bool]:
    """A function sample → inside some shell, from the manifest's collect settings."""
    from edge.cli.coverage import collect_settings
    from edge.dataset import ball_centre

    ns = argparse.Namespace(shells=None, reach=None, region=None, dataset="dataset")
    cfg = collect_settings(manifest, ns)
    balls: dict[str, VirtualBalls] = {}

    def locate(sample: Sample) -> bool:
        if sample.pose_frame not in balls:
            balls[sample.pose_frame] = cfg.build_balls(ball_centre(manifest, sample.pose_frame))
        shell, _, _ = balls[sample.pose_frame].locate(np.asarray(sample.pose.position))
        return shell is not None

    return locate


def run_check(args: argparse.Namespace) -> int:
    from edge.dataset import Dataset
    from edge.dataset.tools import check

    try:  # unsafe images are problems to list here, not a refusal
        ds = Dataset.open(args.dataset, report_unsafe=True)
    except InputError as exc:
        raise ConfigError(str(exc)) from exc
    problems = check(ds.root, shell_locator(ds.manifest))
    if getattr(args, "labels", "marker") != "marker":
        from edge.dataset.labels import read_label_set

        try:
            covered = read_label_set(ds, args.labels)
        except InputError as exc:
            raise ConfigError(str(exc)) from exc
        missing = [r.index for r in ds if r.index not in covered]
        if missing:
            problems.append(f"label set {args.labels!r}: no label for samples {missing[:10]}")
    for line in problems:
        print(f"{args.dataset}: {line}", file=sys.stderr)
    if problems:
        print(f"{args.dataset}: {len(problems)} problem(s) in {len(ds)} samples", file=sys.stderr)
        return 1
    print(f"{args.dataset}: {len(ds)} samples, no problems (object {ds.object_id})")
    return 0


def run_flag(args: argparse.Namespace) -> int:
    from edge.dataset.tools import flag

    open_dataset(args.dataset)
    n = flag(args.dataset, _indices(args.indices), args.reason)
    print(f"{args.dataset}: {n} sample(s) flagged")
    return 0


def run_unflag(args: argparse.Namespace) -> int:
    from edge.dataset.tools import unflag

    open_dataset(args.dataset)
    n = unflag(args.dataset, _indices(args.indices))
    print(f"{args.dataset}: {n} sample(s) flagged")
    return 0


def run_remove(args: argparse.Namespace) -> int:
    from edge.dataset.tools import remove

    ds = open_dataset(args.dataset)
    if args.flagged:
        indices = [int(k) for k in (ds.manifest.get("flags") or {})]
        if not indices:
            print(f"{args.dataset}: no flagged samples")
            return 0
    else:
        indices = _indices(args.indices)
    n = remove(args.dataset, indices, args.reason)
    print(f"{args.dataset}: {n} sample(s) removed, {len(ds) - n} left")
    return 0


def run_merge(args: argparse.Namespace) -> int:
    from edge.dataset.tools import merge

    for d in args.datasets:
        open_dataset(d)
    check_creatable(args.out, "--out", folder=True)
    n = merge(args.datasets, args.out)
    print(f"{args.out}: {n} samples merged from {len(args.datasets)} datasets")
    return 0


def run_pack(args: argparse.Namespace) -> int:
    from edge.dataset.archive import pack

    open_dataset(args.dataset)
    check_creatable(args.out, "--out")
    n = pack(args.dataset, args.out)
    print(f"{args.out}: {n} files of {args.dataset}")
    return 0


def run_unpack(args: argparse.Namespace) -> int:
    from edge.dataset.archive import unpack
    from edge.errors import InputError

    try:
        root = unpack(args.archive, args.out)
    except InputError as exc:
        raise ConfigError(str(exc)) from exc
    print(f"{root}: unpacked and verified (run `watchpose dataset check {root}`)")
    return 0
