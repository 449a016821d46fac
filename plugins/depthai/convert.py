"""DepthAI v3 messages → WatchPose types: ``ImgFrame`` → :class:`edge.Frame`, ``IMUData`` →
:class:`edge.ImuSample`, a ``CalibrationHandler`` → :class:`edge.Intrinsics`.

Clocks: ``ImgFrame.getTimestamp(dai.CameraExposureOffset.MIDDLE)`` and the IMU reports'
``getTimestamp()`` are host-synced: DepthAI maps the device clock onto the host's steady
clock (CLOCK_MONOTONIC on Linux, the clock of ``time.monotonic_ns``), so frames and IMU
samples of an OAK share one clock with everything else on the host. ``timedelta`` has
microsecond resolution.
"""

from __future__ import annotations

import datetime as _dt
from typing import Any

import numpy as np

from edge import ConfigError, Frame, ImuSample, Intrinsics

US = _dt.timedelta(microseconds=1)


def ns_of(td: _dt.timedelta) -> int:
    """A DepthAI timestamp (timedelta) in integer nanoseconds."""
    return (td // US) * 1000


def dai_module() -> Any:
    """``depthai`` (v3), or one clear error saying how to install it."""
    try:
        import depthai
    except ImportError:
        raise ConfigError(
            "the depthai camera needs DepthAI v3: pip install 'watchpose[depthai]'"
        ) from None
    return depthai


def frame_from_img(
    dai: Any, msg: Any, index: int, intrinsics: Intrinsics | None, source: str
) -> Frame:
    """One ``ImgFrame`` as a :class:`Frame` (BGR or grey uint8, ``t_ns`` at mid-exposure)."""
    img = msg.getCvFrame()
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.dtype != np.uint8:
        raise ConfigError(
            f"depthai: frame type {msg.getType()} is not 8-bit; ask for BGR888i or GRAY8"
        )
    try:
        t = msg.getTimestamp(dai.CameraExposureOffset.MIDDLE)
    except (TypeError, RuntimeError):
        t = msg.getTimestamp()
    exposure = msg.getExposureTime().total_seconds() or None
    h, w = img.shape[:2]
    intr = intrinsics
    if intr is not None and intr.size != (w, h):
        intr = intr.scaled(w, h)
    return Frame(
        image=np.ascontiguousarray(img),
        t_ns=ns_of(t),
        intrinsics=intr,
        source=source,
        index=index,
        exposure_s=exposure,
    )


def samples_from_imu(
    msg: Any, R_cam_imu: np.ndarray, source: str = "depthai-imu"
) -> list[ImuSample]:
    """The packets of one ``IMUData`` as samples in the camera frame (gyro rad/s, accel
    m/s², as DepthAI reports them); stamped with the gyroscope report's host-synced time."""
    out = []
    for pk in msg.packets:
        g, a = pk.gyroscope, pk.acceleroMeter
        gyro = R_cam_imu @ np.array([g.x, g.y, g.z], float)
        acc = R_cam_imu @ np.array([a.x, a.y, a.z], float)
        t = ns_of(g.getTimestamp()) or ns_of(a.getTimestamp()) or ns_of(msg.getTimestamp())
        out.append(ImuSample(t_ns=t, gyro=gyro, accel=acc, source=source))
    return out


def intrinsics_from_calibration(
    dai: Any, calib: Any, socket: Any, width: int, height: int
) -> Intrinsics:
    """The factory intrinsics of ``socket`` scaled to ``width`` × ``height``
    (``getCameraIntrinsics`` does the scaling and the aspect-ratio crop as the Camera
    node's ISP does), with its distortion coefficients (OpenCV's 14-coefficient rational
    model). A fisheye-model camera is refused: its lens model is not OpenCV's pinhole one."""
    model = calib.getDistortionModel(socket)
    if model != dai.CameraModel.Perspective:
        raise ConfigError(
            f"depthai: camera {socket} is calibrated with the {model} model; WatchPose needs "
            "the perspective (OpenCV pinhole) model: calibrate it with watchpose calibrate-camera"
        )
    K = np.array(calib.getCameraIntrinsics(socket, width, height), float)
    dist = np.array(calib.getDistortionCoefficients(socket), float)
    return Intrinsics(K=K, dist=dist, size=(width, height))


def imu_rotation(calib: Any, socket: Any) -> np.ndarray | None:
    """``R_cam_imu`` (IMU axes in camera coordinates) from the device calibration, None
    when the calibration has no IMU link."""
    try:
        T = np.array(calib.getImuToCameraExtrinsics(socket), float)
    except RuntimeError:
        return None
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-3):
        return None
    return T[:3, :3]
