"""Simulated IMU: gyro integrates back to the true orientation, gravity at rest, noise model,
timestamps, and the ``sim-imu`` motion source through the plugin host."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import small_room

from edge import geometry
from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from plugins.sim import imu_plugin
from plugins.sim.imu import GRAVITY_MPS2, ImuNoise, SimImu
from plugins.sim.trajectory import make_trajectory

STILL = {
    "tremor_m": 0.0,
    "tremor_rad": 0.0,
    "aim_jitter_rad": 0.0,
    "roll_jitter_rad": 0.0,
    "swing_rate_hz": 0.0,
}


def quat_exp(rvec: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of the rotation vector ``rvec`` (exponential map)."""
    th = float(np.linalg.norm(rvec))
    if th < 1e-15:
        return np.array([1.0, *(0.5 * rvec)])
    return np.array([math.cos(th / 2), *(math.sin(th / 2) * rvec / th)])


def integrate_gyro(q0: np.ndarray, gyro: np.ndarray, dt: float) -> np.ndarray:
    """Body-rate integration q ← q ⊗ exp(ω̄ dt) with ω̄ the mean of consecutive samples."""
    q = q0.copy()
    for k in range(len(gyro) - 1):
        q = geometry.quat_multiply(q, quat_exp(0.5 * (gyro[k] + gyro[k + 1]) * dt))
        q /= np.linalg.norm(q)
    return q


@pytest.mark.parametrize(
    ("kind", "mount"),
    [("traditional", "identity"), ("guided", "identity"), ("traditional", "rotated")],
)
def test_gyro_only_integration_returns_true_orientation_after_10s(kind: str, mount: str) -> None:
    traj = make_trajectory(kind, small_room(), seed=2, swing_rate_hz=0.3)
    # a 10 s window that contains a fast swing, so the test covers the hard part
    t0 = max(0.0, traj.swing_times(60.0)[0][0] - 3.0)
    assert any(t0 < a < t0 + 9.0 for a, _ in traj.swing_times(t0 + 10.0))
    R_cam_imu = np.eye(3) if mount == "identity" else geometry.rodrigues([0.3, -1.1, 2.0])
    imu = SimImu(traj, rate_hz=200.0, noise=ImuNoise.none(), R_cam_imu=R_cam_imu)
    samples = list(imu.samples(t0, t0 + 10.001, frame="imu"))
    assert len(samples) == 2001
    gyro = np.array([s.gyro for s in samples])
    assert np.abs(gyro).max() > 2.0  # the swing is in there
    R_start = traj.pose(samples[0].t_ns * 1e-9)[0] @ R_cam_imu
    q = integrate_gyro(geometry.quat_from_matrix(R_start), gyro, 1 / 200)
    R_true = traj.pose(samples[-1].t_ns * 1e-9)[0] @ R_cam_imu
    err = geometry.rotation_error_deg(q, geometry.quat_from_matrix(R_true))
    print(f"gyro-only integration error after 10 s ({kind}/{mount}): {err:.4f}°")
    assert err < 0.5, f"{kind}/{mount}: gyro integration off by {err:.3f}° after 10 s"
    # and it is really the motion that is integrated: 10 s of turning is far from 0.5°
    assert geometry.rotation_error_deg_matrices(R_start, R_true) > 20.0


def test_accelerometer_at_rest_reads_gravity_along_world_up() -> None:
    traj = make_trajectory("random", small_room(), seed=1, n_views=5)
    imu = SimImu(traj, noise=ImuNoise.none())
    for s in imu.samples(0.0, 5.0):
        R = traj.pose(s.t_ns * 1e-9)[0]
        assert np.allclose(s.accel, R.T @ np.array([0.0, 0.0, GRAVITY_MPS2]), atol=1e-12)
        assert np.linalg.norm(s.accel) == pytest.approx(GRAVITY_MPS2)
        assert not s.gyro.any()
    # at rest during a pause of a continuous path (finite differences, not a special case)
    wps = [
        {"t": 0.0, "position": [1.2, 0.0, 1.0], "look_at": [0, 0, 0.45]},
        {"t": 2.0, "position": [0.0, 1.2, 1.0], "look_at": [0, 0, 0.45]},
        {"t": 4.0, "position": [0.0, 1.2, 1.0], "look_at": [0, 0, 0.45]},
    ]
    path = make_trajectory("scripted", small_room(), waypoints=wps, **STILL)
    gyro, accel = SimImu(path, noise=ImuNoise.none()).truth(3.0)
    R = path.pose(3.0)[0]
    assert np.allclose(accel, R.T @ [0, 0, GRAVITY_MPS2], atol=1e-6)
    assert np.allclose(gyro, 0.0, atol=1e-9)


def test_accelerometer_sees_the_motion_and_lever_arm() -> None:
    # straight minimum-jerk move, constant orientation: a(t) = Δp · s''(τ) / T²
    d = np.array([0.6, -0.4, 0.2])
    p0 = np.array([1.2, 0.3, 1.0])
    wps = [
        {"t": 0.0, "position": p0, "look_at": p0 + [-1, 0, 0]},
        {"t": 1.5, "position": p0 + d, "look_at": p0 + d + [-1, 0, 0]},
    ]
    path = make_trajectory("scripted", small_room(), waypoints=wps, **STILL)
    imu = SimImu(path, noise=ImuNoise.none())
    R = path.pose(0.0)[0]
    for t in (0.2, 0.5, 0.75, 1.1):
        tau = t / 1.5
        s2 = (60 * tau - 180 * tau**2 + 120 * tau**3) / 1.5**2
        gyro, accel = imu.truth(t)
        assert np.allclose(accel, R.T @ (d * s2 + [0, 0, GRAVITY_MPS2]), atol=1e-5)
        assert np.allclose(gyro, 0.0, atol=1e-9)
    # an IMU 5 cm off the optical centre on a turning camera feels the centripetal term
    spin = make_trajectory("guided", small_room(), seed=0, **STILL)
    arm = np.array([0.05, 0.0, 0.0])
    kin = spin.kinematics(4.0)
    kin_arm = spin.kinematics(4.0, arm)
    w = kin.omega_cam
    R = kin.R_world_cam
    expected = kin.accel + R @ np.cross(w, np.cross(w, arm))
    # (+ the angular-acceleration term, bounded by |α|·|r|; guided moves are smooth)
    assert np.linalg.norm(kin_arm.accel - expected) < 0.05 * 5 + 1e-3


def test_noise_bias_and_rate() -> None:
    traj = make_trajectory("random", small_room(), seed=3, n_views=20)
    noise = ImuNoise(
        gyro_bias=(0.01, -0.02, 0.005),
        accel_bias=(0.1, 0.0, -0.05),
        gyro_bias_walk=0.0,
        accel_bias_walk=0.0,
    )
    imu = SimImu(traj, rate_hz=400.0, noise=noise, seed=4)
    samples = list(imu.samples(0.0, 20.0))
    assert len(samples) == 8000
    t = np.array([s.t_ns for s in samples])
    assert np.all(np.diff(t) == 2_500_000) and t[0] == 0
    gyro = np.array([s.gyro for s in samples])
    sigma = noise.gyro_noise_density * math.sqrt(400.0)
    assert np.allclose(gyro.mean(axis=0), noise.gyro_bias, atol=4 * sigma / math.sqrt(8000))
    assert np.allclose(gyro.std(axis=0), sigma, rtol=0.05)
    truth = np.array([imu.truth(s.t_ns * 1e-9)[1] for s in samples[::50]])
    accel = np.array([s.accel for s in samples[::50]])
    assert np.allclose((accel - truth).mean(axis=0), noise.accel_bias, atol=0.01)
    # deterministic for a seed, different for another
    again = [s.gyro for s in SimImu(traj, rate_hz=400.0, noise=noise, seed=4).samples(0.0, 0.1)]
    other = [s.gyro for s in SimImu(traj, rate_hz=400.0, noise=noise, seed=5).samples(0.0, 0.1)]
    assert np.array_equal(np.array(again), gyro[:40]) and not np.allclose(other, gyro[:40])


def test_timestamps_are_on_the_frame_clock() -> None:
    traj = make_trajectory("traditional", small_room(), seed=0)
    imu = SimImu(traj, rate_hz=200.0)
    stamps = [s.t_ns for s in imu.samples(1.0, 1.1)]
    assert stamps == [1_000_000_000 + 5_000_000 * k for k in range(20)]
    with pytest.raises(ConfigError, match="rate_hz"):
        SimImu(traj, rate_hz=0.0)
    with pytest.raises(ConfigError, match="proper rotation"):
        SimImu(traj, R_cam_imu=np.diag([1.0, 1.0, -1.0]))


def test_sim_imu_motion_source_through_the_plugin_host(tmp_path) -> None:
    path = tmp_path / "walk.json"
    path.write_text(
        '{"waypoints": ['
        '{"t": 0, "position": [1.0, 0.0, 1.0], "look_at": [0, 0, 0.4]},'
        '{"t": 1.5, "position": [0.0, 1.0, 1.2], "look_at": [0, 0, 0.4]}]}'
    )
    host = PluginHost(entry_points=False)
    host.register(imu_plugin, name="sim-imu-under-test")
    assert "sim-imu" in host.available("motion_source")
    ctx = PluginContext(host=host)
    opts = {"trajectory": "scripted", "path": str(path), "scene": "", "rate_hz": 100}
    src = host.create("motion_source", "sim-imu", ctx, opts)
    src.open()
    got = []
    while (s := src.read(0.1)) is not None:
        got.append(s)
    src.close()
    assert len(got) == 150 and got[1].t_ns - got[0].t_ns == 10_000_000
    assert all(s.source == "sim-imu" for s in got)
    mean_norm = np.mean([np.linalg.norm(s.accel) for s in got])
    assert abs(mean_norm - GRAVITY_MPS2) < 1.5  # gravity plus a gentle walk
    with pytest.raises(ConfigError, match="unknown key 'motion_source.sim-imu.rate'"):
        host.create("motion_source", "sim-imu", ctx, {"rate": 100})
    with pytest.raises(ConfigError, match="expected a number"):
        host.create("motion_source", "sim-imu", ctx, {"rate_hz": "fast"})
    with pytest.raises(ConfigError, match="not one of"):
        host.create("motion_source", "sim-imu", ctx, {"trajectory": "spiral"})


def test_sim_imu_on_a_built_in_scene() -> None:
    from plugins.sim.scene import Scene, builtin_scenes

    name = sorted(builtin_scenes())[0]
    Scene.load(name)  # the render engineer's loader must accept its own scene
    src = imu_plugin.SimImuSource(None, scene=name, trajectory="random", rate_hz=50.0)
    src.open()
    first = [src.read() for _ in range(50)]
    assert all(s is not None for s in first)
    src.close()
    for s in first:
        assert abs(np.linalg.norm(s.accel) - GRAVITY_MPS2) < 0.5  # random views: at rest


def test_sim_imu_follows_the_camera_clock(tmp_path) -> None:
    path = tmp_path / "walk.json"
    path.write_text(
        '{"waypoints": ['
        '{"t": 0, "position": [1.0, 0.0, 1.0], "look_at": [0, 0, 0.4]},'
        '{"t": 2, "position": [0.0, 1.0, 1.2], "look_at": [0, 0, 0.4]}]}'
    )
    src = imu_plugin.SimImuSource(None, scene="", trajectory="scripted", path=str(path))
    frame_t: list[int | None] = [None]
    src.follow(lambda: frame_t[0], lead_s=0.05)
    src.open()
    assert src.read(0.01) is None  # no frame yet: nothing released
    frame_t[0] = 0
    got = []
    while (s := src.read(0.01)) is not None:
        got.append(s.t_ns)
    assert got == [k * 5_000_000 for k in range(11)]  # up to 50 ms ahead of the frame
    frame_t[0] = 500_000_000
    while (s := src.read(0.01)) is not None:
        got.append(s.t_ns)
    assert got[-1] == 550_000_000 and len(got) == 111  # nothing skipped, nothing early
