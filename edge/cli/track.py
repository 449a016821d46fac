"""``watchpose track IMAGE… --tracker NAME``: run a tracker on photos and print what it saw.

For checking a printed marker and a camera before going on site. Every observation is
printed with its id, element, corners (px, TL, TR, BR, BL), ``T_cam←marker`` (R, t in
metres, rvec in radians), the camera pose in the marker frame ``[x (m), q (w,x,y,z)]``,
the RMS reprojection error (px) and the reliability; the rig pose ``T_cam←MCS`` and the
camera pose in the MCS follow when a rig was solved, with its predicted σ's (camera
position, % of the distance; rotation, degrees) and, in ``--json``, its 6×6 covariance
(``edge.types.RigPose.covariance``). Without ``--intrinsics`` an ideal
pinhole with ``--hfov`` degrees horizontal field of view (default 65°, the paper's webcam)
is assumed, and the output says so.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.errors import ConfigError, InputError, WatchPoseError
from edge.host.hookspecs import PluginContext, Subcommands
from edge.host.registry import PluginHost
from edge.rig import Rig
from edge.types import CameraPose, Frame, Intrinsics, Tracking

DEFAULT_HFOV_DEG = 65.0


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "track",
        help="run a marker tracker on image files and print every observation",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, …)")
    p.add_argument("--tracker", default="aruco", help="tracker plugin (default: aruco)")
    p.add_argument("--rig", metavar="FILE", help="marker rig file (default: the tracker's)")
    p.add_argument("--intrinsics", metavar="FILE", help="camera intrinsics (JSON or OpenCV YAML)")
    p.add_argument(
        "--hfov",
        type=float,
        default=DEFAULT_HFOV_DEG,
        help="horizontal FOV in degrees assumed without --intrinsics, for trying a photo "
        f"(default {DEFAULT_HFOV_DEG}; collect needs real intrinsics)",
    )
    p.add_argument(
        "--option",
        "-o",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tracker option (VALUE parsed as JSON, else a string), e.g. -o refine=subpix",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def parse_options(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--option {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def _pose_dict(R: np.ndarray, t: np.ndarray) -> dict[str, Any]:
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    cam = CameraPose.from_cam_marker(R, t)
    return {
        "R": np.asarray(R).tolist(),
        "t_m": np.asarray(t).reshape(3).tolist(),
        "rvec_rad": rvec.ravel().tolist(),
        "camera_position_m": cam.position.tolist(),
        "camera_quaternion_wxyz": cam.quaternion.tolist(),
    }


def tracking_dict(tk: Tracking) -> dict[str, Any]:
    """JSON-ready form of one image's tracking result."""
    obs = []
    for o in tk.observations:
        obs.append(
            {
                "id": o.marker_id,
                "element": o.element,
                "family": o.family,
                "corners_px": np.asarray(o.corners).tolist(),
                **_pose_dict(o.R, o.t),
                "reprojection_error_px": o.reprojection_error,
                "reliability": o.reliability,
            }
        )
    rig = None
    if tk.rig_pose is not None:
        rp = tk.rig_pose
        rig = {
            "rig": rp.rig,
            "elements": list(rp.elements),
            **_pose_dict(rp.R, rp.t),
            "reprojection_error_px": rp.reprojection_error,
            "reliability": rp.reliability,
            # predicted uncertainty (issue 29); null where not computed or unbounded
            "position_std_pct": _finite_or_none(rp.position_std_pct),
            "rotation_std_deg": _finite_or_none(rp.rotation_std_deg),
            # 6×6, [ω (rad, camera frame) | t (m)] of T_cam←MCS (edge.types.RigPose)
            "covariance": (
                rp.covariance.tolist()
                if rp.covariance is not None and np.all(np.isfinite(rp.covariance))
                else None
            ),
        }
    return {"observations": obs, "rig_pose": rig}


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _intrinsics_for(
    image: np.ndarray, base: Intrinsics | None, hfov: float
) -> tuple[Intrinsics, str]:
    h, w = image.shape[:2]
    if base is None:
        return Intrinsics.from_fov(w, h, hfov), f"assumed: ideal pinhole, hfov {hfov:g}°"
    if base.size != (w, h):
        return base.scaled(w, h), f"scaled from {base.size[0]}×{base.size[1]} to {w}×{h}"
    return base, "from file"


def _print_text(path: str, note: str, result: dict[str, Any]) -> None:
    print(f"{path}: {len(result['observations'])} observation(s); intrinsics {note}")
    for o in result["observations"]:
        x = ", ".join(f"{v:.4f}" for v in o["camera_position_m"])
        q = ", ".join(f"{v:.4f}" for v in o["camera_quaternion_wxyz"])
        t = ", ".join(f"{v:.4f}" for v in o["t_m"])
        rv = ", ".join(f"{v:.4f}" for v in o["rvec_rad"])
        corners = " ".join(f"({u:.1f},{v:.1f})" for u, v in o["corners_px"])
        print(
            f"  id {o['id']} element {o['element'] or '-'} [{o['family']}] corners {corners}\n"
            f"    T_cam<-marker rvec [{rv}] rad, t [{t}] m\n"
            f"    camera x [{x}] m, q [{q}]; reprojection {o['reprojection_error_px']:.3f} px, "
            f"reliability {o['reliability']:.2f}"
        )
    rp = result["rig_pose"]
    if rp is not None:
        x = ", ".join(f"{v:.4f}" for v in rp["camera_position_m"])
        q = ", ".join(f"{v:.4f}" for v in rp["camera_quaternion_wxyz"])
        print(
            f"  rig {rp['rig']} from {'+'.join(rp['elements'])}: camera x [{x}] m, q [{q}]; "
            f"reprojection {rp['reprojection_error_px']:.3f} px, reliability "
            f"{rp['reliability']:.2f}"
            + (
                f", σ position {rp['position_std_pct']:.3f} % of the distance, rotation "
                f"{rp['rotation_std_deg']:.3f}°"
                if rp["position_std_pct"] is not None and rp["rotation_std_deg"] is not None
                else ""
            )
        )


def run(args: argparse.Namespace) -> int:
    """Track every image; exit code 2 when an image was missing, unreadable or refused by
    the tracker (the others are still reported), else 0."""
    host: PluginHost = getattr(args, "host", None) or PluginHost()
    if not 1.0 <= args.hfov <= 170.0:
        raise ConfigError(f"--hfov is a horizontal field of view in 1–170°, got {args.hfov:g}")
    base = None
    if args.intrinsics:
        try:
            base = Intrinsics.load(args.intrinsics)
        except ValueError as exc:
            raise ConfigError(f"--intrinsics: {exc}") from exc
    rig = Rig.load(args.rig) if args.rig else None
    ctx = PluginContext(host=host, rig=rig, intrinsics=base)
    tracker = host.create("tracker", args.tracker, ctx, parse_options(args.option))
    failures = 0
    results = []
    try:
        for i, path in enumerate(args.images):
            image = cv2.imread(path, cv2.IMREAD_COLOR) if Path(path).is_file() else None
            if image is None:
                why = "no such file" if not Path(path).exists() else "unreadable or corrupt image"
                print(f"watchpose: error: {path}: {why}", file=sys.stderr)
                failures += 1
                results.append({"image": path, "error": why})
                continue
            intr, note = _intrinsics_for(image, base, args.hfov)
            frame = Frame(image=image, t_ns=0, intrinsics=intr, source=path, index=i)
            if hasattr(tracker, "rig_tracker"):
                tracker.rig_tracker.reset()  # photos are independent: no temporal state
            try:
                tk = tracker.track(frame)
            except (InputError, WatchPoseError) as exc:
                print(f"watchpose: error: {path}: {exc}", file=sys.stderr)
                failures += 1
                results.append({"image": path, "error": str(exc)})
                continue
            result = tracking_dict(tk)
            if args.json:
                results.append(
                    {"image": path, "intrinsics": {"note": note, **intr.to_dict()}, **result}
                )
            else:
                _print_text(path, note, result)
    finally:
        tracker.close()
    if args.json:
        doc = {
            "tracker": args.tracker,
            "units": {"t": "metres", "rvec": "radians", "corners": "pixels"},
            "images": results,
        }
        print(json.dumps(doc, indent=2))
    return 2 if failures else 0
