"""The localization processor: per frame, the estimator's pose, the live error against
the marker, the "collect more here" map (issue 15; the paper's Figure 15) and the record
of every pose (issue 26).

Per frame (:meth:`LocalizationProcessor.process`, tracking excluded):

1. the estimator (:class:`edge.host.interfaces.PoseEstimator`) picks the object whose rig
   is in view (if it can) and estimates the camera pose from the image alone, in the
   object's model frame (MCS or object), saying where the pose came from (map, track,
   regressor, none) and whether it is confident (:class:`edge.types.PoseEstimate`); an
   estimator that raises is isolated (the frame gets no pose);
2. optional temporal smoothing (:class:`~edge.localization.smoothing.PoseSmoother`);
3. when the marker is tracked, its pose is the ground truth: the live position error
   (mm) and rotation error (degrees, ``2·acos|⟨q₁,q₂⟩|``) go into ``FrameResult.metrics``
   and, where they are large, the viewpoint is marked on the virtual ball
   (:class:`~edge.localization.needs.NeedsMap`); a tracked rig that is not the object's
   is said once (another object's model);
4. the frame's line of ``OUT/poses.jsonl`` (docs/models.md);
5. :meth:`draw_overlay` (only when a sink takes the frame) re-projects the marker's box
   from the estimated pose (green confident, orange coarse) beside the tracked one
   (blue), as the paper's Figure 15, with the ball of "collect more here" marks (red) and
   the figures.

``FrameResult.metrics`` keys (all floats): ``estimate_latency_ms``; ``pose_inliers``,
``pose_confident`` (1/0), ``pose_source`` (index into ``edge.types.POSE_SOURCES``);
with a pose ``predicted_x_mm``, ``predicted_y_mm``, ``predicted_z_mm``, ``predicted_qw``
… ``predicted_qz`` (the model's frame, camera centre and camera-to-world quaternion) and
``predicted_distance_m`` (from the ball centre); with the marker in view also
``live_position_error_mm``, ``live_rotation_error_deg`` and ``distance_m`` (true
distance from the ball centre, m).
"""

from __future__ import annotations

import collections
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from edge.collection.balls import VirtualBalls
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.overlay import BLUE, GREEN, ORANGE, OverlayRenderer
from edge.collection.processor import (
    CollectConfig,  # the balls (shells, centre, object calibration)
)
from edge.errors import ConfigError
from edge.geometry import rotation_error_deg
from edge.host.config import register_section
from edge.host.interfaces import PoseEstimator
from edge.host.loop import TrackingOnly
from edge.host.session_info import FrameResult, SessionInfo
from edge.localization.needs import NeedsMap
from edge.localization.smoothing import PoseSmoother
from edge.rig import Rig
from edge.types import POSE_SOURCES, CameraPose, Frame, ObjectInfo, PoseEstimate, Tracking

log = logging.getLogger("watchpose.localize")

POSES_NAME = "poses.jsonl"


@register_section("localize")
@dataclass
class LocalizeConfig:
    """The ``[localize]`` table.

    ``estimator`` names the estimator plugin (its options: ``[estimator.NAME]``), or
    ``"auto"``: the first of ``auto_estimators`` that can be built with its options — the
    feature map of the object's registry entry when it has one, else the regressor;
    ``smoothing_s`` the smoothing time constant in seconds (0 = off); a viewpoint is
    marked "collect more here" when the live error exceeds ``collect_more_position_mm``
    or ``collect_more_rotation_deg``, marks at least ``collect_more_lambda`` (chord on the
    unit ball) apart; ``collect_more_file`` is written into ``--out`` at the end. The
    balls (shells, centre, object calibration) are the ``[collect]`` table's.
    """

    estimator: str = "auto"
    auto_estimators: list[str] = field(default_factory=lambda: ["feature-map", "onnx"])
    smoothing_s: float = 0.0
    collect_more_position_mm: float = 50.0
    collect_more_rotation_deg: float = 5.0
    collect_more_lambda: float = 0.2
    collect_more_file: str = "collect_more.json"

    def validate(self) -> None:
        if self.smoothing_s < 0:
            raise ConfigError(f"localize.smoothing_s must be ≥ 0, got {self.smoothing_s}")
        if self.collect_more_position_mm <= 0 or self.collect_more_rotation_deg <= 0:
            raise ConfigError("localize.collect_more_position_mm and _rotation_deg must be > 0")
        if not 0.0 <= self.collect_more_lambda <= 2.0:
            raise ConfigError(
                f"localize.collect_more_lambda is a chord in [0, 2], got {self.collect_more_lambda}"
            )


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if len(a) == 0:
        return {}
    return {"median": float(np.median(a)), "mean": float(np.mean(a)), "max": float(np.max(a))}


class LocalizationProcessor(TrackingOnly):
    """Per-frame localization (see the module doc).

    ``estimator`` is a :class:`edge.host.interfaces.PoseEstimator`: the object follows
    the rig in view (``select_for_rig``), estimates in the object frame are mapped to the
    MCS with the object's calibration (``object_info``; ``calibration`` — the ``[collect]
    object_calibration`` — overrides it), and the object's rig draws the box when the
    session has none. With ``out_dir`` every frame's estimate goes to
    ``OUT/poses.jsonl`` (:data:`POSES_NAME`).
    """

    def __init__(
        self,
        estimator: PoseEstimator,
        settings: LocalizeConfig,
        balls: VirtualBalls,
        rig: Rig | None = None,
        calibration: ObjectCalibration | None = None,
        out_dir: Path | None = None,
        inset_px: int = 220,
    ) -> None:
        self.estimator = estimator
        self.settings = settings
        self.rig = rig
        self.calibration = calibration
        self.out_dir = out_dir
        self.needs = NeedsMap(
            balls, settings.collect_more_position_mm, settings.collect_more_rotation_deg
        )
        self.smoother = PoseSmoother(settings.smoothing_s) if settings.smoothing_s > 0 else None
        self.renderer = OverlayRenderer(inset_px=inset_px)
        self.frames = 0
        self.latencies_ms: list[float] = []
        self.position_errors_mm: list[float] = []
        self.rotation_errors_deg: list[float] = []
        self.sources: collections.Counter[str] = collections.Counter()
        self.confident = 0
        self.estimator_errors = 0
        self.object_id: str = estimator.select_for_rig(None)
        self._info: dict[str, ObjectInfo] = {}
        self._calibrations: dict[str, ObjectCalibration | None] = {}
        self.current_shell: int | None = None
        self._warned_frame = False
        self.mismatch: str | None = None  # why the model is not for what is in view
        self.poses_path = Path(out_dir) / POSES_NAME if out_dir is not None else None
        self._poses: TextIO | None = None
        if self.poses_path is not None:
            self.poses_path.parent.mkdir(parents=True, exist_ok=True)
            self._poses = open(self.poses_path, "w")  # noqa: SIM115 (closed in summary_extra)

    # -- frames ----------------------------------------------------------------------

    def status(self) -> str:
        """The status line's part: the poses' sources and the live error so far."""
        warning = " — the model is for another object (see the warning)" if self.mismatch else ""
        made = ", ".join(f"{k} {v}" for k, v in self.sources.most_common())
        head = f"poses: {made or 'none yet'}, confident {self.confident}"
        if not self.position_errors_mm:
            return f"{head} (no marker: no live error){warning}"
        return (
            f"{head}, live error median {np.median(self.position_errors_mm):.0f} mm "
            f"{np.median(self.rotation_errors_deg):.1f} deg, collect more: {self.needs.count}"
            + warning
        )

    def info(self, object_id: str | None = None) -> ObjectInfo:
        """The estimator's :class:`ObjectInfo` of ``object_id`` (default: the current)."""
        oid = object_id or self.object_id
        got = self._info.get(oid)
        if got is None:
            got = self._info[oid] = self.estimator.object_info(oid)
        return got

    def model_frame(self) -> str:
        return self.info().frame

    def _calibration(self) -> ObjectCalibration | None:
        """The session's calibration, else the current object's (parsed once per object:
        this runs for every frame)."""
        if self.calibration is not None:
            return self.calibration
        oid = self.object_id
        if oid not in self._calibrations:
            info = self.info()
            data = info.object_calibration
            self._calibrations[oid] = (
                None if not data else ObjectCalibration.from_dict(data, source=info.source)
            )
        return self._calibrations[oid]

    def check_rig(self, rig_name: str) -> None:
        """Say once when the marker in view is not one of the model's rigs: the model is
        for another object (its poses are meaningless here, and the live error says so only
        as a large number)."""
        if self.mismatch is not None:
            return
        rigs = self.info().rigs
        if rigs and rig_name not in rigs:
            self.mismatch = (
                f"the model is for object {self.object_id!r} (marker rig(s) {', '.join(rigs)}), "
                f"but the marker in view is rig {rig_name!r}: another object?"
            )
            log.warning("localize: %s", self.mismatch)

    def to_mcs(self, pose: CameraPose) -> CameraPose | None:
        """A pose in the model's frame as an MCS pose (None if that needs an object
        calibration nobody gave)."""
        if self.model_frame() == "mcs":
            return pose
        cal = self._calibration()
        if cal is None:
            if not self._warned_frame:
                log.warning(
                    "model for %r predicts in the object frame and no object calibration "
                    "is known (card or collect.object_calibration): no live error, no box",
                    self.object_id,
                )
                self._warned_frame = True
            return None
        return cal.to_mcs(pose)

    def to_ball_frame(self, pose_mcs: CameraPose) -> CameraPose:
        cal = self.calibration or self._calibration()
        return cal.to_object(pose_mcs) if cal is not None else pose_mcs

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        self.frames += 1
        rp = tracking.rig_pose
        self.object_id = self.estimator.select_for_rig(rp.rig if rp is not None else None)
        t0 = time.perf_counter()
        try:
            est = self.estimator.estimate(frame, self.object_id)
        except Exception as exc:  # a plugin that raises is isolated: this frame has no pose
            self.estimator_errors += 1
            if self.estimator_errors == 1:
                log.error("localize: the estimator raised on frame %d (%s: %s); such frames "
                          "get no pose", frame.index, type(exc).__name__, exc)  # fmt: skip
            est = PoseEstimate.none()
        latency_ms = (time.perf_counter() - t0) * 1000.0
        self.latencies_ms.append(latency_ms)
        pred = est.pose
        if self.smoother is not None and pred is not None:
            pred = self.smoother.update(pred, frame.t_ns)
        self.sources[est.source] += 1
        self.confident += int(est.confident)
        self._record(frame, est, pred)
        result = FrameResult(tracking=tracking)
        m = result.metrics
        m["estimate_latency_ms"] = latency_ms
        m["pose_inliers"] = float(est.inliers)
        m["pose_confident"] = float(est.confident)
        m["pose_source"] = float(POSE_SOURCES.index(est.source))
        if rp is not None:
            self.check_rig(rp.rig)
        pred_mcs = None
        if pred is not None:
            for k, v in zip(("x", "y", "z"), pred.position * 1000.0):
                m[f"predicted_{k}_mm"] = float(v)
            for k, v in zip(("qw", "qx", "qy", "qz"), pred.quaternion):
                m[f"predicted_{k}"] = float(v)
            pred_mcs = self.to_mcs(pred)
        if pred_mcs is not None:
            pb = self.to_ball_frame(pred_mcs)
            m["predicted_distance_m"] = float(np.linalg.norm(pb.position - self.needs.balls.centre))
        result.overlay_complete = rp is not None and pred_mcs is not None
        if rp is not None and pred_mcs is not None:
            truth = rp.camera_pose()
            pos_mm = float(np.linalg.norm(truth.position - pred_mcs.position)) * 1000.0
            rot_deg = rotation_error_deg(truth.quaternion, pred_mcs.quaternion)
            m["live_position_error_mm"] = pos_mm
            m["live_rotation_error_deg"] = rot_deg
            self.position_errors_mm.append(pos_mm)
            self.rotation_errors_deg.append(rot_deg)
            tb = self.to_ball_frame(truth)
            shell, _vp, dist = self.needs.balls.locate(tb.position)
            m["distance_m"] = dist
            self.current_shell = (
                shell if shell is not None else self.needs.balls.nearest_shell(dist)
            )
            self.needs.observe(tb.position, pos_mm, rot_deg)
        return result

    def _record(self, frame: Frame, est: PoseEstimate, pose: CameraPose | None) -> None:
        """One line of ``poses.jsonl`` (the pose in mm in the model's frame, as the
        dataset's labels; see docs/models.md)."""
        if self._poses is None:
            return
        line = {
            "frame": frame.index,
            "image": frame.image_name,
            "t_ns": frame.t_ns,
            "pose": None if pose is None else [float(v) for v in pose.as_vector("mm")],
            "frame_kind": self.model_frame(),
            "object_id": self.object_id,
            "source": est.source,
            "inliers": int(est.inliers),
            "reprojection_error_px": None
            if not np.isfinite(est.reprojection_error_px)
            else round(float(est.reprojection_error_px), 3),
            "confident": bool(est.confident),
        }
        self._poses.write(json.dumps(line) + "\n")

    # -- the live view ---------------------------------------------------------------

    def _rig(self) -> Rig | None:
        if self.rig is not None:
            return self.rig
        info = self.info()
        if info.rig:
            self.rig = Rig.from_dict(info.rig, source=f"{info.source} rig")
        return self.rig

    def draw_overlay(self, frame: Frame, result: FrameResult) -> np.ndarray:
        """The live view: tracked box blue, estimated box green (confident) or orange
        (coarse), ball of "collect more here" marks, figures (a BGR copy)."""
        import cv2

        img = frame.image
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
        rig = self._rig()
        intr = frame.intrinsics
        rp = result.tracking.rig_pose
        if rig is not None and intr is not None and rig.elements:
            if rp is not None:
                elements = tuple(rp.elements)
                self.renderer.draw_boxes(img, rig, rp.R, rp.t, elements, intr, colour=BLUE)
            else:
                elements = (max(rig.elements, key=lambda e: e.size_m).name,)
            pred = self._pose_from_metrics(result)
            if pred is not None:
                R, t = pred.as_cam_marker()
                colour = GREEN if result.metrics.get("pose_confident") else ORANGE
                self.renderer.draw_boxes(img, rig, R, t, elements, intr, colour=colour)
        if self.current_shell is not None:
            R_cam_ball = np.asarray(rp.R) if rp is not None else np.eye(3)
            cal = self.calibration or self._calibration()
            if rp is not None and cal is not None:
                R_cam_ball = R_cam_ball @ cal.R_mcs_object
            self.renderer.draw_ball(
                img, self.needs.balls, self.current_shell, R_cam_ball, None, None
            )
        self.renderer.draw_status(img, self.status_text(result))
        return img

    def _pose_from_metrics(self, result: FrameResult) -> CameraPose | None:
        """The frame's predicted pose in the MCS (from its metrics: the overlay may be
        drawn after later frames were processed)."""
        m = result.metrics
        if "predicted_x_mm" not in m:
            return None
        keys = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
        v = np.array([m[f"predicted_{k}"] for k in keys])
        pose = CameraPose(position=v[:3] / 1000.0, quaternion=v[3:])
        return self.to_mcs(pose)

    def status_text(self, result: FrameResult) -> list[str]:
        m = result.metrics
        source = POSE_SOURCES[int(m.get("pose_source", POSE_SOURCES.index("none")))]
        sure = "confident" if m.get("pose_confident") else "not confident"
        inliers = f", {int(m['pose_inliers'])} inliers" if m.get("pose_inliers") else ""
        lines = [
            f"{self.object_id} ({self.model_frame()}) | pose: {source}, {sure}{inliers} | "
            f"{m.get('estimate_latency_ms', float('nan')):.1f} ms",
            "blue: marker (truth), green: confident pose, orange: coarse pose",
        ]
        if "live_position_error_mm" in m:
            s = _stats(self.position_errors_mm)
            r = _stats(self.rotation_errors_deg)
            lines.append(
                f"live error {m['live_position_error_mm']:.0f} mm {m['live_rotation_error_deg']:.1f} deg"
                f" | median {s['median']:.0f} mm {r['median']:.1f} deg over "
                f"{len(self.position_errors_mm)} frames"
            )
        else:
            lines.append("marker not in view: no live error")
        lines.append(f"collect more here (red on the ball): {self.needs.count} viewpoints")
        if self.mismatch:
            lines.append(f"WARNING: {self.mismatch}")
        return lines

    # -- end of session --------------------------------------------------------------

    def summary_extra(self) -> dict[str, Any]:
        """The session summary's ``localization`` entry; writes the "collect more here"
        file into the output folder (if any) and closes ``poses.jsonl``."""
        out: dict[str, Any] = {
            "frames": self.frames,
            "object_id": self.object_id,
            "sources": dict(self.sources),
            "confident": self.confident,
            "latency_ms": _stats(self.latencies_ms),
            "live_error": {
                "frames": len(self.position_errors_mm),
                "position_mm": _stats(self.position_errors_mm),
                "rotation_deg": _stats(self.rotation_errors_deg),
            },
            "collect_more_viewpoints": self.needs.count,
        }
        if self.mismatch:
            out["mismatch"] = self.mismatch
        if self.estimator_errors:
            out["estimator_errors"] = self.estimator_errors
        if self._poses is not None:
            self._poses.close()
            self._poses = None
            out["poses_file"] = str(self.poses_path)
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            path = self.needs.save(self.out_dir / self.settings.collect_more_file)
            out["collect_more_file"] = str(path)
        return {"localization": out}


def make_estimator(host: Any, ctx: Any, cfg: Any) -> tuple[PoseEstimator, str]:
    """The estimator ``[localize] estimator`` names and its name; for ``"auto"`` the first
    of ``auto_estimators`` that is installed and builds with its options (an estimator
    that cannot — no map for this object — is passed over, its reason logged)."""
    settings: LocalizeConfig = cfg.section("localize")
    if settings.estimator != "auto":
        name = settings.estimator
        return host.create("estimator", name, ctx, cfg.options("estimator", name)), name
    installed = host.available("estimator")
    passed: list[tuple[str, ConfigError]] = []
    for name in settings.auto_estimators:
        if name not in installed:
            continue
        try:
            est = host.create("estimator", name, ctx, cfg.options("estimator", name))
        except ConfigError as exc:
            passed.append((name, exc))
            continue
        why = "; ".join(f"not {n}: {e}" for n, e in passed)
        log.info("localize: estimator %s%s", name, f" ({why})" if why else "")
        return est, name
    if passed:
        raise passed[-1][1]
    raise ConfigError(
        f"localize.auto_estimators: none of {settings.auto_estimators} is installed; "
        f"installed estimators: {', '.join(sorted(installed)) or '(none)'}"
    )


def processor_factory(
    cfg: Any, estimator: PoseEstimator
) -> Callable[[SessionInfo], LocalizationProcessor]:
    """What ``watchpose localize`` hands the loop: the processor once the session knows its
    rig; balls and object calibration from ``[collect]``, settings from ``[localize]``."""
    coll: CollectConfig = cfg.section("collect")
    settings: LocalizeConfig = cfg.section("localize")

    def build(info: SessionInfo) -> LocalizationProcessor:
        cal = ObjectCalibration.load(coll.object_calibration) if coll.object_calibration else None
        centre = cal.ball_centre_object if cal is not None else coll.ball_centre_m
        balls = VirtualBalls(
            radii=coll.shells,
            lambdas=[settings.collect_more_lambda],
            reach=coll.reach,
            region=coll.region_spec(),
            n_targets=coll.n_targets,
            centre=tuple(centre),
            bounds=coll.shell_bounds,
            intervals=coll.shell_intervals_m or None,
        )
        return LocalizationProcessor(
            estimator,
            settings,
            balls,
            rig=info.rig,
            calibration=cal,
            out_dir=info.out_dir,
            inset_px=coll.overlay_inset_px,
        )

    return build
