"""ARToolKit-style square pattern markers: the ``artoolkit`` tracker and marker family.

Modules: :mod:`.patt` (``.patt`` file I/O), :mod:`.camparam` (ARToolKit camera files),
:mod:`.detect` (dark quads), :mod:`.pattern` (sampling, ZNCC matching, learning),
:mod:`.family` (artwork, built-in patterns, the ARToolKit Nestmarker rig),
:mod:`.tracker` (the tracker). CLI: ``watchpose artoolkit learn IMAGE --out NAME.patt``, ``watchpose artoolkit rig --out
FILE`` (the ARToolKit Nestmarker rig), ``watchpose artoolkit camparam camera_para.dat --out
FILE.json [--size WxH | --crop WxH]``.
"""

from __future__ import annotations

import argparse

from edge import ConfigError, Registration, Subcommands, hookimpl
from plugins.artoolkit.camparam import load_camera_param
from plugins.artoolkit.family import ArtoolkitFamily, default_rig
from plugins.artoolkit.pattern import DEFAULT_BORDER_RATIO
from plugins.artoolkit.tracker import ArtoolkitTracker, learn_to_file


@hookimpl
def watchpose_register_trackers() -> list[Registration]:
    return [
        Registration(
            "artoolkit",
            ArtoolkitTracker,
            "ARToolKit square pattern markers (ZNCC of learned .patt patterns), Nestmarker",
        )
    ]


@hookimpl
def watchpose_register_marker_families() -> list[ArtoolkitFamily]:
    return [ArtoolkitFamily()]


def _run_learn(args: argparse.Namespace) -> int:
    pattern = learn_to_file(
        args.image, args.out, args.border_ratio, args.size, args.index, args.threshold
    )
    print(
        f"learned pattern {pattern.name!r} ({pattern.size}×{pattern.size}, border ratio "
        f"{args.border_ratio}) from {args.image} -> {args.out}"
    )
    return 0


def _run_rig(args: argparse.Namespace) -> int:
    rig = default_rig()
    rig.save(args.out)
    print(f"wrote the ARToolKit Nestmarker rig {rig.name!r} to {args.out}")
    return 0


def _size_arg(option: str, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise ConfigError(f"{option} {value!r}: expected WIDTHxHEIGHT, e.g. 320x240") from None
    return w, h


def _run_camparam(args: argparse.Namespace) -> int:
    size = _size_arg("--size", args.size) if args.size else None
    crop = _size_arg("--crop", args.crop) if args.crop else None
    intr = load_camera_param(args.file, size, crop)
    intr.save(args.out)
    print(f"{args.file} -> {args.out}: {intr.width}x{intr.height}, fx {intr.fx:.3f} px")
    return 0


@hookimpl
def watchpose_register_commands(subparsers: Subcommands) -> None:
    p = subparsers.add_parser("artoolkit", help="ARToolKit pattern tools (learn a .patt)")
    sub = p.add_subparsers(dest="artoolkit_command", required=True)
    learn = sub.add_parser(
        "learn",
        help="learn a pattern from an image of the printed marker (held upright)",
        description="Find the marker's black square in IMAGE, sample its interior and write "
        "an ARToolKit .patt file (16×16, four orientations, B/G/R planes).",
    )
    learn.add_argument("image", help="photo or artwork of the marker, upright")
    learn.add_argument("--out", required=True, help="output .patt file")
    learn.add_argument(
        "--border-ratio",
        type=float,
        default=DEFAULT_BORDER_RATIO,
        help="pattern ratio: inner width / outer width of the black square (default 0.5)",
    )
    learn.add_argument("--size", type=int, default=16, help="pattern resolution (default 16)")
    learn.add_argument(
        "--index",
        type=int,
        default=0,
        help="which dark square to learn, by area: 0 = the largest (default), 1 = the next "
        "(the small marker of a Nestmarker photo) …",
    )
    learn.add_argument(
        "--threshold", default="adaptive", help="'adaptive', 'otsu' or a grey level 0..255"
    )
    learn.set_defaults(func=_run_learn)
    rig = sub.add_parser(
        "rig",
        help="write the ARToolKit Nestmarker rig file (for watchpose marker make / track)",
    )
    rig.add_argument("--out", required=True, help="output rig file (JSON)")
    rig.set_defaults(func=_run_rig)
    cam = sub.add_parser(
        "camparam",
        help="convert an ARToolKit camera_para.dat to this project's intrinsics JSON",
    )
    cam.add_argument("file", help="ARToolKit camera parameter file (ARParam, big-endian)")
    cam.add_argument("--out", required=True, help="output intrinsics JSON")
    cam.add_argument("--size", help="rescale to WIDTHxHEIGHT like arParamChangeSize")
    cam.add_argument(
        "--crop",
        help="a centred WIDTHxHEIGHT window of the calibrated frame (same focal length)",
    )
    cam.set_defaults(func=_run_camparam)
