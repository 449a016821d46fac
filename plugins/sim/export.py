"""``watchpose sim render``: write a synthetic dataset that anyone can check with their own
tools.

Layout of ``--out DIR`` (format ``watchpose-sim-dataset/1``)::

    frames/000000.png …     rendered images (BGR PNG, lossless; JPEG artefacts only if
                            --jpeg-quality was given, then still stored as PNG)
    clean/000000.png …      the same views without markers (only with --clean)
    intrinsics.json         edge.types.Intrinsics.to_dict(): K (px), dist (OpenCV), size
    truth.jsonl             one JSON object per frame (keys below), metres/radians/pixels
    manifest.json           format, units, scene, trajectory, options, frame count
    README.md               this description, for people who only have the folder

Each ``truth.jsonl`` line: ``index``, ``image`` (relative path), ``t_ns``, and the keys of
``Frame.truth`` (see :mod:`plugins.sim.camera`): ``t_s``, ``camera_world``,
``T_cam_object``, ``rigs``, ``elements`` (per element ``R``, ``t`` = ``T_cam←element``,
``corners_px`` TL, TR, BR, BL, ``corners_visible``, ``in_view``, ``visible``,
``visible_fraction``), ``exposure``. ``R`` are row-major 3×3 lists, ``t`` and positions in
metres, pixels in OpenCV's convention (pixel (0, 0) centre at (0, 0)).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import cv2

from edge import ConfigError, PluginContext, Subcommands, WatchPoseError
from plugins.sim.camera import DEFAULT_HFOV_DEG, SimCamera, truth_to_json
from plugins.sim.imu_plugin import register_imu_command

FORMAT = "watchpose-sim-dataset/1"
UNITS = {
    "length": "metres",
    "angle": "radians",
    "image": "pixels, OpenCV convention: pixel (0,0) centre at (0,0)",
    "time": "t_ns nanoseconds, t_s seconds (simulator clock)",
    "pose": "T_a<-b as R (3x3 row-major) and t (m): X_a = R X_b + t",
    "camera_pose_mcs": "[x, y, z] m, [qw, qx, qy, qz] of R_mcs<-cam",
}

README = """# Synthetic WatchPose dataset ({scene}, {trajectory})

Written by `watchpose sim render` (format `{fmt}`).

* `frames/NNNNNN.png` — the rendered frames ({width}×{height}, BGR PNG).
* `clean/NNNNNN.png` — the same views without the printed markers (if present).
* `intrinsics.json` — pinhole intrinsics: `K` (pixels), `dist` (OpenCV k1,k2,p1,p2,k3), size.
* `truth.jsonl` — one JSON object per frame:
  * `index`, `image`, `t_ns` (ns), `t_s` (s);
  * `camera_world`: `R` = R_world←cam (3×3), `position_m` (world, m; z up, floor z = 0);
  * `T_cam_object`: `R`, `t` (m) — the object frame (origin = reference point);
  * `rigs.<name>`: `R`, `t` = T_cam←MCS, `camera_pose_mcs` = [x, y, z (m), qw, qx, qy, qz];
  * `elements.<rig>/<element>`: `family`, `id`, `size_m`, `R`, `t` = T_cam←element,
    `corners_px` (TL, TR, BR, BL; pixel (0,0) centre at (0,0)), `corners_visible`,
    `in_view`, `visible`, `visible_fraction`;
  * `exposure`: `exposure_s`, `gain`, `subframes`.
* `manifest.json` — what made this dataset (scene, trajectory, options) and the units.

Check it with OpenCV alone: detect the markers in `frames/`, compare the corners with
`corners_px`, and `cv2.solvePnP(..., flags=cv2.SOLVEPNP_IPPE_SQUARE)` with `intrinsics.json`
against `R`/`t`.
"""


def register(subparsers: Subcommands) -> None:
    """Add ``watchpose sim render``."""
    p = subparsers.add_parser("sim", help="simulator tools (render a synthetic dataset)")
    sub = p.add_subparsers(dest="sim_command", required=True, metavar="COMMAND")
    register_imu_command(sub)
    r = sub.add_parser(
        "render",
        help="render frames + intrinsics + per-frame ground truth to a folder",
        description="Render a simulated capture to DIR: frames/*.png, intrinsics.json, "
        "truth.jsonl (one JSON per frame: camera pose, T_cam<-marker and projected corners "
        "of every marker element, T_cam<-object), manifest.json and README.md.",
    )
    r.add_argument(
        "--scene", default="pump-room", help="built-in scene (pump-room, narrow-bay) or TOML path"
    )
    r.add_argument(
        "--trajectory",
        default="traditional",
        help="traditional | random | guided | scripted (default traditional)",
    )
    r.add_argument("--path", default="", help="waypoint file (TOML/JSON) for --trajectory scripted")
    r.add_argument("--frames", type=int, default=0, help="number of frames (0 = whole trajectory)")
    r.add_argument("--out", required=True, type=Path, help="output folder (created)")
    r.add_argument("--seed", type=int, default=0, help="random seed (same seed = same dataset)")
    r.add_argument("--width", type=int, default=1024)
    r.add_argument("--height", type=int, default=768)
    r.add_argument(
        "--hfov-deg", type=float, default=DEFAULT_HFOV_DEG, help="horizontal field of view"
    )
    r.add_argument("--fps", type=float, default=0.0, help="frame rate (0 = the trajectory's own)")
    r.add_argument("--exposure-s", type=float, default=1.0 / 120.0)
    r.add_argument("--no-motion-blur", action="store_true")
    r.add_argument("--no-noise", action="store_true")
    r.add_argument("--no-auto-exposure", action="store_true")
    r.add_argument("--defocus-px", type=float, default=0.0)
    r.add_argument(
        "--jpeg-quality", type=int, default=0, help="1-100 to add JPEG artefacts (0 = off)"
    )
    r.add_argument("--clean", action="store_true", help="also write marker-free views to clean/")
    r.add_argument("--force", action="store_true", help="write into a non-empty folder")
    r.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "scene": args.scene,
        "trajectory": args.trajectory,
        "path": args.path,
        "frames": args.frames,
        "fps": args.fps,
        "width": args.width,
        "height": args.height,
        "hfov_deg": args.hfov_deg,
        "seed": args.seed,
        "motion_blur": not args.no_motion_blur,
        "noise": not args.no_noise,
        "auto_exposure": not args.no_auto_exposure,
        "exposure_s": args.exposure_s,
        "defocus_px": args.defocus_px,
        "jpeg_quality": args.jpeg_quality,
        "render_clean": args.clean,
    }


def write_dataset(
    camera: SimCamera,
    out: Path,
    options: dict[str, Any],
    *,
    progress: bool = True,
    force: bool = False,
) -> int:
    """Read every frame of ``camera`` and write the dataset to ``out``; returns the count."""
    from tqdm import tqdm

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise ConfigError(f"output folder {out} is not empty (use --force to write into it)")
    above = next(p for p in out.absolute().parents if p.exists())
    if not above.is_dir():
        raise ConfigError(f"--out {out}: cannot create: {above} is a file")
    intr = camera.open()  # the scene and the trajectory are checked before any file is made
    try:
        n_total = camera.frame_count()
        if n_total is None:
            raise ConfigError("an open-ended trajectory (guided) needs --frames N")
        try:
            (out / "frames").mkdir(parents=True, exist_ok=True)
            if options.get("render_clean"):
                (out / "clean").mkdir(exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot create: {exc.strerror or exc}") from exc
    except BaseException:
        camera.close()
        raise
    intr.save(out / "intrinsics.json")
    count = 0
    try:
        with (
            open(out / "truth.jsonl", "w") as fh,
            tqdm(total=n_total, unit="frame", desc="sim render", disable=not progress) as bar,
        ):
            while True:
                frame = camera.read()
                if frame is None:
                    break
                name = f"{frame.index:06d}.png"
                if not cv2.imwrite(str(out / "frames" / name), frame.image):
                    raise WatchPoseError(f"cannot write {out / 'frames' / name}")
                truth = frame.truth or {}
                if "clean_image" in truth:
                    cv2.imwrite(str(out / "clean" / name), truth["clean_image"])
                rec = {"index": frame.index, "image": f"frames/{name}", "t_ns": frame.t_ns}
                rec.update(truth_to_json(truth))
                fh.write(json.dumps(rec) + "\n")
                count += 1
                bar.update(1)
    finally:
        camera.close()
    scene = camera.scene
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "units": UNITS,
        "frames": count,
        "scene": {
            "name": scene.name if scene else options.get("scene"),
            "source": scene.source if scene else "",
        },
        "trajectory": options.get("trajectory"),
        "options": {k: v for k, v in options.items() if k not in ("scene", "trajectory")},
        "intrinsics": "intrinsics.json",
        "truth": "truth.jsonl",
        "images": "frames/%06d.png",
        "rigs": [pl.rig.to_dict() for pl in scene.rigs] if scene else [],
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    (out / "README.md").write_text(
        README.format(
            scene=manifest["scene"]["name"],
            trajectory=options.get("trajectory"),
            fmt=FORMAT,
            width=intr.width,
            height=intr.height,
        )
    )
    return count


def run(args: argparse.Namespace) -> int:
    options = options_from_args(args)
    camera = SimCamera(PluginContext(host=args.host), **options)
    n = write_dataset(camera, args.out, options, force=args.force)
    print(f"wrote {n} frames to {args.out}")
    return 0
