"""The collection processor: per frame, the WatchPose gates decide whether a tracked
frame becomes a training sample (paper §3.2, issue 5).

The frame loop (:mod:`edge.host.loop`) calls, per frame, :meth:`CollectionProcessor.process`
(tracking excluded) and, only when some sink wants frames,
:meth:`CollectionProcessor.draw_overlay`. The processor fires no hooks; it returns a
:class:`edge.host.session_info.FrameResult` (``sample`` when kept, ``rejected`` reason,
navigation ``hint``, ``alerts``, ``metrics``) and the loop fires the hooks.

Settings are the ``[collect]`` config table (:class:`CollectConfig`). How images and
poses are written (format, pose unit) is the dataset sink's ``[sink.dataset]`` table.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from edge.collection.balls import RegionSpec, VirtualBalls, shell_key
from edge.collection.blur import BlurMeter
from edge.collection.clock_sync import ClockSync
from edge.collection.gates import REJECT_ADVICE, REJECT_REASONS, Candidate, GateLimits, Gates
from edge.collection.motion import MotionLimits, MotionMonitor
from edge.collection.navigation import navigation_hint
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.overlay import OverlayRenderer
from edge.errors import ConfigError
from edge.host.config import Config, register_section
from edge.host.control import Command, CommandRefused
from edge.host.session_info import FrameResult, SessionInfo
from edge.rig import Rig
from edge.types import Alert, Frame, Intrinsics, NavigationHint, RigPose, Sample, Tracking

log = logging.getLogger("watchpose.collect")

# An alert code is raised at most once per this many nanoseconds (no flooding).
ALERT_INTERVAL_NS = 1_000_000_000
# After this many frames in a row without a kept sample, the status line says why (the
# most common refusal among them) and what to do (REJECT_ADVICE).
STALL_FRAMES = 100


@register_section("collect")
@dataclass
class CollectConfig:
    """The ``[collect]`` table: virtual balls, λ, ρ and the other gates.

    Lengths in metres, λ and reach as chord distances on the unit ball (chord 0.2 ≈
    11.5°, 0.4 ≈ 23.1°), angles in degrees where named ``_deg``.

    * ``shells`` — ball radii (m); ``shell_bounds`` — ``"geometric"`` (split at geometric
      means: 0.5/1/2 → [0.35, 0.71, 1.41, 2.83]) or ``"midpoints"``;
      ``shell_intervals_m`` — explicit ``[[lo, hi], …]`` per shell (overrides bounds);
    * ``lambdas`` — λ per shell (one value: all shells); 0 keeps every frame;
    * ``reach`` — a target counts as covered within this chord of a kept viewpoint;
      ``n_targets`` — Fibonacci targets on the full sphere before the region cut;
      ``region`` — ``"upper"`` (hemisphere around ``region_axis``, default MCS +z),
      ``"full"`` or ``"cone"`` (``region_half_angle_deg`` around ``region_axis``);
    * ``object_id`` — the object the dataset is for (recorded in its manifest, the models'
      registry keys on it; empty: the calibration's or scene's name, see
      :mod:`edge.dataset.identity`);
    * ``ball_centre_m`` — the ball centre in the MCS when there is no object calibration;
      ``object_calibration`` — JSON from ``watchpose calibrate-object``: poses and balls
      are then in the object frame, centred on its ball centre;
    * ``rho`` — blur threshold; ``blur_width`` — working width (px) at which ρ applies to
      wider frames (narrower ones are measured at their own size, never upscaled; 0 =
      always native); ``blur_h_size`` — the metric's re-blur filter size;
    * ``object_view_box`` — the object gate: with an object calibration, the object's
      centre (the ball centre) must project inside this central share of the image's width
      and height (0 = off; no calibration: off);
      ``object_box_m`` — the object's box ``[[x0, y0, z0], [x1, y1, z1]]`` in the ball's
      frame (object frame once calibrated, else the MCS), metres, drawn in the AR view;
      empty = the box of the calibration's reference points (none without calibration);
    * ``max_reprojection_error_px``, ``min_reliability``, ``max_rotation_std_deg`` (the
      rig pose's predicted rotation uncertainty, degrees), ``max_position_std_pct`` (its
      predicted camera-position uncertainty, % of the distance), ``elements`` (allowed
      rig elements; empty = any);
    * ``max_angular_speed_rad_s``, ``max_accel_excess_mps2``, ``max_motion_blur_px``
      (predicted blur length at native resolution), ``default_exposure_s`` (when frames
      carry none), ``max_pose_gap_s`` (pose-based speed only across shorter gaps),
      ``max_resume_gap_s`` (a track that resumes within this of the last tracked pose
      must not imply a mean angular speed above the limit since it);
    * ``overlay_inset_px`` — side of the ball inset in the AR overlay;
    * ``goal_coverage`` — once the current shell's coverage reaches it (or nothing on it is
      left to cover), the hint sends the operator to the nearest shell still below it;
      ``hint_patience_s`` — a hinted target that brings no new coverage for this long
      (frame time) is given up as unreachable (a wall, the floor, an occluded marker) and
      the next one is offered; 0 never gives up.
    """

    shells: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    shell_bounds: Literal["geometric", "midpoints"] = "geometric"
    shell_intervals_m: list[list[float]] = field(default_factory=list)
    lambdas: list[float] = field(default_factory=lambda: [0.2])
    reach: float = 0.25
    n_targets: int = 2000
    region: Literal["upper", "full", "cone"] = "upper"
    region_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    region_half_angle_deg: float = 90.0
    ball_centre_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    object_id: str = ""
    object_calibration: str = ""
    rho: float = 0.5
    object_view_box: float = 0.6
    object_box_m: list[list[float]] = field(default_factory=list)
    blur_width: int = 1024
    blur_h_size: int = 11
    max_reprojection_error_px: float = 2.0
    min_reliability: float = 0.5
    max_rotation_std_deg: float = 2.0
    max_position_std_pct: float = 2.0
    elements: list[str] = field(default_factory=list)
    # the motion limits' defaults are MotionLimits' own (one definition)
    max_angular_speed_rad_s: float = MotionLimits.max_angular_speed_rad_s
    max_accel_excess_mps2: float = MotionLimits.max_accel_excess_mps2
    max_motion_blur_px: float = MotionLimits.max_motion_blur_px
    default_exposure_s: float = 0.01
    max_pose_gap_s: float = 0.25
    max_resume_gap_s: float = 0.5
    overlay_inset_px: int = 220
    goal_coverage: float = 0.8
    hint_patience_s: float = 5.0

    def validate(self) -> None:
        """Raise one :class:`ConfigError` naming the first bad key."""
        if not 0.0 < self.rho <= 1.0:
            raise ConfigError(f"collect.rho (--rho) is a blur value in (0, 1], got {self.rho}")
        if self.blur_width < 0 or 0 < self.blur_width < 16:
            raise ConfigError(
                f"collect.blur_width must be 0 (native) or ≥ 16 px, got {self.blur_width}"
            )
        if not 0.0 <= self.object_view_box <= 1.0:
            raise ConfigError(
                f"collect.object_view_box is a share of the image in [0, 1] (0 = off), "
                f"got {self.object_view_box}"
            )
        if self.object_box_m:
            box = np.asarray(self.object_box_m, dtype=np.float64)
            if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[1] <= box[0]):
                raise ConfigError(
                    "collect.object_box_m must be [[x0, y0, z0], [x1, y1, z1]] metres with "
                    f"x1 > x0, y1 > y0, z1 > z0, got {self.object_box_m}"
                )
        if self.blur_h_size < 1:
            raise ConfigError(f"collect.blur_h_size must be ≥ 1, got {self.blur_h_size}")
        if self.n_targets < 10:
            raise ConfigError(f"collect.n_targets must be ≥ 10, got {self.n_targets}")
        if len(self.ball_centre_m) != 3:
            raise ConfigError(
                f"collect.ball_centre_m must be [x, y, z] metres, got {self.ball_centre_m}"
            )
        for key in (
            "max_reprojection_error_px",
            "max_angular_speed_rad_s",
            "max_accel_excess_mps2",
            "max_motion_blur_px",
            "default_exposure_s",
            "max_pose_gap_s",
            "max_resume_gap_s",
            "max_rotation_std_deg",
            "max_position_std_pct",
        ):
            if not getattr(self, key) > 0:
                raise ConfigError(f"collect.{key} must be > 0, got {getattr(self, key)}")
        if not 0.0 <= self.min_reliability <= 1.0:
            raise ConfigError(
                f"collect.min_reliability must be in [0, 1], got {self.min_reliability}"
            )
        if self.hint_patience_s < 0:
            raise ConfigError(f"collect.hint_patience_s must be ≥ 0, got {self.hint_patience_s}")
        if not 0.0 < self.goal_coverage <= 1.0:
            raise ConfigError(f"collect.goal_coverage must be in (0, 1], got {self.goal_coverage}")
        if self.overlay_inset_px < 64:
            raise ConfigError(f"collect.overlay_inset_px must be ≥ 64, got {self.overlay_inset_px}")
        # shells, lambdas, reach, region: checked by building the balls once
        self.build_balls()

    @staticmethod
    def recorded(manifest: dict[str, Any]) -> dict[str, Any]:
        """The ``[collect]`` settings a dataset's manifest recorded (``gates``) as keyword
        arguments of this class; the calibration's path is left out (the manifest holds
        the calibration itself)."""
        names = {f.name for f in dataclasses.fields(CollectConfig)}
        recorded = manifest.get("gates") or {}
        return {k: v for k, v in recorded.items() if k in names and k != "object_calibration"}

    def region_spec(self) -> RegionSpec:
        x, y, z = self.region_axis
        return RegionSpec(self.region, (x, y, z), self.region_half_angle_deg)

    def build_balls(self, centre: Iterable[float] | None = None) -> VirtualBalls:
        return VirtualBalls(
            radii=self.shells,
            lambdas=self.lambdas,
            reach=self.reach,
            region=self.region_spec(),
            n_targets=self.n_targets,
            centre=tuple(centre) if centre is not None else tuple(self.ball_centre_m),
            bounds=self.shell_bounds,
            intervals=self.shell_intervals_m or None,
        )

    def motion_limits(self) -> MotionLimits:
        return MotionLimits(
            max_angular_speed_rad_s=self.max_angular_speed_rad_s,
            max_accel_excess_mps2=self.max_accel_excess_mps2,
            max_motion_blur_px=self.max_motion_blur_px,
        )

    def motion_monitor(self, intrinsics: Intrinsics | None) -> MotionMonitor:
        """The monitor a session's motion source feeds: these limits (its warnings agree
        with the motion gate), focal length (px) from the intrinsics until the frames'
        own, exposure (s) ``default_exposure_s`` until frames carry ``exposure_s``."""
        focal = float(intrinsics.fx) if intrinsics is not None else 1.0
        return MotionMonitor(
            focal, self.default_exposure_s, self.motion_limits(), clock_sync=ClockSync()
        )

    def limits(self) -> GateLimits:
        return GateLimits(
            max_reprojection_error_px=self.max_reprojection_error_px,
            min_reliability=self.min_reliability,
            max_rotation_std_deg=self.max_rotation_std_deg,
            max_position_std_pct=self.max_position_std_pct,
            elements=tuple(self.elements),
            motion=self.motion_limits(),
            default_exposure_s=self.default_exposure_s,
            max_pose_gap_s=self.max_pose_gap_s,
            max_resume_gap_s=self.max_resume_gap_s,
            rho=self.rho,
            object_view_box=self.object_view_box,
        )


def _label_sigmas(rp: RigPose) -> dict[str, float]:
    """The rig pose's predicted σ's as a kept sample records them (``Sample.motion``):
    ``label_position_std_pct`` (camera position, % of its distance) and
    ``label_rotation_std_deg`` (least determined axis, degrees); not computed: left out."""
    out = {}
    for key, v in (
        ("label_position_std_pct", rp.position_std_pct),
        ("label_rotation_std_deg", rp.rotation_std_deg),
    ):
        if math.isfinite(v):
            out[key] = float(v)
    return out


class CollectionProcessor:
    """Per-frame collection logic (tracking excluded): gates, balls, hint, overlay.

    ``config_section`` is the :class:`CollectConfig`; ``rig`` the marker rig (for the
    overlay's virtual box); ``intrinsics`` the camera's; ``motion_monitor`` the session's
    (:class:`edge.collection.motion.MotionMonitor`, fed by the loop from the motion source;
    anything with ``state_at(t_ns)`` for the gates); ``seed_samples`` the samples already in
    a dataset (``--resume``): their viewpoints re-seed the balls.

    Commands (:mod:`edge.host.control`) it carries out between frames: ``pause``,
    ``resume``, ``reset_shell``, ``skip_shell``, ``set_lambda``, ``set_rho``.
    """

    keeps_samples = True

    def __init__(
        self,
        config_section: CollectConfig,
        rig: Rig | None,
        intrinsics: Intrinsics | None,
        motion_monitor: MotionMonitor | None = None,
        seed_samples: Iterable[Sample] = (),
    ) -> None:
        self.config = config_section
        self.rig = rig
        self.intrinsics = intrinsics
        self.motion_monitor = motion_monitor
        self.paused = False
        self._motion_codes: frozenset[str] = frozenset()
        self.motion_alert_counts: collections.Counter[str] = collections.Counter()
        self.calibration: ObjectCalibration | None = None
        if config_section.object_calibration:
            self.calibration = ObjectCalibration.load(config_section.object_calibration)
        if self.calibration is not None:
            self.pose_frame = "object"
            centre = self.calibration.ball_centre_object
            centre_mcs: np.ndarray | None = np.asarray(
                self.calibration.ball_centre_mcs, dtype=np.float64
            )
            to_ball: Callable[..., Any] | None = self.calibration.to_object
        else:
            self.pose_frame = "mcs"
            centre = np.asarray(config_section.ball_centre_m, dtype=np.float64)
            centre_mcs = None  # the object is not known: no object gate
            to_ball = None
        self.balls = config_section.build_balls(centre)
        self.object_box = object_box(config_section, self.calibration)
        self.blur_meter = BlurMeter(config_section.blur_width, config_section.blur_h_size)
        self.gates = Gates(
            config_section.limits(),
            self.balls,
            self.blur_meter,
            to_ball,
            motion_monitor,
            object_centre_mcs=centre_mcs,
        )
        self.frames = 0
        self.kept = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        # the refusals since the last kept frame (the newest STALL_FRAMES)
        self._since_kept: collections.deque[str] = collections.deque(maxlen=STALL_FRAMES)
        self.seeded = 0
        self._last_alert: dict[str, int] = {}
        self._was_tracked = False
        self.current_shell: int | None = None
        self.last_candidate: Candidate | None = None
        self.last_hint_ball: NavigationHint | None = None  # hint in the ball frame
        self.renderer = OverlayRenderer(inset_px=config_section.overlay_inset_px)
        # targets given up as unreachable, per ball; the hinted target and since when
        self.hint_skipped = [np.zeros(len(b.targets), dtype=bool) for b in self.balls.balls]
        self._hint_key: tuple[int, int] | None = None
        self._hint_since_ns = 0
        self._hint_covered = 0
        # bumped whenever a ball's kept viewpoints change (keep, reset, λ, seed): views
        # re-read the balls' picture only then (view_state)
        self.balls_rev = 0
        self._picture: tuple[int, list[dict[str, Any]]] | None = None
        self.seed(seed_samples)

    # -- seeding (resume) --------------------------------------------------------------

    def seed(self, samples: Iterable[Sample]) -> int:
        """Put already-kept samples' viewpoints on their balls (no gate is applied: they
        were kept by an earlier session). Samples in another pose frame are refused."""
        n = 0
        for s in samples:
            if s.pose_frame != self.pose_frame:
                raise ConfigError(
                    f"--resume: the dataset's samples are in the {s.pose_frame!r} frame but "
                    f"this session collects in {self.pose_frame!r}; use the same "
                    "collect.object_calibration as the first session"
                )
            # a sample kept under other shell settings may lie outside the current shells
            n += self.balls.add_position(s.pose.position)
        self.seeded += n
        self.balls_rev += 1
        return n

    # -- per frame ---------------------------------------------------------------------

    def _alert(self, alerts: list[Alert], code: str, message: str, t_ns: int) -> None:
        last = self._last_alert.get(code)
        if last is not None and 0 <= t_ns - last < ALERT_INTERVAL_NS:
            return
        self._last_alert[code] = t_ns
        alerts.append(Alert(code=code, message=message, t_ns=t_ns))

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        """Gate one tracked frame; a kept frame's viewpoint is added to its ball."""
        self.frames += 1
        if frame.intrinsics is None:
            frame.intrinsics = self.intrinsics
        c = Candidate(frame=frame, tracking=tracking)
        reason = "paused" if self.paused else self.gates.run(c)
        self.last_candidate = c
        alerts: list[Alert] = []
        result = FrameResult(tracking=tracking, rejected=reason, alerts=alerts)
        if tracking.tracked:
            self._was_tracked = True
        elif self._was_tracked:
            self._was_tracked = False
            self._alert(
                alerts,
                "tracking_lost",
                "marker lost: bring the Nestmarker back into view",
                frame.t_ns,
            )
        if reason in ("motion_speed", "motion_accel", "motion_blur"):
            self._alert(
                alerts, "too_fast", f"moving too fast ({REJECT_REASONS[reason]})", frame.t_ns
            )
        if self.gates.imu_stale:
            self._alert(
                alerts, "imu_stale", "IMU data stale: speed estimated from poses", frame.t_ns
            )
        if c.viewpoint is not None:
            shell = c.shell if c.shell is not None else self.balls.nearest_shell(c.distance_m)
            self.current_shell = shell
            if c.shell is None:
                self._alert(
                    alerts,
                    "out_of_shell",
                    f"distance {c.distance_m:.2f} m is outside every shell; move towards "
                    f"{self.balls.balls[shell].radius_m:g} m",
                    frame.t_ns,
                )
        if reason is None:
            assert c.pose is not None and c.shell is not None and c.viewpoint is not None
            ball = self.balls.balls[c.shell]
            ball.add(c.viewpoint)
            self.balls_rev += 1
            rp = tracking.rig_pose
            assert rp is not None
            result.sample = Sample(
                frame_index=frame.index,
                t_ns=frame.t_ns,
                pose=c.pose,
                pose_frame=self.pose_frame,
                shell_m=ball.radius_m,
                viewpoint=c.viewpoint.copy(),
                tracker=rp.tracker,
                elements=tuple(rp.elements),
                reprojection_error=float(rp.reprojection_error),
                reliability=float(rp.reliability),
                blur=c.blur,
                # the label's predicted σ's ride in the sample's free-form number dict (the
                # journal stores it as it is; the dataset format has no field of its own
                # for them yet), keyed with their units like the motion figures
                motion={**c.motion, **_label_sigmas(rp)},
            )
            self.kept += 1
            self._since_kept.clear()
        else:
            self.rejected[reason] += 1
            self._since_kept.append(reason)
        self.last_hint_ball = None
        if c.viewpoint is not None and self.current_shell is not None:
            hint = self._navigation(c.viewpoint, frame.t_ns)
            self.last_hint_ball = hint
            result.hint = hint if hint is None else self._hint_to_mcs(hint)
        m = result.metrics
        if c.blur is not None:
            m["blur"] = c.blur
        if c.viewpoint is not None:
            m["distance_m"] = c.distance_m
        if c.nearest_chord is not None:
            m["nearest_viewpoint_chord"] = c.nearest_chord
        for k, v in c.motion.items():
            m[k] = v
        if self.current_shell is not None:
            m["coverage"] = self.balls.balls[self.current_shell].coverage
        self._motion_alerts(frame, result)
        return result

    def _motion_alerts(self, frame: Frame, result: FrameResult) -> None:
        """The motion monitor's warnings, added to ``result.alerts`` when the set of codes
        changes (a warning is raised once when it starts, not on every frame it lasts)."""
        mon = self.motion_monitor
        if not isinstance(mon, MotionMonitor):
            return
        pose = result.tracking.rig_pose
        if pose is not None:  # T_cam←MCS: the camera's orientation for the clock offset
            mon.observe_camera(frame.t_ns, np.asarray(pose.R).T)
        notes = mon.take_notes()  # the source's own alerts (lost, back, clock offset)
        result.alerts.extend(notes)
        for a in notes:
            self.motion_alert_counts[a.code] += 1
        state = mon.state_at(frame.t_ns, depth_m=result.metrics.get("distance_m"))
        alerts = mon.alerts(state=state)
        codes = frozenset(a.code for a in alerts)
        new = [a for a in alerts if a.code not in self._motion_codes]
        self._motion_codes = codes
        result.alerts.extend(new)
        for a in new:
            self.motion_alert_counts[a.code] += 1

    # -- commands (between frames, on the processing thread) ---------------------------

    def apply(self, command: Command) -> str:
        """Carry out one control command; raise :class:`CommandRefused` naming why not."""
        name = command.name
        if name == "pause":
            self.paused = True
            return "paused: frames are shown, none is kept"
        if name == "resume":
            self.paused = False
            return "resumed: keeping frames again"
        if name == "reset_shell":
            ball = self._ball(command.number("shell_m"))
            ball.reset()
            self.balls_rev += 1
            return f"shell {ball.radius_m:g} m reset: its kept viewpoints are forgotten"
        if name == "skip_shell":
            i = self._ball_index(command.number("shell_m"))
            ball = self.balls.balls[i]
            self.hint_skipped[i][:] = True
            self._hint_key = None
            return (
                f"shell {ball.radius_m:g} m skipped: the hint goes on to the nearest shell "
                "still below the goal"
            )
        if name == "set_lambda":
            value = command.number("value")
            assert value is not None
            shell = command.number("shell_m", required=False)
            balls = [self._ball(shell)] if shell is not None else self.balls.balls
            try:
                for b in balls:
                    b.set_lambda(value)
            except ConfigError as exc:
                raise CommandRefused(f"set_lambda: {exc}") from None
            finally:
                self.balls_rev += 1
            where = f"shell {balls[0].radius_m:g} m" if shell is not None else "every shell"
            return f"λ = {value:g} on {where}"
        if name == "set_rho":
            value = command.number("value")
            assert value is not None
            if not 0.0 < value <= 1.0:
                raise CommandRefused(f"set_rho: ρ is a blur value in (0, 1], got {value:g}")
            self.gates.limits = dataclasses.replace(self.gates.limits, rho=value)
            return f"ρ = {value:g}"
        raise CommandRefused(f"{name}: not a collection command")

    def _ball(self, shell_m: float | None) -> Any:
        return self.balls.balls[self._ball_index(shell_m)]

    def _ball_index(self, shell_m: float | None) -> int:
        for i, b in enumerate(self.balls.balls):
            if shell_m is not None and abs(b.radius_m - shell_m) < 1e-9:
                return i
        raise CommandRefused(
            f"no shell of {shell_m:g} m; shells: "
            + ", ".join(f"{b.radius_m:g}" for b in self.balls.balls)
        )

    def _navigation(self, viewpoint: np.ndarray, t_ns: int) -> NavigationHint | None:
        """The hint in the ball frame, giving up on a target that brought no new coverage
        for ``hint_patience_s``."""
        bi = self._hint_ball()
        ball = self.balls.balls[bi]
        for _ in range(2):
            hint = navigation_hint(ball, viewpoint, self.balls.centre, self.hint_skipped[bi])
            if hint is None:
                self._hint_key = None
                return None
            key = (bi, int(np.argmax(ball.targets @ hint.direction)))
            if key != self._hint_key or ball.n_covered > self._hint_covered:
                self._hint_key, self._hint_since_ns, self._hint_covered = key, t_ns, ball.n_covered
                return hint
            patience = self.config.hint_patience_s
            if patience <= 0 or (t_ns - self._hint_since_ns) < patience * 1e9:
                return hint
            self.hint_skipped[bi][key[1]] = True  # unreachable: offer the next target
            self._hint_key = None
        return hint

    def _hint_ball(self) -> int:
        """The ball the hint points into: the current one until it reaches the goal
        coverage (or has nothing left), then the nearest shell still below the goal."""
        balls = self.balls.balls
        cur = self.current_shell
        assert cur is not None
        goal = self.config.goal_coverage

        def open_(i: int) -> bool:
            b = balls[i]
            return b.coverage < goal and bool((~b.covered & ~self.hint_skipped[i]).any())

        if open_(cur):
            return cur
        others = [i for i in range(len(balls)) if open_(i)]
        if not others:
            return cur
        return min(others, key=lambda i: abs(balls[i].radius_m - balls[cur].radius_m))

    def _hint_to_mcs(self, hint: NavigationHint) -> NavigationHint:
        """The published hint is in MCS coordinates (the simulator's guided operator and
        any robot follow MCS); with an object calibration the ball frame is rotated."""
        cal = self.calibration
        if cal is None:
            return hint
        return NavigationHint(
            shell_m=hint.shell_m,
            direction=cal.R_mcs_object @ hint.direction,
            position_m=cal.R_mcs_object @ hint.position_m + cal.t_mcs_object,
            angle_rad=hint.angle_rad,
            coverage=hint.coverage,
        )

    # -- views -------------------------------------------------------------------------

    def draw_overlay(self, frame: Frame, result: FrameResult) -> np.ndarray:
        """The AR view of this frame (a BGR copy; the frame itself is not changed).

        Everything frame-specific is taken from ``result`` (pose, hint), so the overlay of
        an earlier frame can be drawn after later ones were processed; the balls are shown
        as they are now."""
        candidate = None
        shell = self.current_shell
        hint_ball = result.hint
        rp = result.tracking.rig_pose
        if rp is not None:
            pose = rp.camera_pose()
            if self.calibration is not None:
                pose = self.calibration.to_object(pose)
            located, viewpoint, dist = self.balls.locate(pose.position)
            shell = located if located is not None else self.balls.nearest_shell(dist)
            candidate = Candidate(frame=frame, tracking=result.tracking, pose=pose,
                                  shell=located, viewpoint=viewpoint, distance_m=dist)  # fmt: skip
        if hint_ball is not None and self.calibration is not None:
            cal = self.calibration
            hint_ball = NavigationHint(
                shell_m=hint_ball.shell_m,
                direction=cal.R_mcs_object.T @ hint_ball.direction,
                position_m=cal.R_mcs_object.T @ (hint_ball.position_m - cal.t_mcs_object),
                angle_rad=hint_ball.angle_rad,
                coverage=hint_ball.coverage,
            )
        result.state = self.view_state(
            shell,
            None if candidate is None else candidate.viewpoint,
            None if hint_ball is None else hint_ball.direction,
        )
        return self.renderer.draw(
            frame,
            result,
            rig=self.rig,
            balls=self.balls,
            shell=shell,
            candidate=candidate,
            calibration=self.calibration,
            hint=hint_ball,
            status=self.status_text(result),
            object_box=self.object_box,
            object_centre=self.balls.centre,
            object_view_box=self.config.object_view_box,
        )

    @staticmethod
    def _shell_state(b: Any) -> dict[str, Any]:
        return {"radius_m": b.radius_m, "lambda": b.lam, "coverage": b.coverage,
                "kept": b.n_kept, "covered_targets": b.n_covered, "targets": len(b.targets)}  # fmt: skip

    def view_state(
        self,
        shell: int | None,
        viewpoint: np.ndarray | None = None,
        hint_direction: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The session state a live view shows (:attr:`FrameResult.state`): counts,
        rejections by reason, paused, ρ, the current shell (m), per shell its radius (m),
        λ, coverage (0 … 1) and kept count, the current viewpoint and the hint target on
        the ball (unit vectors, ball frame), and ``balls``: per shell the coverage targets,
        which are covered and the kept viewpoints (read-only arrays, rebuilt only when
        :attr:`balls_rev` changes, so the state is cheap per frame and safe to read on
        another thread)."""
        balls = self.balls.balls
        if self._picture is None or self._picture[0] != self.balls_rev:
            picture = []
            for b in balls:
                covered = b.covered.copy()
                kept = b.kept().copy()
                covered.setflags(write=False)
                kept.setflags(write=False)
                picture.append({"radius_m": b.radius_m, "targets": b.targets,
                                "covered": covered, "kept": kept})  # fmt: skip
            self._picture = (self.balls_rev, picture)
        axis = np.asarray(self.balls.region.axis, dtype=np.float64)
        return {
            "mode": "collect",
            "frames": self.frames,
            "kept": self.kept,
            "rejected": dict(self.rejected),
            "paused": self.paused,
            "rho": float(self.gates.limits.rho),
            "shell_m": None if shell is None else balls[shell].radius_m,
            "shells": [self._shell_state(b) for b in balls],
            "viewpoint": None if viewpoint is None else [float(x) for x in viewpoint],
            "hint": None if hint_direction is None else [float(x) for x in hint_direction],
            "region_axis": [float(x) for x in axis / np.linalg.norm(axis)],
            "balls_rev": self.balls_rev,
            "balls": self._picture[1],
        }

    def status_text(self, result: FrameResult) -> list[str]:
        """The overlay's status lines: shell, coverage per shell, counts, main reason."""
        cur = self.current_shell
        shell = f"{self.balls.balls[cur].radius_m:g} m" if cur is not None else "-"
        cov = " ".join(f"{k} {v:.0%}" for k, v in self.coverage().items())
        lines = [f"shell {shell} | coverage {cov}"]
        share = self.object_view_share()
        if share is not None:
            lines[0] += f" | object in view {share:.0%}"
        main = self.rejected.most_common(1)
        reason = f" (mostly {main[0][0]})" if main else ""
        last = "KEPT" if result.sample is not None else (result.rejected or "")
        lines.append(f"kept {self.kept} rejected {sum(self.rejected.values())}{reason} | {last}")
        if result.alerts:
            lines.append(" ! " + "; ".join(a.message for a in result.alerts))
        return lines

    def coverage(self) -> dict[str, float]:
        """Coverage share (0 … 1) per shell, keyed like ``"1.0m"``."""
        return {shell_key(b.radius_m): b.coverage for b in self.balls.balls}

    def object_view_share(self) -> float | None:
        """Share of the frames that reached the object gate with the object's centre in the
        central box (None before any did, or with the gate off)."""
        n = self.gates.counters["object_view"]
        if n == 0 or self.config.object_view_box <= 0:
            return None
        return 1.0 - self.rejected["object_out_of_view"] / n

    def status(self) -> str:
        """The status line's part: coverage per shell, how often the object is in view
        (``coverage 0.5m:80% 1.0m:83% 2.0m:91%, object in view 96%``) and, after
        :data:`STALL_FRAMES` frames in a row without a kept sample, why and what to do."""
        text = "coverage " + " ".join(f"{k}:{v:.0%}" for k, v in self.coverage().items())
        share = self.object_view_share()
        if share is not None:
            text += f", object in view {share:.0%}"
        text += " (paused)" if self.paused else ""
        stall = self.stall_reason()
        return f"{text}; {stall}" if stall else text

    def stall_reason(self) -> str:
        """ "" while frames are being kept; after :data:`STALL_FRAMES` frames in a row
        without one, the most common refusal among them in words with its advice
        (:data:`REJECT_ADVICE`)."""
        recent = self._since_kept
        if len(recent) < STALL_FRAMES:
            return ""
        reason, n = collections.Counter(recent).most_common(1)[0]
        shells = ", ".join(f"{b.radius_m:g}" for b in self.balls.balls)
        advice = REJECT_ADVICE.get(reason, "").format(shells=shells)
        return (
            f"nothing kept in the last {len(recent)} frames: {n / len(recent):.0%} "
            f"{reason} ({REJECT_REASONS.get(reason, reason)})" + (f"; {advice}" if advice else "")
        )

    def summary_extra(self) -> dict[str, Any]:
        """What the session summary adds: coverage per shell and rejection shares."""
        total = max(1, self.frames)
        return {
            "coverage": {k: round(v, 4) for k, v in self.coverage().items()},
            "kept_per_shell": {shell_key(b.radius_m): b.n_kept for b in self.balls.balls},
            "seeded": self.seeded,
            "rejection_shares": {k: round(v / total, 4) for k, v in self.rejected.most_common()},
            "blur_evaluations": self.gates.counters["blur"],
            "object_view_evaluations": self.gates.counters["object_view"],
            "pose_frame": self.pose_frame,
            **({"motion_alerts": dict(self.motion_alert_counts)} if self.motion_monitor else {}),
        }

    def describe(self) -> dict[str, Any]:
        """Gate and ball settings (for a manifest)."""
        return {
            "gates": self.gates.describe(),
            "balls": self.balls.coverage(),
            "pose_frame": self.pose_frame,
        }


def object_box(cfg: CollectConfig, calibration: ObjectCalibration | None) -> np.ndarray | None:
    """The object's box (2×3: min and max corner, metres, ball frame) for the AR view:
    ``object_box_m``, else the bounding box of the calibration's reference points in the
    object frame (each side at least 0.1 m, centred where a side is shorter), else None."""
    if cfg.object_box_m:
        return np.asarray(cfg.object_box_m, dtype=np.float64).reshape(2, 3)
    if calibration is None or not calibration.points:
        return None
    pts = np.array(
        [
            calibration.R_mcs_object.T @ (np.asarray(p) - calibration.t_mcs_object)
            for p in calibration.points.values()
        ]
    )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.05)
    return np.stack([mid - half, mid + half])


def _seed_from_dataset(out_dir: Path | None) -> list[Sample]:
    if out_dir is None:
        return []
    from edge.dataset.format import MANIFEST_NAME, Dataset

    if not (Path(out_dir) / MANIFEST_NAME).exists():
        return []
    return Dataset.open(out_dir, check_images=True).samples()


def processor_factory(
    cfg: Config, resume: bool = False
) -> Callable[[SessionInfo], CollectionProcessor]:
    """What ``watchpose collect`` hands the loop: builds the processor once the session
    knows its rig, intrinsics and motion source (then with a motion monitor the loop
    feeds); with ``resume`` it re-seeds the balls from the dataset already in ``--out``."""
    section: CollectConfig = cfg.section("collect")

    def build(info: SessionInfo) -> CollectionProcessor:
        if info.intrinsics is None:
            raise ConfigError(
                f"camera '{info.camera}' gives no intrinsics: pass --intrinsics FILE (JSON "
                "or OpenCV YAML, see the README; `watchpose calibrate-camera` makes one)"
            )
        seeds = _seed_from_dataset(info.out_dir) if resume else []
        monitor = section.motion_monitor(info.intrinsics) if info.motion_source else None
        proc = CollectionProcessor(
            section,
            info.rig,
            info.intrinsics,
            motion_monitor=monitor,
            seed_samples=seeds,
        )
        if seeds:
            log.info("resume: re-seeded the balls with %d kept viewpoints", proc.seeded)
        return proc

    return build
