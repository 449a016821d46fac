"""The ``depthai-imu`` motion source: the OAK's on-board IMU (accelerometer + gyroscope).

Config (``[motion_source.depthai-imu]``)::

    rate_hz = 200           # report rate of both sensors
    mount = ""              # camera axis of the IMU's x, y, z; "" = the device calibration's
                            # IMU-to-camera rotation (identity when it has none)
    socket = "CAM_A"        # the camera the IMU extrinsics refer to
    device = ""             # with no depthai camera in the session: the OAK to open
    replay = ""             # host-only: an .mcap of IMUData (DepthAI's RecordMetadataOnly)
    queue_size = 64

With the ``depthai`` camera in the session the ``IMU`` node joins the camera's pipeline
(one device, one host-synced clock for frames and samples); otherwise the source opens
its own (or, with ``replay``, a host-only pipeline with ``ReplayMetadataOnly``).
Samples: gyro rad/s and accelerometer m/s² as DepthAI reports them, rotated into the
camera frame, stamped with the gyroscope report's host-synced time.
"""

from __future__ import annotations

import collections
import contextlib
import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from edge import ConfigError, ImuSample, MotionSourceError, PluginContext
from firmware_bridge.codec import parse_mount
from plugins.depthai.convert import dai_module, imu_rotation, samples_from_imu


class DepthAiImuSource:
    """:class:`edge.MotionSource` of an OAK's IMU (see the module docstring)."""

    probe_missing = "no OAK device found (its IMU is the motion source)"
    probe_fix = "plug in the OAK (its IMU streams with the camera)"

    @staticmethod
    def probe() -> list[dict[str, Any]]:
        from plugins.depthai.camera import probe_oaks

        return [{**d, "key": ""} for d in probe_oaks()]

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        rate_hz: int = 200,
        mount: str = "",
        socket: str = "CAM_A",
        device: str = "",
        replay: str = "",
        queue_size: int = 64,
    ) -> None:
        if rate_hz <= 0 or queue_size < 1:
            raise ConfigError("motion_source.depthai-imu: rate_hz and queue_size must be > 0")
        if replay and not Path(replay).exists():
            raise ConfigError(f"motion_source.depthai-imu.replay: {replay} does not exist")
        self.rate_hz = int(rate_hz)
        self.R_cam_imu = parse_mount(mount, "OAK IMU") if mount else None
        self.socket = socket
        self.device = device
        self.replay = replay
        self.queue_size = queue_size
        self.queue: Any = None
        self.pipeline: Any = None
        self._own_pipeline = False
        self._pending: collections.deque[ImuSample] = collections.deque()
        self._dai: Any = None
        self.samples = 0
        cam = getattr(ctx, "camera", None) if ctx is not None else None
        self.camera = cam if hasattr(cam, "attach_imu") and not getattr(cam, "replay", "") else None
        if self.camera is not None and not replay:
            self.camera.attach_imu(self)

    def build_on(self, pipeline: Any, calibration: Any, socket: str) -> None:
        """Add the IMU node to ``pipeline`` (the camera's, before it starts)."""
        dai = self._dai = dai_module()
        imu = pipeline.create(dai.node.IMU)
        imu.enableIMUSensor(
            [dai.IMUSensor.ACCELEROMETER_RAW, dai.IMUSensor.GYROSCOPE_RAW], self.rate_hz
        )
        imu.setBatchReportThreshold(1)
        imu.setMaxBatchReports(10)
        self._set_rotation(dai, calibration, socket)
        # never block the device: drop the oldest batch if the host falls behind
        self.queue = imu.out.createOutputQueue(maxSize=self.queue_size, blocking=False)
        self.pipeline = pipeline

    def _set_rotation(self, dai: Any, calibration: Any, socket: str) -> None:
        if self.R_cam_imu is None:
            R = (
                imu_rotation(calibration, getattr(dai.CameraBoardSocket, socket))
                if calibration
                else None
            )
            self.R_cam_imu = np.eye(3) if R is None else R

    def open(self) -> None:
        if self.queue is not None:
            return  # on the camera's pipeline, started with it
        dai = self._dai = dai_module()
        if self.replay:
            self.pipeline = dai.Pipeline(False)
            node = self.pipeline.create(dai.node.ReplayMetadataOnly)
            node.setReplayFile(Path(self.replay))
            node.setLoop(False)
            self._set_rotation(dai, None, self.socket)
            # a replay must lose nothing: its output queue blocks
            self.queue = node.out.createOutputQueue(maxSize=self.queue_size, blocking=True)
        else:
            from plugins.depthai.camera import open_device_pipeline

            try:
                self.pipeline = open_device_pipeline(dai, self.device)
            except Exception as exc:
                raise MotionSourceError(str(exc)) from None
            calib = self.pipeline.getDefaultDevice().readCalibration()
            self.build_on(self.pipeline, calib, self.socket)
        self._own_pipeline = True
        try:
            self.pipeline.start()
        except RuntimeError as exc:
            raise MotionSourceError(f"depthai IMU: the pipeline did not start: {exc}") from None

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        if self._pending:
            self.samples += 1
            return self._pending.popleft()
        if self.queue is None:
            raise MotionSourceError("depthai IMU: read() before open()")
        dai = self._dai
        try:
            msg = self.queue.get(_dt.timedelta(seconds=max(0.0, timeout_s)))
        except dai.MessageQueue.QueueException:
            if self.replay:
                return None
            raise MotionSourceError("depthai IMU: the device stopped (unplugged?)") from None
        except RuntimeError as exc:
            raise MotionSourceError(f"depthai IMU: {exc}") from None
        if msg is None:
            return None
        assert self.R_cam_imu is not None
        self._pending.extend(samples_from_imu(msg, self.R_cam_imu))
        if not self._pending:
            return None
        self.samples += 1
        return self._pending.popleft()

    def close(self) -> None:
        if self._own_pipeline and self.pipeline is not None:
            with contextlib.suppress(RuntimeError):
                self.pipeline.stop()
        self.pipeline = None
        self.queue = None

    def stats(self) -> dict[str, Any]:
        return {"samples": self.samples, "shared_pipeline": self.camera is not None}
