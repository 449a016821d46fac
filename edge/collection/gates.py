"""The collection quality gates, cheapest first (paper §3.2 and issue 5).

A frame becomes a sample only if it passes, in this order:

1. **tracking** — the rig is tracked, its reprojection error ≤ max (pixels), its
   reliability ≥ min, its rotation's predicted standard deviation (``RigPose.
   rotation_std_deg``, degrees, the least determined axis) ≤ max, its camera position's
   predicted σ (``RigPose.position_std_pct``, % of the distance) ≤ max, and (if a list is
   given) one of the allowed elements produced it;
2. **shell** — the camera's distance from the ball centre lies in a shell's interval;
3. **object in view** — the object's centre (the ball centre, from the object calibration)
   projects, with the frame's pose, in front of the camera and inside the central
   ``object_view_box`` share of the image's width and height: a training image shows the
   object it is for (issue 10). Without an object calibration the object is not known and
   the gate passes every frame. One 3-vector transformed and projected (undistorted
   pinhole; OpenCV's distortion model only when the lens has one);
4. **λ** — its viewpoint is at least λ (chord) from every kept viewpoint on that ball;
5. **motion** — angular speed, acceleration excess and predicted motion-blur length
   (pixels at the native resolution) under their limits. With a motion monitor (IMU)
   attached and not stale, the speeds are the IMU's and the blur is the monitor's
   ``blur_px``: the net image motion of the object (at the marker distance ``d``) over the
   exposure, rotation and translation combined with their signs, after the pose-derived
   camera velocity (camera frame, m/s) has been handed to the monitor with
   ``set_velocity`` — an operator circling the object while keeping it centred smears the
   background, not the object. Without an IMU (or stale) it is the same net image motion
   (:func:`edge.geometry.centre_shift_px`) with the angular and linear velocity from
   consecutive tracked poses; with a monitor that has no blur figure, the bound
   ``(ω + v/d) · exposure · f`` (``f`` = fx). Without an IMU, the first pose of a track
   that resumes within ``max_resume_gap_s`` of the last one is refused when the mean
   angular speed between the two is above the limit (:class:`PoseMotion`: a flip);
6. **blur** — the Crete blur metric (at most the working width) ≤ ρ (the most expensive: last).

The order is by cost per evaluation (``python -m bench.bench_collect --only gates``,
docs/collection.md): the shell and object gates cost a few µs, the λ query tens of µs,
the motion gate more, the blur metric milliseconds.

Each gate returns ``None`` to pass or a reason string (the keys of
:data:`REJECT_REASONS`), so the hot path stops at the first refusal and never computes
the blur of a frame an earlier gate rejected.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, cast, runtime_checkable

import cv2
import numpy as np

from edge import geometry
from edge.collection.balls import VirtualBalls
from edge.collection.blur import BlurMeter
from edge.collection.motion import MotionLimits
from edge.types import CameraPose, Frame, Tracking

REJECT_REASONS = {
    "paused": "collection paused by the operator (the pause command)",
    "not_tracked": "no marker rig pose in the frame",
    "reprojection_error": "rig pose reprojection error above the maximum",
    "reliability": "rig pose reliability below the minimum",
    "rotation_uncertain": "rig pose rotation too poorly determined (a far marker seen head-on)",
    "position_uncertain": "rig pose camera position too poorly determined (a marker too far)",
    "element": "the pose came from an element not in collect.elements",
    "out_of_shell": "camera distance outside every distance shell",
    "object_out_of_view": "the object's centre outside the central box of the image",
    "lambda": "viewpoint closer than lambda to a kept viewpoint on its ball",
    "motion_speed": "angular speed above the maximum",
    "motion_accel": "acceleration (minus gravity) above the maximum",
    "motion_blur": "predicted motion-blur length above the maximum",
    "blur": "Crete blur metric above rho",
}

# What the operator can do about each refusal (the status line says it when nothing has
# been kept for a while); "{shells}" is filled in with the shell distances.
REJECT_ADVICE = {
    "paused": "send the resume command to keep frames again",
    "not_tracked": "bring the Nestmarker into view (and check --tracker / --rig match it)",
    "reprojection_error": "hold the camera steadier, or check --intrinsics",
    "reliability": "come closer to the marker or face it more squarely",
    "rotation_uncertain": "come closer, or view the marker at an angle or with a second one",
    "position_uncertain": "come closer to the marker (or use a larger one)",
    "element": "the element in view is not in collect.elements",
    "out_of_shell": "move to one of the shell distances ({shells} m from the object)",
    "object_out_of_view": "aim the camera at the object (its centre in the middle of the view)",
    "lambda": "move to a part of the ball not covered yet (follow the hint arrow)",
    "motion_speed": "turn the camera more slowly",
    "motion_accel": "move the camera more smoothly",
    "motion_blur": "move more slowly (or give more light for a shorter exposure)",
    "blur": "hold still and focus (or raise --rho)",
}


class MotionStateLike(Protocol):
    """What ``MotionMonitor.state_at`` returns (``edge.collection.motion``): angular speed
    (rad/s), predicted blur (px), acceleration beyond gravity (m/s²), stale flag."""

    @property
    def angular_speed_rad_s(self) -> float: ...
    @property
    def blur_px(self) -> float: ...
    @property
    def accel_excess_mps2(self) -> float: ...
    @property
    def stale(self) -> bool: ...


class MotionMonitorLike(Protocol):
    """What the gates ask of a motion monitor (``edge.collection.motion.MotionMonitor``):
    the state at a frame time, with the marker depth (m) for the translational blur.
    A monitor that is also :class:`TakesVelocity` gets the poses' velocity."""

    def state_at(self, t_ns: int, depth_m: float | None = None) -> MotionStateLike: ...


@runtime_checkable
class TakesVelocity(Protocol):
    """A motion monitor that takes the camera's velocity from the tracked poses
    (``set_velocity(t_ns, v_cam_mps)``, camera frame, m/s), as the IMU alone has none."""

    def set_velocity(self, t_ns: int, velocity_cam_mps: np.ndarray) -> None: ...


@dataclass
class Candidate:
    """A frame on its way through the gates; each gate fills what later ones need.

    ``pose`` is in the ball's frame (MCS, or object frame once calibrated), metres.
    """

    frame: Frame
    tracking: Tracking
    pose: CameraPose | None = None
    shell: int | None = None
    viewpoint: np.ndarray | None = None
    distance_m: float = float("nan")
    nearest_chord: float | None = None
    object_px: np.ndarray | None = None  # the object's centre in the image (px), if in front
    blur: float | None = None
    motion: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class GateLimits:
    """Thresholds of the gates (units in the names); ``motion`` is the one definition of
    "too fast" (:class:`edge.collection.motion.MotionLimits`) the motion monitor shares."""

    max_reprojection_error_px: float = 2.0
    min_reliability: float = 0.5
    max_rotation_std_deg: float = 2.0
    max_position_std_pct: float = 2.0
    elements: tuple[str, ...] = ()
    motion: MotionLimits = field(default_factory=MotionLimits)
    default_exposure_s: float = 0.01
    max_pose_gap_s: float = 0.25
    max_resume_gap_s: float = 0.5
    rho: float = 0.5
    object_view_box: float = 0.6  # share of the image's width and height; 0 = gate off


def project_point(x_cam: np.ndarray, intrinsics: Any) -> np.ndarray | None:
    """Pixel of a camera-frame point (m) with K and distortion, or None behind the camera.
    Without lens distortion a plain pinhole in Python floats (~1 µs); with it
    ``cv2.projectPoints``."""
    x, y, z = (float(v) for v in x_cam)
    if z <= 1e-6:
        return None
    dist = intrinsics.dist
    if dist is not None and dist.any():
        px, _ = cv2.projectPoints(
            np.array([[[x, y, z]]]), np.zeros(3), np.zeros(3), intrinsics.K, dist
        )
        return px.reshape(2)
    K = intrinsics.K
    return np.array([K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]])


def in_central_box(px: np.ndarray | None, size: tuple[int, int], share: float) -> bool:
    """Whether pixel ``px`` lies in the central ``share`` of an image of ``size`` (w, h)
    (pixel centres at integers: the image spans −0.5 … w − 0.5)."""
    if px is None:
        return False
    w, h = size
    u, v = px.tolist()
    return cast(
        "bool",
        abs(u - 0.5 * (w - 1)) <= 0.5 * share * w and abs(v - 0.5 * (h - 1)) <= 0.5 * share * h,
    )


class PoseMotion:
    """Angular and linear speed from consecutive tracked poses (no IMU, or IMU stale).

    ``update`` is called on every tracked frame (also those later rejected) so the
    estimate follows the camera; a gap longer than ``max_gap_s`` resets it.

    A pose that starts a track (the first after a loss or a longer gap) has no speed. If
    the last tracked pose is at most ``max_resume_gap_s`` old, the rotation between the two
    over the gap gives ``resume_angular_speed_rad_s`` (rad/s): the *mean* angular speed
    over the gap, a lower bound of the peak, so above the limit the frame is either too
    fast or, far more often, a pose on the wrong flip branch — at a track's start the
    tracker has no previous rotation to hold the branch with (issue 16: a 2 m frame right
    after a short loss, labelled 3.06 m / 97° from the truth).
    """

    def __init__(self, max_gap_s: float = 0.25, max_resume_gap_s: float = 0.5) -> None:
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.max_resume_gap_ns = int(max_resume_gap_s * 1e9)
        self._prev: tuple[int, np.ndarray, np.ndarray] | None = None
        self._last: tuple[int, np.ndarray] | None = None  # survives a loss
        # camera velocity (m/s) and angular velocity (rad/s), both in the camera frame at the
        # latest pose, or None
        self.velocity_cam_mps: np.ndarray | None = None
        self.angular_velocity_cam_rad_s: np.ndarray | None = None
        self.resume_angular_speed_rad_s: float | None = None

    @property
    def angular_speed_rad_s(self) -> float | None:
        w = self.angular_velocity_cam_rad_s
        return None if w is None else float(np.linalg.norm(w))

    @property
    def linear_speed_m_s(self) -> float | None:
        v = self.velocity_cam_mps
        return None if v is None else float(np.linalg.norm(v))

    def update(self, t_ns: int, R_world_cam: np.ndarray, position: np.ndarray) -> None:
        """A tracked pose: ``R_world_cam`` (3×3) and camera ``position`` (m) in the ball's
        frame at ``t_ns``. The velocity is the finite difference to the previous pose."""
        prev, last = self._prev, self._last
        self._prev = (t_ns, R_world_cam, position)
        self._last = (t_ns, R_world_cam)
        self.resume_angular_speed_rad_s = None
        if prev is None or not 0 < t_ns - prev[0] <= self.max_gap_ns:
            self.velocity_cam_mps = self.angular_velocity_cam_rad_s = None
            if last is not None and 0 < t_ns - last[0] <= self.max_resume_gap_ns:
                angle = float(np.linalg.norm(geometry.axis_angle(last[1].T @ R_world_cam)))
                self.resume_angular_speed_rad_s = angle / ((t_ns - last[0]) * 1e-9)
            return
        dt = (t_ns - prev[0]) * 1e-9
        # R(t + dt) = R(t) · exp([ω]× dt) for ω in the camera frame
        self.angular_velocity_cam_rad_s = geometry.axis_angle(prev[1].T @ R_world_cam) / dt
        v_world = (np.asarray(position, np.float64) - prev[2]) / dt
        self.velocity_cam_mps = np.asarray(R_world_cam, np.float64).T @ v_world

    def lost(self) -> None:
        """Tracking was lost: the next pose starts a new estimate (and is checked against
        the last pose, see the class docstring)."""
        self._prev = None
        self.velocity_cam_mps = self.angular_velocity_cam_rad_s = None


class Gates:
    """The ordered gate chain. :meth:`run` returns ``None`` (keep) or the reason.

    ``counters`` counts how often each gate was evaluated (``"blur"`` = blur metric
    computations), which the tests use to show that the expensive gates are skipped.
    """

    ORDER = ("tracking", "shell", "object_view", "lambda", "motion", "blur")

    def __init__(
        self,
        limits: GateLimits,
        balls: VirtualBalls,
        blur_meter: BlurMeter,
        to_ball_frame: Any = None,
        motion_monitor: MotionMonitorLike | None = None,
        *,
        object_centre_mcs: np.ndarray | None = None,
    ) -> None:
        """``object_centre_mcs``: the object's centre in the MCS (m) for the object gate, as
        the object calibration gives it; None = the object is not known, the gate is off."""
        self.limits = limits
        self.balls = balls
        self.object_centre_mcs = (
            None if object_centre_mcs is None else np.asarray(object_centre_mcs, np.float64)
        )
        self.blur_meter = blur_meter
        self.to_ball_frame = to_ball_frame  # CameraPose(MCS) -> CameraPose(ball frame)
        self.motion_monitor = motion_monitor
        self._set_velocity = (
            motion_monitor.set_velocity if isinstance(motion_monitor, TakesVelocity) else None
        )
        self.pose_motion = PoseMotion(limits.max_pose_gap_s, limits.max_resume_gap_s)
        self.counters = dict.fromkeys(self.ORDER, 0)
        # the chain, in ORDER: gate NAME is the method NAME_gate (a missing one fails here)
        self._chain: tuple[tuple[str, Callable[[Candidate], str | None]], ...] = tuple(
            (name, getattr(self, f"{name}_gate")) for name in self.ORDER
        )
        self._pinhole_of: Any = None
        self._pinhole: tuple[float, float, float, float, bool] = (1.0, 1.0, 0.0, 0.0, False)
        self.imu_stale = False

    # -- individual gates --------------------------------------------------------------

    def tracking_gate(self, c: Candidate) -> str | None:
        rp = c.tracking.rig_pose
        if rp is None:
            return "not_tracked"
        lim = self.limits
        if not rp.reprojection_error <= lim.max_reprojection_error_px:
            return "reprojection_error"
        if not rp.reliability >= lim.min_reliability:
            return "reliability"
        if rp.rotation_std_deg > lim.max_rotation_std_deg:  # nan (not computed) passes
            return "rotation_uncertain"
        if rp.position_std_pct > lim.max_position_std_pct:  # nan (not computed) passes
            return "position_uncertain"
        if lim.elements and not any(e in lim.elements for e in rp.elements):
            return "element"
        return None

    def shell_gate(self, c: Candidate) -> str | None:
        rp = c.tracking.rig_pose
        assert rp is not None
        pose = rp.camera_pose()
        if self.to_ball_frame is not None:
            pose = self.to_ball_frame(pose)
        c.pose = pose
        shell, viewpoint, dist = self.balls.locate(pose.position)
        c.shell, c.viewpoint, c.distance_m = shell, viewpoint, dist
        return "out_of_shell" if shell is None else None

    def object_view_gate(self, c: Candidate) -> str | None:
        share = self.limits.object_view_box
        centre = self.object_centre_mcs
        intr = c.frame.intrinsics
        if share <= 0 or centre is None or intr is None:
            return None
        rp = c.tracking.rig_pose
        assert rp is not None
        if self._pinhole_of is not intr:  # per camera: K as floats, whether it distorts
            K = intr.K
            has_dist = intr.dist is not None and bool(np.any(intr.dist))
            self._pinhole = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                             has_dist)  # fmt: skip
            self._pinhole_of = intr
        fx, fy, cx, cy, has_dist = self._pinhole
        x, y, z = (rp.R @ centre + rp.t).tolist()
        if z <= 1e-6:
            c.object_px = None
        elif has_dist:
            c.object_px = project_point(np.array([x, y, z]), intr)
        else:
            c.object_px = np.array([fx * x / z + cx, fy * y / z + cy])
        return None if in_central_box(c.object_px, intr.size, share) else "object_out_of_view"

    def lambda_gate(self, c: Candidate) -> str | None:
        assert c.shell is not None and c.viewpoint is not None
        near = self.balls.balls[c.shell].nearest(c.viewpoint)
        if near is not None:
            c.nearest_chord = near[1]
            return "lambda"
        return None

    def motion_gate(self, c: Candidate) -> str | None:
        lim = self.limits
        mlim = lim.motion
        frame = c.frame
        omega: float | None = None
        source = "pose"
        state = None
        v_cam = self.pose_motion.velocity_cam_mps
        if self.motion_monitor is not None:
            if self._set_velocity is not None and v_cam is not None:
                # the monitor combines it with the IMU rotation, signs and all
                self._set_velocity(frame.t_ns, v_cam)
            depth = c.distance_m if math.isfinite(c.distance_m) else None
            state = self.motion_monitor.state_at(frame.t_ns, depth_m=depth)
            self.imu_stale = bool(state.stale)
            if not state.stale:
                source = "imu"
                extra = getattr(state, "as_dict", None)
                if extra is not None:
                    c.motion.update({k: float(v) for k, v in extra().items()})
        c.motion["imu"] = 1.0 if source == "imu" else 0.0
        if state is not None and not state.stale:
            omega = float(state.angular_speed_rad_s)
            c.motion["angular_speed_rad_s"] = omega
            accel = float(state.accel_excess_mps2)
            c.motion["accel_excess_mps2"] = accel
            if omega > mlim.max_angular_speed_rad_s:
                return "motion_speed"
            if accel > mlim.max_accel_excess_mps2:
                return "motion_accel"
        elif self.pose_motion.angular_speed_rad_s is not None:
            omega = self.pose_motion.angular_speed_rad_s
            c.motion["angular_speed_rad_s"] = omega
            if omega > mlim.max_angular_speed_rad_s:
                return "motion_speed"
        elif (resumed := self.pose_motion.resume_angular_speed_rad_s) is not None:
            c.motion["resume_angular_speed_rad_s"] = resumed
            if resumed > mlim.max_angular_speed_rad_s:
                return "motion_speed"
        if omega is None:
            return None  # first tracked frame without an IMU: the blur gate still checks
        v = self.pose_motion.linear_speed_m_s
        if v is not None:
            c.motion["linear_speed_m_s"] = v
        if source == "imu" and state is not None and math.isfinite(float(state.blur_px)):
            # the monitor's net image motion of the object (rotation and translation with
            # their signs); adding our own unsigned (ω + v/d) term on top of it would reject
            # every frame of an operator circling the object with it centred
            blur_px = float(state.blur_px)
        else:
            exposure = frame.exposure_s if frame.exposure_s else lim.default_exposure_s
            f = frame.intrinsics.fx if frame.intrinsics is not None else 0.0
            w_cam = self.pose_motion.angular_velocity_cam_rad_s
            if source == "pose" and w_cam is not None and v_cam is not None and c.distance_m > 0:
                # the same net image motion of the object as the IMU monitor's, from poses
                blur_px = geometry.centre_shift_px(
                    w_cam[0] * exposure,
                    w_cam[1] * exposure,
                    v_cam[0] * exposure,
                    v_cam[1] * exposure,
                    c.distance_m,
                    f,
                )
            else:  # an IMU without a blur figure: bound the rotation and translation apart
                rate = omega
                if v is not None and c.distance_m > 0:
                    rate += v / c.distance_m
                blur_px = rate * exposure * f
        c.motion["motion_blur_px"] = blur_px
        return "motion_blur" if blur_px > mlim.max_motion_blur_px else None

    def blur_gate(self, c: Candidate) -> str | None:
        c.blur = self.blur_meter.measure(c.frame.gray)
        return "blur" if c.blur > self.limits.rho else None

    # -- the chain -----------------------------------------------------------------------

    def run(self, c: Candidate) -> str | None:
        """Run the gates in :attr:`ORDER`; the first refusal's reason, or None when kept.

        The pose-based motion estimate sees every pose the shell gate located (kept or
        not) and forgets the last one when tracking is lost."""
        for name, gate in self._chain:
            self.counters[name] += 1
            reason = gate(c)
            if name == "shell":
                assert c.pose is not None
                self.pose_motion.update(c.frame.t_ns, c.pose.rotation_world_cam(), c.pose.position)
            if reason is not None:
                if reason == "not_tracked":
                    self.pose_motion.lost()
                return reason
        return None

    def describe(self) -> dict[str, Any]:
        """Gate settings as a dataset manifest records them."""
        lim = self.limits
        return {
            "order": list(self.ORDER),
            "max_reprojection_error_px": lim.max_reprojection_error_px,
            "min_reliability": lim.min_reliability,
            "max_rotation_std_deg": lim.max_rotation_std_deg,
            "max_position_std_pct": lim.max_position_std_pct,
            "elements": list(lim.elements),
            "max_angular_speed_rad_s": lim.motion.max_angular_speed_rad_s,
            "max_accel_excess_mps2": lim.motion.max_accel_excess_mps2,
            "max_motion_blur_px": lim.motion.max_motion_blur_px,
            "default_exposure_s": lim.default_exposure_s,
            "rho": lim.rho,
            "object_view_box": lim.object_view_box,
            "object_centre_mcs": (
                None if self.object_centre_mcs is None else self.object_centre_mcs.tolist()
            ),
            "blur": self.blur_meter.describe(),
            "motion_monitor": self.motion_monitor is not None,
        }
