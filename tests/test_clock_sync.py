"""The IMU–camera clock offset, estimated from rotation: on the simulator's handheld walk,
an IMU 40 ms ahead of the camera whose clock runs 100 ppm fast is recovered within 1 ms
and its drift tracked; the motion monitor then answers for frame times on the IMU clock."""

from __future__ import annotations

import numpy as np
from conftest import small_room

from edge import geometry
from edge.collection.clock_sync import ClockSync
from edge.collection.motion import MotionMonitor
from edge.types import ImuSample
from plugins.sim.trajectory import make_trajectory

OFFSET_S, DRIFT_PPM, DURATION_S = 0.040, 100.0, 26.0
IMU_HZ, CAM_EVERY = 200.0, 8  # camera at 25 fps


def imu_clock(t_s: float) -> int:
    return round((t_s + OFFSET_S) * (1 + DRIFT_PPM * 1e-6) * 1e9)


def walk():
    """Poses of the simulator's traditional walk at 200 Hz; the gyro from consecutive poses
    (body rate, camera frame) with MPU-class white noise and turn-on bias, stamped on the
    IMU's clock; the camera's orientation every 8th pose with tracker-like noise (0.05°)."""
    traj = make_trajectory("traditional", small_room(), seed=4, swing_rate_hz=0.3)
    rng = np.random.default_rng(0)
    times = np.arange(0.0, DURATION_S, 1.0 / IMU_HZ)
    poses = [traj.pose(t)[0] for t in times]
    bias = rng.normal(0.0, 0.0087, 3)
    imu = []
    for k in range(len(times) - 1):
        w = geometry.axis_angle(poses[k].T @ poses[k + 1]) * IMU_HZ
        w = w + bias + rng.normal(0.0, 1.75e-4 * np.sqrt(IMU_HZ), 3)
        t_mid = 0.5 * (times[k] + times[k + 1])
        imu.append(ImuSample(imu_clock(t_mid), w, np.array([0.0, -9.8, 0.0])))
    cams = [
        (round(times[k] * 1e9), poses[k] @ geometry.rodrigues(rng.normal(0, np.radians(0.05), 3)))
        for k in range(0, len(times), CAM_EVERY)
    ]
    return imu, cams


def test_offset_and_drift_recovered_within_a_millisecond() -> None:
    imu, cams = walk()
    sync = ClockSync()
    mon = MotionMonitor(800.0, 0.01, clock_sync=sync)
    i = 0
    errors = []
    for t_ns, R in cams:
        while i < len(imu) and imu[i].t_ns <= imu_clock(t_ns * 1e-9) + 50_000_000:
            mon.push(imu[i])  # the monitor feeds the estimator
            i += 1
        mon.observe_camera(t_ns, R)
        if sync.estimated:
            true = imu_clock(t_ns * 1e-9) - t_ns
            errors.append((t_ns * 1e-9, (sync.offset_ns(t_ns) - true) * 1e-6))
    err = np.array(errors)
    summary = sync.summary()
    print(
        f"\nfirst estimate after {err[0, 0]:.0f} s; |error| max {np.abs(err[:, 1]).max():.3f} ms, "
        f"median {np.median(np.abs(err[:, 1])):.3f} ms over {len(err)} frames; offset now "
        f"{summary['clock_offset_ms']:.3f} ms, drift {summary['clock_drift_ppm']:.0f} ppm, "
        f"{summary['clock_windows']:.0f} windows"
    )
    assert err[0, 0] < 12.0  # the first window (8 s of frames) is enough
    assert np.abs(err[:, 1]).max() < 1.0  # the 1 ms
    assert 40 < summary["clock_drift_ppm"] < 160
    # frame times map onto the IMU clock: a frame is not "stale" though the raw IMU time
    # is 40 ms ahead, and the state is the IMU's at the mapped time
    t_last = cams[-1][0]
    st = mon.state_at(t_last)
    assert not st.stale and st.t_ns == t_last and abs(st.age_s) < 0.01


def test_a_still_camera_gives_no_estimate() -> None:
    sync = ClockSync()
    for k in range(3000):
        sync.push_imu(ImuSample(k * 5_000_000, np.zeros(3), np.zeros(3)))
        if k % 8 == 0:
            sync.push_camera(k * 5_000_000, np.eye(3))
    assert not sync.estimated and sync.offset_ns(10**9) == 0
