"""``watchpose calibrate-object``: reference points of the object triangulated in the MCS
from two or more views with known marker poses → the object frame and the ball centre
(paper, end of §3.2), written as JSON for ``[collect].object_calibration``.

Three ways in:

* ``--views FILE`` — a JSON list of views, each ``{"R": 3×3, "t": [3] (T_cam←MCS,
  metres), "points_px": {"name": [u, v], …}}`` with ``"intrinsics"`` per view or at the
  top level (``{"intrinsics": {...}, "views": [...]}``);
* interactive (default) — frames come from ``--camera`` through ``--tracker``; every
  ``--every``-th tracked frame is saved (with the virtual box drawn) to ``--work DIR`` and
  the prompt asks whether to use it and, if so, for lines ``NAME U V`` (pixel position of
  a reference point in that image; empty line ends the view, ``q`` ends the session);
* scripted — a camera that knows where the reference points are in its own frames
  (:class:`edge.host.interfaces.ReferencePointSource`; the simulator plugin adds the flag
  that asks it to) clicks them itself, with the marker pose from ``--tracker`` if given,
  else from the camera's truth. The result is compared with the true object frame and
  the errors printed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from edge import geometry
from edge.cli.common import add_session_arguments, host_for, load_config
from edge.collection.object_calibration import CalibrationView, calibrate
from edge.errors import ConfigError, InputError
from edge.files import check_writable, read_json, write_json
from edge.host.hookspecs import Subcommands
from edge.host.interfaces import ReferencePointSource
from edge.types import Frame, Intrinsics

# Frames a scripted run (a camera that clicks the reference points) reads at most when
# neither the config nor --max-frames limits them.
SCRIPTED_MAX_FRAMES = 600


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "calibrate-object",
        help="triangulate object reference points in the MCS (object frame, ball centre)",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_session_arguments(p)
    g = p.add_argument_group("object calibration")
    g.add_argument("--views", metavar="FILE", help="views with marker poses and point pixels")
    g.add_argument("--n-views", type=int, default=3, help="views to use (default 3, ≥ 2)")
    g.add_argument("--every", type=int, default=10, help="offer every N-th tracked frame")
    g.add_argument("--work", metavar="DIR", help="where offered frames are saved (interactive)")
    g.add_argument("--origin", help="reference point that is the object origin (default centroid)")
    g.add_argument("--x-point", help="reference point the object x axis points at")
    g.add_argument("--plane-point", help="third point fixing the object's xy plane")
    g.add_argument("--ball-centre", help="reference point that is the ball centre (default origin)")
    g.add_argument("--output", "-o", metavar="FILE", default="object-calibration.json",
                   help="result JSON (default object-calibration.json)")  # fmt: skip
    p.set_defaults(func=run)


# -- views from a file ---------------------------------------------------------------------


def views_from_file(path: str | Path) -> list[CalibrationView]:
    """Read ``--views``: see the module docstring for the format."""
    path = Path(path)
    data = read_json(path, "views file", InputError)
    common = None
    if isinstance(data, dict):
        common = data.get("intrinsics")
        data = data.get("views")
    if not isinstance(data, list):
        raise InputError(f"views file {path}: expected a list of views (or {{'views': [...]}})")
    views = []
    for i, v in enumerate(data):
        where = f"views file {path}: view {i}"
        try:
            intr_dict = v.get("intrinsics") or common
            if not isinstance(intr_dict, dict):
                raise KeyError("intrinsics")
            intr = Intrinsics.from_dict(intr_dict)
            pts = {str(k): (float(p[0]), float(p[1])) for k, p in v["points_px"].items()}
            R = np.asarray(v["R"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(v["t"], dtype=np.float64).reshape(3)
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise InputError(
                f"{where}: needs R (3x3), t (3), points_px and intrinsics: {exc}"
            ) from exc
        views.append(CalibrationView(R=R, t=t, intrinsics=intr, points_px=pts, label=f"view {i}"))
    return views


# -- views from a camera (interactive or scripted) -----------------------------------------


def _marker_pose(
    frame: Frame, tracker: Any, source: ReferencePointSource
) -> tuple[np.ndarray, np.ndarray, str] | None:
    """``(R, t, label)`` of ``T_cam←MCS``: from the tracker, else the source's truth."""
    if tracker is not None:
        tr = tracker.track(frame)
        if tr.rig_pose is None:
            return None
        return tr.rig_pose.R, tr.rig_pose.t, "tracker"
    pose = source.marker_pose_truth(frame)
    if pose is None:
        return None
    return np.asarray(pose[0]), np.asarray(pose[1]), "ground truth"


def scripted_views(
    frames: Any, tracker: Any, source: ReferencePointSource, n_views: int
) -> tuple[list[CalibrationView], str]:
    """Views from a camera that clicks the reference points itself: every frame with a
    marker pose (tracker, else the source's truth) that the source clicks, until
    ``n_views``. Returns the views and where their marker poses came from."""
    views: list[CalibrationView] = []
    pose_source = ""
    for frame in frames:
        pose = _marker_pose(frame, tracker, source)
        if pose is None:
            continue
        R, t, pose_source = pose
        if frame.intrinsics is None:
            raise InputError("scripted object calibration: the camera gives no intrinsics")
        points = source.click_reference_points(frame)
        if points is None:
            continue
        views.append(CalibrationView(R=R, t=t, intrinsics=frame.intrinsics, points_px=points,
                                     label=f"frame {frame.index}"))  # fmt: skip
        if len(views) >= n_views:
            break
    if len(views) < 2:
        raise InputError(
            f"scripted object calibration: found {len(views)} usable view(s) (marker tracked, "
            "reference points clicked by the camera); give a longer run (--max-frames)"
        )
    return views, pose_source


def interactive_views(
    frames: Any, tracker: Any, n_views: int, every: int, work: Path, stdin: TextIO, out: TextIO
) -> list[CalibrationView]:
    """Offer tracked frames one by one; the user types point pixels for the ones used."""
    from edge.collection.overlay import OverlayRenderer

    work.mkdir(parents=True, exist_ok=True)
    views: list[CalibrationView] = []
    renderer = OverlayRenderer()
    seen = 0
    for frame in frames:
        tr = tracker.track(frame)
        if tr.rig_pose is None:
            continue
        seen += 1
        if (seen - 1) % max(1, every):
            continue
        rig = getattr(tracker, "rig", None)
        img = frame.image
        if rig is not None and frame.intrinsics is not None:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
            renderer.draw_boxes(img, rig, tr.rig_pose.R, tr.rig_pose.t, tr.rig_pose.elements,
                                frame.intrinsics)  # fmt: skip
        path = work / f"view-{frame.index:06d}.png"
        cv2.imwrite(str(path), img)
        out.write(f"frame {frame.index} saved to {path} (marker tracked). Use it? [y/N/q] ")
        out.flush()
        answer = stdin.readline().strip().lower()
        if answer == "q":
            break
        if answer != "y":
            continue
        out.write("type reference points as 'NAME U V' (pixels), empty line to finish:\n")
        points: dict[str, tuple[float, float]] = {}
        while True:
            line = stdin.readline()
            if not line.strip():
                break
            parts = line.split()
            try:
                if len(parts) != 3:
                    raise ValueError
                points[parts[0]] = (float(parts[1]), float(parts[2]))
            except ValueError:
                out.write(f"  not 'NAME U V': {line.strip()!r} (ignored)\n")
        if points and frame.intrinsics is not None:
            views.append(CalibrationView(tr.rig_pose.R, tr.rig_pose.t, frame.intrinsics, points,
                                         label=f"frame {frame.index}"))  # fmt: skip
        if len(views) >= n_views:
            break
    return views


def _frames(camera: Any, intrinsics: Intrinsics | None, limit: int) -> Iterator[Frame]:
    n = 0
    while limit <= 0 or n < limit:
        frame = camera.read()
        if frame is None:
            return
        if frame.intrinsics is None:
            frame.intrinsics = intrinsics
        n += 1
        yield frame


def run(args: argparse.Namespace) -> int:
    if args.n_views < 2:
        raise ConfigError(f"--n-views must be at least 2, got {args.n_views}")
    check_writable(args.output, "--output")
    truth = None
    frame_points: tuple[str | None, str | None, str | None] = (None, None, None)
    truth_name = ""
    if args.views:
        views = views_from_file(args.views)
        source = "views file"
    else:
        from edge.host.parts import build_parts

        cfg = load_config(args)
        host = host_for(cfg, args)
        parts = build_parts(host, cfg)
        intrinsics = parts.camera.open()
        intrinsics = parts.ctx.intrinsics or intrinsics
        clicker = _clicker(parts.camera)
        limit = cfg.session.max_frames or (SCRIPTED_MAX_FRAMES if clicker else 0)
        try:
            frames = _frames(parts.camera, intrinsics, limit)
            if clicker is not None:
                views, source = scripted_views(frames, parts.tracker, clicker, args.n_views)
                truth = clicker.object_frame_truth()
                frame_points = clicker.object_frame_points
                truth_name = clicker.truth_name
            else:
                if parts.tracker is None:
                    raise ConfigError(
                        "calibrate-object needs --tracker (or --views, or a camera that clicks "
                        "the reference points itself)"
                    )
                work = Path(args.work or "calibrate-object-views")
                views = interactive_views(frames, parts.tracker, args.n_views, args.every, work,
                                          sys.stdin, sys.stdout)  # fmt: skip
                source = "tracker"
        finally:
            parts.camera.close()
            if parts.tracker is not None:
                parts.tracker.close()
    if len(views) < 2:
        raise InputError(f"object calibration needs at least two views, got {len(views)}")
    origin = args.origin or frame_points[0]
    x_point = args.x_point or frame_points[1]
    plane_point = args.plane_point or frame_points[2]
    calib = calibrate(views, origin, x_point, plane_point, args.ball_centre)
    calib.save(args.output)
    print(f"object calibration from {len(views)} views (marker poses: {source}) → {args.output}")
    for name, p in calib.points.items():
        print(f"  {name:>12}: MCS {np.round(p * 1000, 1)} mm, rms {calib.rms_px[name]:.2f} px")
    if truth is not None:
        err_mm = 1000 * float(np.linalg.norm(calib.t_mcs_object - truth[1]))
        err_deg = geometry.rotation_error_deg_matrices(calib.R_mcs_object, truth[0])
        print(f"  against {truth_name}: origin {err_mm:.2f} mm, axes {err_deg:.3f} deg")
        summary = {"origin_error_mm": err_mm, "axes_error_deg": err_deg}
        write_json(Path(args.output).with_suffix(".check.json"), summary, "--output")
    return 0


def _clicker(camera: object) -> ReferencePointSource | None:
    """``camera`` if it clicks the reference points itself and was asked to, else None."""
    if isinstance(camera, ReferencePointSource) and camera.clicks_reference_points:
        return camera
    return None
