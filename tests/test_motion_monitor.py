"""Motion monitor against the simulator's trajectories: warnings, blur prediction, cost."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import small_room

from edge.collection.motion import MotionLimits, MotionMonitor
from edge.errors import ConfigError
from edge.types import ImuSample
from plugins.sim.imu import ImuNoise, SimImu
from plugins.sim.trajectory import make_trajectory

FOCAL_PX = 800.0
EXPOSURE_S = 0.01


def fed_monitor(traj, t_end: float, noise: ImuNoise | None = None, **kw) -> MotionMonitor:
    kw.setdefault("capacity", 16384)  # the whole run stays in the ring for these checks
    mon = MotionMonitor(FOCAL_PX, EXPOSURE_S, **kw)
    for s in SimImu(traj, rate_hz=200.0, noise=noise or ImuNoise(), seed=3).samples(0.0, t_end):
        mon.push(s)
    return mon


def test_still_camera_raises_no_warning() -> None:
    traj = make_trajectory("random", small_room(), seed=0, n_views=10)
    mon = fed_monitor(traj, 10.0)
    for t in traj.frame_times():
        st = mon.state_at(round(t * 1e9))
        assert not st.stale and st.blur_px < 0.3 and st.angular_speed_rad_s < 0.05
        assert st.accel_excess_mps2 < 0.3
        assert mon.alerts(state=st) == []
        assert mon.gate(round(t * 1e9))[0]


def test_fast_swings_raise_rotation_warnings_and_calm_walking_does_not() -> None:
    traj = make_trajectory("traditional", small_room(), seed=5, swing_rate_hz=0.25)
    t_end = 24.0
    mon = fed_monitor(traj, t_end)
    swings = traj.swing_times(t_end)
    assert len(swings) >= 4
    frames = np.arange(0.5, t_end - 0.1, 1 / 30)
    warned = {}
    for t in frames:
        # the session gives the monitor the tracked velocity and marker distance per frame
        kin = traj.kinematics(t)
        mon.set_velocity(round(t * 1e9), kin.R_world_cam.T @ kin.velocity)
        depth = float(np.linalg.norm(kin.position - small_room().target_world))
        st = mon.state_at(round(t * 1e9), depth_m=depth)
        warned[round(t, 4)] = [a.code for a in mon.alerts(state=st)]
    for a, b in swings:
        during = [c for t, c in warned.items() if a <= t <= b]
        assert any("too-fast-rotation" in c for c in during), f"swing at {a:.1f} s not warned"
    calm = [c for t, c in warned.items() if not any(a - 0.15 <= t <= b + 0.3 for a, b in swings)]
    false_alarms = sum(bool(c) for c in calm)
    assert false_alarms / len(calm) < 0.02, (
        f"{false_alarms} warnings out of {len(calm)} calm frames"
    )


def _true_blur_px(traj, t: float, depth: float) -> float:
    """Path length (px) of the image of the point ``depth`` in front of the camera at the
    middle of the exposure, while the camera moves during the exposure."""
    K = np.array([[FOCAL_PX, 0, 0], [0, FOCAL_PX, 0], [0, 0, 1.0]])
    R, p = traj.pose(t)
    X = p + R @ np.array([0.0, 0.0, depth])
    uv = []
    for tt in np.linspace(t - EXPOSURE_S / 2, t + EXPOSURE_S / 2, 21):
        Rt, pt = traj.pose(tt)
        x = K @ (Rt.T @ (X - pt))
        uv.append(x[:2] / x[2])
    uv = np.array(uv)
    return float(np.linalg.norm(np.diff(uv, axis=0), axis=1).sum())


def test_predicted_blur_matches_true_image_motion_within_20_percent() -> None:
    traj = make_trajectory("traditional", small_room(), seed=5, swing_rate_hz=0.25)
    mon = fed_monitor(traj, 18.0, noise=ImuNoise.none())
    errors: list[float] = []
    for a, b in traj.swing_times(18.0):
        for t in np.linspace(a + 0.03, b - 0.03, 9):
            depth = float(np.linalg.norm(traj.pose(t)[1] - small_room().target_world))
            kin = traj.kinematics(t)
            mon.set_velocity(round(t * 1e9), kin.R_world_cam.T @ kin.velocity)
            true = _true_blur_px(traj, t, depth)
            if true < 3.0:
                continue  # around the turn-back of a swing the streak is too short to judge
            pred = mon.state_at(round(t * 1e9), depth_m=depth).blur_px
            assert pred == pytest.approx(true, rel=0.2), f"t={t:.3f}: {pred:.1f} vs {true:.1f} px"
            errors.append(abs(pred - true) / true)
    print(
        f"blur prediction vs true image motion: n={len(errors)}, median "
        f"{100 * np.median(errors):.2f} %, max {100 * np.max(errors):.2f} %"
    )
    assert len(errors) >= 15


def test_fast_translation_raises_motion_warning() -> None:
    still = {
        "tremor_m": 0.0,
        "tremor_rad": 0.0,
        "aim_jitter_rad": 0.0,
        "roll_jitter_rad": 0.0,
        "swing_rate_hz": 0.0,
    }
    p0 = np.array([1.5, 0.0, 1.0])
    wps = [
        {"t": 0.0, "position": p0, "look_at": [0, 0, 0.45]},
        {"t": 1.0, "position": p0, "look_at": [0, 0, 0.45]},
        {"t": 1.5, "position": p0 + [0.0, 0.8, 0.0], "look_at": [0, 0.8, 0.45]},  # a jerk
        {"t": 3.0, "position": p0 + [0.0, 0.8, 0.0], "look_at": [0, 0.8, 0.45]},
    ]
    traj = make_trajectory("scripted", small_room(), waypoints=wps, **still)
    mon = fed_monitor(traj, 3.0, noise=ImuNoise())
    assert mon.alerts(500_000_000) == []
    codes = {a.code for t in np.arange(1.0, 1.5, 0.01) for a in mon.alerts(round(t * 1e9))}
    assert "too-fast-motion" in codes
    assert (
        max(mon.state_at(round(t * 1e9)).accel_excess_mps2 for t in np.arange(1.0, 1.5, 0.01)) > 4.0
    )
    assert mon.alerts(2_800_000_000) == []


def test_stale_imu_is_reported_not_rejected() -> None:
    mon = MotionMonitor(FOCAL_PX, EXPOSURE_S, MotionLimits(stale_after_s=0.1))
    assert [a.code for a in mon.alerts(0)] == ["imu-stale"]
    for k in range(20):
        mon.push(ImuSample(k * 5_000_000, np.zeros(3), np.array([0, -9.80665, 0])))
    assert mon.alerts(95_000_000 + 50_000_000) == []
    late = mon.alerts(95_000_000 + 200_000_000)
    assert [a.code for a in late] == ["imu-stale"] and "0.20 s" in late[0].message
    ok, reason, st = mon.gate(95_000_000 + 200_000_000)
    assert ok and reason is None and st.stale
    # before the oldest sample still in the ring: no data for that time
    assert mon.state_at(-1).stale
    mon.push(ImuSample(0, np.zeros(3), np.zeros(3)))  # out of order: ignored, counted
    assert mon.out_of_order == 1


def test_ring_buffer_wraps_and_lookups_stay_exact() -> None:
    mon = MotionMonitor(FOCAL_PX, 0.0, capacity=64, lowpass_hz=1e6)
    rng = np.random.default_rng(0)
    t = 0
    stamps, speeds = [], []
    for _ in range(1000):
        t += int(rng.integers(3_000_000, 7_000_000))  # jittery intervals
        w = rng.normal(size=3)
        mon.push(ImuSample(t, w, np.array([0, 0, 9.80665])))
        stamps.append(t)
        speeds.append(np.linalg.norm(w))
    assert len(mon) == 64
    for k in range(1000 - 64, 1000):
        st = mon.state_at(stamps[k] + 1)
        assert st.angular_speed_rad_s == pytest.approx(speeds[k], rel=1e-6)
    assert mon.state_at(stamps[1000 - 65]).stale  # fell out of the ring


def test_thread_safety_pushing_while_querying() -> None:
    mon = MotionMonitor(FOCAL_PX, EXPOSURE_S, capacity=256)
    stop = threading.Event()
    errors: list[BaseException] = []

    def pusher() -> None:
        try:
            for k in range(20000):
                mon.push(ImuSample(k * 5_000_000, np.array([0.5, 0.0, 0.0]), np.array([0, 0, 9.8])))
        except BaseException as exc:
            errors.append(exc)
        finally:
            stop.set()

    th = threading.Thread(target=pusher)
    th.start()
    n = 0
    while not stop.is_set():
        st = mon.state_at(n * 1_000_000)
        assert st.blur_px >= 0 and np.isfinite(st.blur_px)
        n += 1
    th.join()
    assert not errors and len(mon) == 256
    st = mon.state_at(19999 * 5_000_000)
    assert st.blur_rot_px == pytest.approx(0.5 * EXPOSURE_S * FOCAL_PX, rel=1e-6)


def _monitor(capacity: int) -> tuple[MotionMonitor, np.ndarray]:
    mon = MotionMonitor(FOCAL_PX, EXPOSURE_S, capacity=capacity)
    rng = np.random.default_rng(1)
    n = capacity * 2
    for k in range(n):
        mon.push(ImuSample(k * 5_000_000, rng.normal(size=3), np.array([0, 0, 9.8])))
    t_lo = (n - capacity) * 5_000_000
    return mon, rng.integers(t_lo, n * 5_000_000, size=2000)


def _per_call_us(mon: MotionMonitor, queries: np.ndarray) -> float:
    t0 = time.perf_counter()
    for q in queries:
        mon.state_at(int(q))
    return (time.perf_counter() - t0) / len(queries) * 1e6


def test_state_at_is_cheap_and_constant_time() -> None:
    """O(1): the cost does not grow with the ring size. Ratio of medians of alternating
    runs in the same test (no absolute time: the machine is shared)."""
    small, big = _monitor(64), _monitor(16384)
    runs = [(_per_call_us(*small), _per_call_us(*big)) for _ in range(5)]
    s = float(np.median([r[0] for r in runs]))
    b = float(np.median([r[1] for r in runs]))
    print(f"state_at per call: {s:.2f} µs (ring 64), {b:.2f} µs (ring 16384)")
    assert b / s < 3.0


def test_bad_configuration_is_one_clear_error() -> None:
    with pytest.raises(ConfigError, match="focal_px must be > 0"):
        MotionMonitor(0.0, 0.01)
    with pytest.raises(ConfigError, match="max_motion_blur_px must be > 0"):
        MotionLimits(max_motion_blur_px=0.0)
