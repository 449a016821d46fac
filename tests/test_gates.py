"""The quality gates: each reason, the order cheap → expensive, motion from IMU or poses."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.collection.balls import VirtualBalls
from edge.collection.blur import BlurMeter
from edge.collection.gates import REJECT_REASONS, Candidate, GateLimits, Gates
from edge.collection.motion import MotionLimits
from edge.types import Frame, Intrinsics, RigPose, Tracking

INTR = Intrinsics.from_fov(640, 360, 70.0)
_rng = np.random.default_rng(0)
SHARP = cv2.GaussianBlur(_rng.integers(0, 256, (360, 640), dtype=np.uint8), (0, 0), 0.8)
BLURRY = cv2.GaussianBlur(SHARP, (0, 0), 6.0)


def tracking_at(
    eye,
    reprojection_error: float = 0.3,
    reliability: float = 0.95,
    elements=("big",),
    roll_rad: float = 0.0,
) -> Tracking:
    """A rig pose for a camera at ``eye`` (MCS, metres) looking at the MCS origin, rolled
    by ``roll_rad`` about its optical axis."""
    R_wc = geometry.look_at(np.asarray(eye, float), np.zeros(3), up=(0.0, 1.0, 0.0))
    R_wc = R_wc @ geometry.rodrigues(np.array([0.0, 0.0, roll_rad]))
    R = R_wc.T
    t = -R @ np.asarray(eye, float)
    rp = RigPose("nest", R, t, reprojection_error, reliability, tuple(elements), "test")
    return Tracking(observations=[], rig_pose=rp)


def frame(image=SHARP, t_ns: int = 0, index: int = 0, exposure_s: float | None = 0.005) -> Frame:
    return Frame(image, t_ns, INTR, "test", index, exposure_s=exposure_s)


MOTION_KEYS = {"max_angular_speed_rad_s", "max_accel_excess_mps2", "max_motion_blur_px"}


def make_gates(monitor=None, object_centre=None, **limits) -> Gates:
    balls = VirtualBalls(lambdas=(0.2,), n_targets=500)
    motion = MotionLimits(**{k: limits.pop(k) for k in MOTION_KEYS & set(limits)})
    lim = GateLimits(motion=motion, **limits)
    return Gates(lim, balls, BlurMeter(working_width=0), None, monitor,
                 object_centre_mcs=object_centre)  # fmt: skip


@dataclass
class State:
    angular_speed_rad_s: float
    blur_px: float
    accel_excess_mps2: float
    stale: bool


class ScriptedMonitor:
    """A motion monitor that reports a fixed state (stands in for the IMU's)."""

    def __init__(self, state: State) -> None:
        self.state = state
        self.asked: list[int] = []

    def state_at(self, t_ns: int, depth_m: float | None = None) -> State:
        self.asked.append(t_ns)
        return self.state


def run(g: Gates, fr: Frame, tr: Tracking) -> tuple[str | None, Candidate]:
    c = Candidate(frame=fr, tracking=tr)
    return g.run(c), c


def documented_reasons() -> set[str]:
    """The reasons in the "reason(s)" column of docs/collection.md's gate table."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "collection.md").read_text()
    table = doc.split("## The gates (cheapest first)", 1)[1].split("\n\n")[2]
    rows = [line.split("|") for line in table.splitlines()[2:]]
    return {name for row in rows for name in re.findall(r"`([a-z_]+)`", row[3])}


def test_every_reason_is_documented() -> None:
    """Every reason a gate can give is in the docs' gate table, and the table names no
    reason the code does not have."""
    assert documented_reasons() == set(REJECT_REASONS)


def test_tracking_gate_reasons_and_no_blur_work() -> None:
    g = make_gates(max_reprojection_error_px=1.0, min_reliability=0.6, elements=("small",))
    assert run(g, frame(), Tracking())[0] == "not_tracked"
    assert run(g, frame(), tracking_at((0, 0, 1), reprojection_error=1.5))[0] == (
        "reprojection_error"
    )
    assert run(g, frame(), tracking_at((0, 0, 1), reliability=0.4))[0] == "reliability"
    vague = tracking_at((0, 0, 1), elements=("small",))
    vague.rig_pose.rotation_std_deg = 2.5  # above the default 2°
    assert run(g, frame(), vague)[0] == "rotation_uncertain"
    assert run(g, frame(), tracking_at((0, 0, 1), elements=("big",)))[0] == "element"
    nan = tracking_at((0, 0, 1), reprojection_error=float("nan"))
    assert run(g, frame(), nan)[0] == "reprojection_error"
    # none of these frames reached the later gates: the blur metric never ran
    assert g.counters["shell"] == 0 and g.counters["blur"] == 0
    assert run(g, frame(), tracking_at((0, 0, 1), elements=("small", "big")))[0] is None


def test_shell_and_lambda_before_blur() -> None:
    g = make_gates()
    reason, c = run(g, frame(BLURRY), tracking_at((0, 0, 3.5)))
    assert reason == "out_of_shell" and c.distance_m == pytest.approx(3.5)
    assert g.counters["blur"] == 0
    reason, c = run(g, frame(SHARP, t_ns=0), tracking_at((0, 0.05, 1.0)))
    assert reason is None and c.blur is not None and c.blur <= 0.5
    g.balls.add(c.shell, c.viewpoint)
    blur_runs = g.counters["blur"]
    # a blurry frame right next to a kept viewpoint is refused by λ, before blur is measured
    reason, c = run(g, frame(BLURRY, t_ns=10**9), tracking_at((0.0, 0.1, 1.0)))
    assert reason == "lambda" and c.nearest_chord is not None and c.nearest_chord < 0.2
    assert g.counters["blur"] == blur_runs and c.blur is None


def test_blur_gate_rejects_blurry_frames() -> None:
    g = make_gates()
    reason, c = run(g, frame(BLURRY), tracking_at((0, 0.3, 1.0)))
    assert reason == "blur" and c.blur is not None and c.blur > 0.5
    assert g.counters["blur"] == 1


def test_motion_from_poses_without_imu() -> None:
    g = make_gates(max_angular_speed_rad_s=1.0)
    eye = np.array([0.0, 0.3, 1.0])
    # 0.2 rad of roll between frames 50 ms apart: 4 rad/s, too fast
    assert run(g, frame(t_ns=0), tracking_at(eye))[0] is None  # first pose: no estimate
    reason, c = run(g, frame(t_ns=50_000_000), tracking_at(eye, roll_rad=0.2))
    assert reason == "motion_speed"
    assert c.motion["angular_speed_rad_s"] == pytest.approx(4.0, rel=1e-6)
    assert g.counters["blur"] == 1  # only the first frame was measured
    # the same step over 2 s is slow; a roll about the optical axis does not move the
    # object at the image centre
    g2 = make_gates(max_angular_speed_rad_s=1.0, max_pose_gap_s=5.0)
    run(g2, frame(t_ns=0), tracking_at(eye))
    reason, c = run(g2, frame(t_ns=2 * 10**9), tracking_at(eye, roll_rad=0.2))
    assert reason is None
    assert c.motion["motion_blur_px"] == pytest.approx(0.0, abs=1e-9)
    assert c.motion["imu"] == 0.0


def test_pose_motion_blur_is_the_net_image_motion_of_the_object() -> None:
    """Without an IMU the predicted blur is the object's image motion over the exposure
    (5 ms) from the pose-derived ω and v, signs included: a pan smears it by ω·e·f, a
    centred orbit (rotation and translation cancelling) hardly at all."""
    d = 1.0
    eye = np.array([0.0, 0.0, d])
    g = make_gates(max_pose_gap_s=5.0)
    run(g, frame(t_ns=0), tracking_at(eye))
    # pan: 0.2 rad about the camera's y axis in 1 s, the camera not moving
    R0 = geometry.look_at(eye, np.zeros(3), up=(0.0, 1.0, 0.0))
    R1 = R0 @ geometry.rodrigues(np.array([0.0, 0.2, 0.0]))
    rp = RigPose("nest", R1.T, -R1.T @ eye, 0.3, 0.95, ("big",), "test")
    reason, c = run(g, frame(t_ns=10**9), Tracking(observations=[], rig_pose=rp))
    assert c.motion["motion_blur_px"] == pytest.approx(0.2 * 0.005 * INTR.fx, rel=1e-6)
    # orbit: 0.5 rad/s about the vertical axis through the object, looking at it
    g = make_gates(max_pose_gap_s=5.0)
    step = 0.05  # rad in 0.1 s
    orbit = geometry.rodrigues(np.array([0.0, step, 0.0])) @ eye
    run(g, frame(t_ns=0), tracking_at(eye))
    reason, c = run(g, frame(t_ns=10**8), tracking_at(orbit))
    unsigned = (0.5 + 0.5 * d / d) * 0.005 * INTR.fx  # (ω + v/d)·e·f
    assert reason is None
    assert c.motion["motion_blur_px"] < 0.05 * unsigned
    # moving sideways adds v / d to the image-plane rate
    g3 = make_gates(max_pose_gap_s=5.0)
    run(g3, frame(t_ns=0), tracking_at(eye))
    moved = eye + np.array([0.1, 0.0, 0.0])
    reason, c = run(g3, frame(t_ns=10**9), tracking_at(moved))
    assert c.motion["linear_speed_m_s"] == pytest.approx(0.1)


def test_predicted_motion_blur_from_exposure_and_focal_length() -> None:
    # ω = 0.5 rad/s passes the speed limit; with 20 ms exposure and f ≈ 457 px the blur is
    # 0.5 · 0.02 · 457 ≈ 4.6 px > 3 px
    mon = ScriptedMonitor(State(0.5, float("nan"), 0.0, False))
    g = make_gates(monitor=mon)
    reason, c = run(g, frame(exposure_s=0.02), tracking_at((0, 0.3, 1.0)))
    assert reason == "motion_blur"
    assert c.motion["motion_blur_px"] == pytest.approx(0.5 * 0.02 * INTR.fx)
    assert mon.asked == [0] and g.counters["blur"] == 0
    # a shorter exposure passes
    reason, _ = run(make_gates(monitor=mon), frame(exposure_s=0.005), tracking_at((0, 0.3, 1.0)))
    assert reason is None


def test_imu_speed_and_acceleration_limits() -> None:
    fast = ScriptedMonitor(State(3.0, 0.0, 0.0, False))
    assert run(make_gates(monitor=fast), frame(), tracking_at((0, 0.3, 1)))[0] == "motion_speed"
    jerk = ScriptedMonitor(State(0.1, 0.0, 9.0, False))
    assert run(make_gates(monitor=jerk), frame(), tracking_at((0, 0.3, 1)))[0] == "motion_accel"
    blur = ScriptedMonitor(State(0.1, 8.0, 0.0, False))
    assert run(make_gates(monitor=blur), frame(), tracking_at((0, 0.3, 1)))[0] == "motion_blur"


def test_stale_imu_falls_back_to_poses() -> None:
    stale = ScriptedMonitor(State(9.0, 99.0, 99.0, True))  # stale: its numbers are ignored
    g = make_gates(monitor=stale)
    reason, c = run(g, frame(), tracking_at((0, 0.3, 1.0)))
    assert reason is None and g.imu_stale
    assert c.motion["imu"] == 0.0


def test_lost_tracking_resets_pose_motion() -> None:
    """A loss resets the speed estimate; the pose that resumes the track is checked
    against the last one before the loss: a turn faster on average than the limit over
    a short gap (≤ max_resume_gap_s) is refused (a flip at the track's start), a slow one
    or one after a longer gap is kept without a speed."""
    eye1 = np.array([0.0, 0.3, 1.0])
    g = make_gates(max_angular_speed_rad_s=1.0)
    run(g, frame(t_ns=0), tracking_at(eye1))
    run(g, frame(t_ns=30_000_000), Tracking())
    # the same place, rolled by 0.3 rad in 60 ms: 5 rad/s on average
    reason, c = run(g, frame(t_ns=60_000_000), tracking_at(eye1, roll_rad=0.3))
    assert reason == "motion_speed" and "angular_speed_rad_s" not in c.motion
    assert c.motion["resume_angular_speed_rad_s"] == pytest.approx(0.3 / 0.06, rel=1e-6)
    for t_ns, kept_speed in ((400_000_000, 0.3 / 0.4), (600_000_000, None)):
        g = make_gates(max_angular_speed_rad_s=1.0)
        run(g, frame(t_ns=0), tracking_at(eye1))
        run(g, frame(t_ns=30_000_000), Tracking())
        reason, c = run(g, frame(t_ns=t_ns), tracking_at(eye1, roll_rad=0.3))
        assert reason is None and "angular_speed_rad_s" not in c.motion
        assert c.motion.get("resume_angular_speed_rad_s") == (
            None if kept_speed is None else pytest.approx(kept_speed, rel=1e-6)
        )


def test_describe_records_where_rho_applies() -> None:
    d = make_gates().describe()
    assert d["order"] == ["tracking", "shell", "object_view", "lambda", "motion", "blur"]
    assert d["rho"] == 0.5 and d["blur"]["working_width_px"] == "native"


def test_object_gate_keeps_the_object_in_the_central_box_before_lambda_and_blur() -> None:
    """Issue 10: the object's centre (from the object calibration, here the MCS origin) must
    project into the central object_view_box of the image; checked right after the shell gate, so a
    frame that shows no object costs neither the λ query nor the blur metric."""
    origin = np.zeros(3)
    assert make_gates(object_view_box=0.6).object_centre_mcs is None  # not known: off
    g = make_gates(object_view_box=0.6, object_centre=origin)
    eye = np.array([0.0, 0.3, 1.0])
    assert run(g, frame(), tracking_at(eye))[0] is None  # looking at it: kept
    # turned by 25° about the camera's y axis: the centre lands tan 25°·fx = 213 px off
    # the middle of a 640 px image, outside the central 60 % (±192 px), inside 80 % (±256)
    tr = tracking_at(eye + [0.0, 0.01, 0.0])
    rp = tr.rig_pose
    turn = geometry.rodrigues(np.array([0.0, math.radians(25.0), 0.0]))
    away = Tracking(rig_pose=RigPose("nest", turn @ rp.R, turn @ rp.t, 0.3, 0.95, ("big",), "t"))
    before = dict(g.counters)
    reason, c = run(g, frame(BLURRY, t_ns=10**9), away)
    assert reason == "object_out_of_view"
    u = c.object_px[0] - (640 - 1) / 2
    assert abs(u) == pytest.approx(INTR.fx * math.tan(math.radians(25.0)), rel=1e-6)
    assert g.counters["lambda"] == before["lambda"] and g.counters["blur"] == before["blur"]
    wide = make_gates(object_view_box=0.8, object_centre=origin)
    assert run(wide, frame(SHARP), away)[0] is None
    off = make_gates(object_view_box=0.0, object_centre=origin)
    assert run(off, frame(SHARP), away)[0] is None
    unknown = make_gates(object_view_box=0.6)
    assert run(unknown, frame(SHARP), away)[0] is None
    # behind the camera: out of view
    back = Tracking(rig_pose=RigPose("nest", rp.R, rp.t * np.array([1, 1, -1]), 0.3, 0.95,
                                     ("big",), "t"))  # fmt: skip
    g2 = make_gates(object_centre=origin)
    c2 = Candidate(frame=frame(), tracking=back)
    assert g2.object_view_gate(c2) == "object_out_of_view" and c2.object_px is None
    assert "object_out_of_view" in REJECT_REASONS


def test_object_gate_projects_through_the_lens_distortion() -> None:
    dist = Intrinsics(K=INTR.K, dist=np.array([-0.25, 0.08, 0.001, 0.0, 0.0]), size=INTR.size)
    g = Gates(GateLimits(), VirtualBalls(n_targets=100), BlurMeter(0),
              object_centre_mcs=np.array([0.12, -0.05, 0.02]))  # fmt: skip
    tr = tracking_at((0.0, 0.3, 0.8))
    c = Candidate(frame=Frame(SHARP, 0, dist, "test", 0), tracking=tr)
    g.object_view_gate(c)
    rvec, _ = cv2.Rodrigues(tr.rig_pose.R)
    want, _ = cv2.projectPoints(np.array([[0.12, -0.05, 0.02]]), rvec, tr.rig_pose.t, dist.K,
                                dist.dist)  # fmt: skip
    np.testing.assert_allclose(c.object_px, want.reshape(2), atol=1e-9)
