"""``watchpose postprocess DATASET --out DIR``: inpaint the marker and augment every
sample into a new dataset (the raw one is never touched), on all cores or on Ray.

Defaults are the paper's counts: the inpainted image (Navier–Stokes), then 4 rotations ×
4 zooms inside the sample's shell interval (17 images per sample), JPEG q90. The shells come from the
dataset's manifest (its ``[collect]`` settings). See ``docs/postprocess.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from edge.collection.balls import shell_intervals
from edge.errors import ConfigError, InputError
from edge.files import check_creatable

if TYPE_CHECKING:
    from edge.dataset import Dataset
    from edge.host.hookspecs import Subcommands
    from edge.postprocess.pipeline import PostprocessSettings


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "postprocess",
        help="inpaint the marker and augment a dataset into a new one",
        description="Turn a collected dataset into training data: the marker of every sample "
        "is inpainted, then every image is rotated about the optical axis and zoomed to "
        "imitate nearer cameras, with the pose labels moved to match. Writes a new dataset "
        "(same format) with a manifest recording what was done; resumable (run it again "
        "after an interruption: it does only what is missing).",
    )
    p.add_argument("dataset", help="the collected dataset folder")
    p.add_argument("--out", required=True, help="output folder (new, or this run's to resume)")
    g = p.add_argument_group("inpainting")
    g.add_argument(
        "--inpaint",
        default="ns",
        help="ns (default: the best measured, docs/postprocess.md) | telea | exemplar | patchmatch",
    )
    g.add_argument("--margin-mm", type=float, default=10.0, help="marker region grown in its plane")
    g.add_argument("--margin-px", type=int, default=3, help="and dilated by this many pixels")
    g = p.add_argument_group("augmentation")
    g.add_argument(
        "--rotations",
        default="-10,-5,5,10",
        help="in-plane rotations in degrees, comma-separated, as --rotations=-10,-5,5,10 "
        "(the default; '' = none; + = counter-clockwise on screen)",
    )
    g.add_argument("--zooms", type=int, default=4, help="zoom steps per shell interval (0 = none)")
    g.add_argument("--zoom-mode", default="pose", help="pose (camera moved forward) | focal")
    g.add_argument("--max-zoom", type=float, default=1.7, help="largest zoom factor")
    g.add_argument(
        "--photometric", action="store_true", help="vary brightness/contrast/white balance"
    )
    g.add_argument("--border", default="reflect", help="rotation corners: reflect | constant")
    g.add_argument("--seed", type=int, default=0, help="seed of the photometric draws")
    g = p.add_argument_group("output")
    g.add_argument("--image-format", default="jpeg", help="jpeg (default) | png")
    g.add_argument("--jpeg-quality", type=int, default=90)
    g = p.add_argument_group("engine")
    g.add_argument("--engine", default="local", help="local (process pool) | ray")
    g.add_argument("--workers", type=int, default=0, help="processes / Ray CPUs (0 = all cores)")
    g.add_argument(
        "--address", default=None, help="Ray cluster address (e.g. auto, ray://host:10001)"
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def open_dataset(path: str) -> Dataset:
    """:class:`edge.dataset.Dataset` at ``path``; a folder that is not one is a usage error."""
    from edge.dataset import Dataset

    try:
        return Dataset.open(path)
    except InputError as exc:
        raise ConfigError(str(exc)) from exc


def zoom_ranges(manifest: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """Per shell key the distances the zooms imitate: from the next smaller shell (the
    smallest shell's lower bound for the smallest) to the shell."""
    from edge.cli.coverage import collect_settings

    ns = argparse.Namespace(shells=None, reach=None, region=None, dataset="dataset")
    cfg = collect_settings(manifest, ns)
    radii = [float(r) for r in cfg.shells]
    intervals = shell_intervals(radii, cfg.shell_bounds, cfg.shell_intervals_m or None)
    out = {}
    for k, r in enumerate(radii):
        lo = radii[k - 1] if k else intervals[0][0]
        out[f"{r:g}"] = (float(lo), r)
    return out


def settings_from_args(args: argparse.Namespace, manifest: dict[str, Any]) -> PostprocessSettings:
    from edge.postprocess.exemplar import ExemplarSettings
    from edge.postprocess.inpaint import InpaintSettings
    from edge.postprocess.mask import MaskSettings
    from edge.postprocess.pipeline import PostprocessSettings

    try:
        rotations = tuple(float(a) for a in args.rotations.split(",") if a.strip())
    except ValueError:
        raise ConfigError(
            f"--rotations must be comma-separated degrees, got {args.rotations!r}"
        ) from None
    if args.margin_mm < 0 or args.margin_px < 0:
        raise ConfigError("--margin-mm and --margin-px must be >= 0")
    return PostprocessSettings(
        inpaint=InpaintSettings(method=args.inpaint, exemplar=ExemplarSettings()),
        mask=MaskSettings(margin_m=args.margin_mm / 1000.0, margin_px=args.margin_px),
        rotations_deg=rotations,
        zoom_steps=args.zooms,
        zoom_mode=args.zoom_mode,
        max_zoom=args.max_zoom,
        zoom_ranges_m=zoom_ranges(manifest) if args.zooms else {},
        photometric=args.photometric,
        border=args.border,
        image_format=args.image_format,
        jpeg_quality=args.jpeg_quality,
        seed=args.seed,
    )


def run(args: argparse.Namespace) -> int:
    from edge.postprocess.engine import postprocess

    ds = open_dataset(args.dataset)
    check_creatable(args.out, "--out", folder=True)  # a bad --out is exit 2, before any write
    settings = settings_from_args(args, ds.manifest)
    if args.workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {args.workers}")
    report = postprocess(
        Path(args.dataset),
        Path(args.out),
        settings,
        engine=args.engine,
        workers=args.workers or None,
        address=args.address,
        progress=not args.no_progress,
    )
    print(report.line(), file=sys.stdout)
    return 0
