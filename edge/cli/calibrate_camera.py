"""``watchpose calibrate-camera``: a camera's intrinsics from views of a ChArUco board.

Print a board first (``watchpose marker make --charuco 7x5``; check the 50 mm scale bar
with a ruler), then either

* collect views **live** from any camera plugin (``--camera v4l2 --set
  camera.v4l2.device=0``): every frame is searched for the board; a view is kept when it
  puts corners into a part of the image that has few yet (or every ``--every`` seconds,
  for tilt), and a hint says where the board has not been (``move the board to: top left,
  bottom right``); or
* calibrate from **image files** (``--images DIR_OR_GLOB …``).

Writes the intrinsics file the other commands read (``--out``, JSON as
:meth:`edge.Intrinsics.to_dict`), OpenCV YAML (``--yaml``), a report with the RMS
reprojection error and the error of every view (``--report``), and stores the intrinsics
under the camera's key (USB serial or port path, OAK id; ``--key`` to name it) so that
camera picks them up when it opens (:mod:`edge.camera_store`).
"""

from __future__ import annotations

import argparse
import glob
import json
import logging
import sys
from pathlib import Path
from typing import Any

import cv2

from edge.camera_store import save_camera_intrinsics
from edge.errors import CameraError, ConfigError, InputError
from edge.files import check_creatable, check_writable
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext, Subcommands
from edge.host.registry import PluginHost
from edge.markers.camera_calibration import (
    CalibrationResult,
    CoverageGrid,
    calibrate,
    write_opencv_yaml,
)
from edge.markers.charuco import BoardView, CharucoDetector, CharucoSpec

log = logging.getLogger("watchpose.calibrate_camera")
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "calibrate-camera",
        help="camera intrinsics from views of a ChArUco board (live or from image files)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--board", required=True, metavar="FILE", help="board file (.charuco.json)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", nargs="+", metavar="PATH", help="image files, folders or globs")
    src.add_argument("--camera", metavar="NAME", help="collect live from this camera plugin")
    p.add_argument("--config", "-c", metavar="FILE", help="TOML config (camera options)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--views", type=int, default=25, help="live: views to collect (default 25)")
    p.add_argument("--max-frames", type=int, default=5000, help="live: give up after N frames")
    p.add_argument(
        "--every",
        type=float,
        default=1.0,
        metavar="S",
        help="live: also keep a view every S seconds (tilts)",
    )
    p.add_argument("--min-corners", type=int, default=12, help="corners a view needs (default 12)")
    p.add_argument(
        "--model",
        choices=["opencv5", "rational"],
        default="opencv5",
        help="distortion model: k1 k2 p1 p2 k3, or 8 rational coefficients",
    )
    p.add_argument("--out", default="intrinsics.json", metavar="FILE", help="intrinsics JSON")
    p.add_argument("--yaml", metavar="FILE", help="also write OpenCV YAML")
    p.add_argument("--report", metavar="FILE", help="also write the per-view report (JSON)")
    p.add_argument("--key", help="camera key to store under (default: the camera's own)")
    p.add_argument(
        "--store",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="store under the camera's key (default on)",
    )
    p.set_defaults(func=run)


def image_paths(specs: list[str]) -> list[Path]:
    out: list[Path] = []
    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            out += sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
        elif p.exists():
            out.append(p)
        else:
            hits = sorted(Path(h) for h in glob.glob(spec))
            if not hits:
                raise ConfigError(f"--images {spec!r}: no such file, folder or glob match")
            out += hits
    return out


def views_from_images(
    det: CharucoDetector, paths: list[Path]
) -> tuple[list[BoardView], tuple[int, int]]:
    views: list[BoardView] = []
    size: tuple[int, int] | None = None
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"{p}: cannot read as an image")
        s = (img.shape[1], img.shape[0])
        if size is None:
            size = s
        elif s != size:
            raise InputError(f"{p}: {s[0]}x{s[1]}, the other images are {size[0]}x{size[1]}")
        v = det.detect(img, p.name)
        if v is None:
            print(
                f"{p.name}: board not found (fewer than {det.min_corners} corners)", file=sys.stderr
            )
            continue
        views.append(v)
    if size is None:
        raise ConfigError("--images: no image files given")
    return views, size


def collect_live(
    camera: Any, det: CharucoDetector, target: int, max_frames: int, every_s: float
) -> tuple[list[BoardView], tuple[int, int]]:
    """Views from a camera: a frame becomes a view when it adds corners where the image
    has few, or ``every_s`` after the last view; prints the coverage hint as it goes."""
    views: list[BoardView] = []
    grid: CoverageGrid | None = None
    last_t: int | None = None
    size = (0, 0)
    for n in range(max_frames):
        frame = camera.read()
        if frame is None:
            break
        size = (frame.image.shape[1], frame.image.shape[0])
        if grid is None:
            grid = CoverageGrid(size)
        v = det.detect(frame.image, f"frame {frame.index}")
        if v is None:
            continue
        due = last_t is None or (frame.t_ns - last_t) * 1e-9 >= every_s
        if grid.new_cells(v) == 0 and not due:
            continue
        grid.add(v)
        views.append(v)
        last_t = frame.t_ns
        print(
            f"view {len(views)}/{target} (frame {n}): {len(v.ids)} corners, image covered "
            f"{grid.covered:.0%}; {grid.hint()}",
            file=sys.stderr,
            flush=True,
        )
        if len(views) >= target:
            break
    return views, size


def open_camera(args: argparse.Namespace) -> tuple[Any, str]:
    cfg = config_mod.load(args.config, args.overrides, **{"session.camera": args.camera})
    host: PluginHost = getattr(args, "host", None) or PluginHost()
    ctx = PluginContext(host=host, config=cfg.to_dict())
    cam = host.create("camera", args.camera, ctx, cfg.options("camera", args.camera))
    cam.open()
    return cam, str(getattr(cam, "camera_key", "") or "")


def print_result(res: CalibrationResult) -> None:
    K = res.intrinsics.K
    used = [v for v in res.views if v["used"]]
    print(
        f"RMS reprojection error {res.rms_px:.3f} px over {len(used)} views; fx {K[0, 0]:.2f} "
        f"fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} px; distortion "
        + " ".join(f"{d:.4f}" for d in res.intrinsics.dist)
    )
    worst = sorted(res.views, key=lambda v: -v["rms_px"])[:5]
    for v in worst:
        mark = "" if v["used"] else "  (dropped: > 3x the median)"
        print(f"  {v['name']}: {v['corners']} corners, {v['rms_px']:.3f} px{mark}")


def check_args(args: argparse.Namespace) -> None:
    """Counts and output files checked before any view is collected (one line each)."""
    for flag, value, low in (("--views", args.views, 3), ("--max-frames", args.max_frames, 1),
                             ("--min-corners", args.min_corners, 6)):  # fmt: skip
        if value < low:
            raise ConfigError(f"{flag} must be ≥ {low}, got {value}")
    if not args.every >= 0:
        raise ConfigError(f"--every must be ≥ 0 seconds, got {args.every:g}")
    check_creatable(args.out, "--out")
    for flag, path in (("--yaml", args.yaml), ("--report", args.report)):
        if path:
            check_writable(path, flag)


def run(args: argparse.Namespace) -> int:
    check_args(args)
    spec = CharucoSpec.load(args.board)
    det = CharucoDetector(spec, min_corners=args.min_corners)
    key = args.key or ""
    if args.images:
        views, size = views_from_images(det, image_paths(args.images))
    else:
        cam, own_key = open_camera(args)
        key = key or own_key
        try:
            views, size = collect_live(cam, det, args.views, args.max_frames, args.every)
        except CameraError:
            cam.close()
            raise
        cam.close()
    res = calibrate(views, size, model=args.model)
    print_result(res)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res.intrinsics.save(out)
    print(out)
    if args.yaml:
        write_opencv_yaml(args.yaml, res.intrinsics, res.rms_px)
        print(args.yaml)
    if args.report:
        Path(args.report).write_text(
            json.dumps({"board": spec.to_dict(), **res.report()}, indent=2)
        )
        print(args.report)
    if args.store and key:
        path = save_camera_intrinsics(key, res.intrinsics, rms_px=res.rms_px)
        print(f"stored for camera {key}: {path}")
    elif args.store:
        print("not stored per camera: this camera has no key (give --key NAME)", file=sys.stderr)
    return 0
