"""Simulated IMU rigidly attached to the simulated camera (issue 3).

Model
-----
* **Extrinsic.** The IMU's axes are ``R_cam_imu`` (3×3, columns = IMU axes in camera
  axes) and its origin is ``p_cam_imu`` (metres, camera frame). Default: identity and zero,
  i.e. IMU axes = camera axes (x right, y down, z forward) at the optical centre.
* **Gyroscope** (rad/s, IMU axes): the true angular velocity of the body,
  ``ω_imu = R_cam_imuᵀ ω_cam``, plus a constant turn-on bias, a bias random walk and white
  noise.
* **Accelerometer** (m/s², IMU axes): the specific force at the IMU's origin,
  ``f = R_imu←world (a_world − g_world)`` with ``g_world = (0, 0, −9.80665)``; a camera at
  rest reads +9.80665 m/s² along world up expressed in the IMU axes. Plus bias, bias random
  walk and white noise.
* **Noise.** White noise per sample has standard deviation ``density · √rate`` (the usual
  continuous-time noise density in unit/√Hz); turn-on biases are drawn per axis from
  N(0, σ²) with the seed unless given explicitly.
* **Time.** Sample ``k`` is taken at ``t = k / rate_hz`` seconds of the trajectory clock and
  stamped ``t_ns = t_ns_of(t)``: the frames of the simulated camera use the same clock.
* True motion comes from :meth:`Trajectory.kinematics` (central differences of the exact
  pose on a 0.2 ms / 1 ms step, see :mod:`plugins.sim.trajectory`).

:class:`edge.types.ImuSample` is defined in the camera frame, so :meth:`SimImu.samples`
rotates the readings back with ``R_cam_imu`` by default (``frame="imu"`` gives the raw
sensor axes, which is what a device protocol such as the WT901's carries).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from edge import ConfigError, ImuSample
from plugins.sim.trajectory import Trajectory, t_ns_of

GRAVITY_MPS2 = 9.80665
G_WORLD = np.array([0.0, 0.0, -GRAVITY_MPS2])


@dataclass(frozen=True)
class ImuNoise:
    """Sensor errors. Densities in unit/√Hz, biases in the sensor's unit, walks in
    unit/√s. Defaults are of the MEMS class of the WT901's MPU-9250 (gyro ≈ 0.01 °/s/√Hz,
    accel ≈ 300 µg/√Hz). ``ImuNoise.none()`` is a perfect sensor."""

    gyro_noise_density: float = 1.75e-4  # rad/s/√Hz
    accel_noise_density: float = 2.9e-3  # m/s²/√Hz
    gyro_bias_sigma: float = 0.0087  # rad/s (0.5 °/s) turn-on bias per axis
    accel_bias_sigma: float = 0.05  # m/s² turn-on bias per axis
    gyro_bias_walk: float = 1e-5  # rad/s/√s
    accel_bias_walk: float = 1e-4  # m/s²/√s
    gyro_bias: tuple[float, float, float] | None = None  # explicit bias (rad/s), overrides σ
    accel_bias: tuple[float, float, float] | None = None  # explicit bias (m/s²)

    def __post_init__(self) -> None:
        for name in (
            "gyro_noise_density",
            "accel_noise_density",
            "gyro_bias_sigma",
            "accel_bias_sigma",
            "gyro_bias_walk",
            "accel_bias_walk",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"IMU noise: {name} must be ≥ 0, got {getattr(self, name)}")

    @classmethod
    def none(cls) -> ImuNoise:
        """No noise, no bias."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class SimImu:
    """Gyroscope + accelerometer readings along a :class:`Trajectory` (see module doc)."""

    def __init__(
        self,
        trajectory: Trajectory,
        rate_hz: float = 200.0,
        noise: ImuNoise | None = None,
        seed: int = 0,
        R_cam_imu: np.ndarray | None = None,
        p_cam_imu: np.ndarray | None = None,
        source: str = "sim-imu",
    ) -> None:
        if not rate_hz > 0:
            raise ConfigError(f"IMU rate_hz must be > 0, got {rate_hz}")
        self.trajectory = trajectory
        self.rate_hz = float(rate_hz)
        self.noise = noise if noise is not None else ImuNoise()
        self.seed = int(seed)
        self.R_cam_imu = (
            np.eye(3) if R_cam_imu is None else np.asarray(R_cam_imu, float).reshape(3, 3)
        )
        if not np.allclose(self.R_cam_imu @ self.R_cam_imu.T, np.eye(3), atol=1e-6) or (
            np.linalg.det(self.R_cam_imu) < 0
        ):
            raise ConfigError("IMU extrinsic R_cam_imu must be a proper rotation matrix")
        self.p_cam_imu = None if p_cam_imu is None else np.asarray(p_cam_imu, float).reshape(3)
        self.source = source
        rng = np.random.default_rng([self.seed, 5])
        n = self.noise
        self.gyro_bias0 = (
            np.asarray(n.gyro_bias, float)
            if n.gyro_bias is not None
            else rng.normal(0.0, n.gyro_bias_sigma, 3)
        )
        self.accel_bias0 = (
            np.asarray(n.accel_bias, float)
            if n.accel_bias is not None
            else rng.normal(0.0, n.accel_bias_sigma, 3)
        )

    # -- truth --------------------------------------------------------------------------

    def truth(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free ``(gyro rad/s, specific force m/s²)`` in IMU axes at ``t_s``."""
        kin = self.trajectory.kinematics(t_s, self.p_cam_imu)
        R_world_imu = kin.R_world_cam @ self.R_cam_imu
        gyro = self.R_cam_imu.T @ kin.omega_cam
        accel = R_world_imu.T @ (kin.accel - G_WORLD)
        return gyro, accel

    # -- the stream ---------------------------------------------------------------------

    def sample_times(self, start_s: float = 0.0, end_s: float | None = None) -> np.ndarray:
        """Sample times ``k / rate`` (s) in ``[start_s, end_s)`` (end defaults to the
        trajectory's duration, which must then be finite)."""
        end = self.trajectory.duration_s if end_s is None else end_s
        if not math.isfinite(end):
            raise ConfigError("an open-ended trajectory needs an end time for the IMU stream")
        k0 = math.ceil(start_s * self.rate_hz - 1e-9)
        k1 = math.ceil(end * self.rate_hz - 1e-9)
        return np.arange(k0, k1, dtype=np.float64) / self.rate_hz

    def samples(
        self, start_s: float = 0.0, end_s: float | None = None, frame: str = "camera"
    ) -> Iterator[ImuSample]:
        """Noisy samples at ``k / rate_hz`` from ``start_s`` to ``end_s`` (open-ended if
        ``end_s`` is ``math.inf``). ``frame`` = ``"camera"`` (ImuSample convention) or
        ``"imu"`` (raw sensor axes). Deterministic for a given seed and start."""
        if frame not in ("camera", "imu"):
            raise ConfigError(f"IMU frame must be 'camera' or 'imu', got {frame!r}")
        n = self.noise
        rng = np.random.default_rng([self.seed, 6, round(start_s * self.rate_hz)])
        dt = 1.0 / self.rate_hz
        sg = n.gyro_noise_density * math.sqrt(self.rate_hz)
        sa = n.accel_noise_density * math.sqrt(self.rate_hz)
        wg = n.gyro_bias_walk * math.sqrt(dt)
        wa = n.accel_bias_walk * math.sqrt(dt)
        bg = self.gyro_bias0.copy()
        ba = self.accel_bias0.copy()
        end = self.trajectory.duration_s if end_s is None else end_s
        k = math.ceil(start_s * self.rate_hz - 1e-9)
        k_end = math.ceil(end * self.rate_hz - 1e-9) if math.isfinite(end) else math.inf
        while k < k_end:
            t = k * dt
            gyro, accel = self.truth(t)
            e = rng.standard_normal(12)
            gyro = gyro + bg + sg * e[0:3]
            accel = accel + ba + sa * e[3:6]
            bg = bg + wg * e[6:9]
            ba = ba + wa * e[9:12]
            if frame == "camera":
                gyro = self.R_cam_imu @ gyro
                accel = self.R_cam_imu @ accel
            yield ImuSample(t_ns=t_ns_of(t), gyro=gyro, accel=accel, source=self.source)
            k += 1
