"""The ``depthai`` camera: an OAK camera through DepthAI v3 (``pip install 'watchpose[depthai]'``).

Config (``[camera.depthai]``)::

    device = ""             # device id or IP; "" = the first OAK found
    socket = "CAM_A"        # the board socket (CAM_A: the colour camera of an OAK-D)
    width = 1280
    height = 720
    fps = 30.0
    frame_type = "BGR888i"  # "BGR888i" (colour) or "GRAY8" (mono)
    exposure_us = 0         # > 0: manual exposure (µs) at ``iso``; 0: automatic
    iso = 400
    focus = -1              # 0 … 255: manual lens position; -1: autofocus
    queue_size = 4          # host queue; a live OAK drops the oldest frames, never blocks
    intrinsics = ""         # file; else the camera store (oak-<id>), else the factory calibration
    calibration = ""        # a DepthAI calibration JSON to use instead of the device's
    replay = ""             # host-only: play a DepthAI recording (video + .mcap beside it)

On a device the pipeline is a ``Camera`` node (``build(socket)``, ``requestOutput(size,
type, fps=…)``); the factory intrinsics come from ``readCalibration()`` scaled to the
output size (``getCameraIntrinsics(socket, w, h)``). ``replay`` builds a host-only
pipeline (``dai.Pipeline(False)``) with a ``ReplayVideo`` node instead, so the same queue,
conversion and timestamp code runs without a device (the tests do this); a replay is not
live and loses no frame (its output queue blocks). When a ``depthai-imu`` motion source
is in the session, its ``IMU`` node joins this camera's pipeline (one device, one clock).
"""

from __future__ import annotations

import datetime as _dt
import logging
from pathlib import Path
from typing import Any, Literal, cast

from edge import CameraError, ConfigError, Frame, Intrinsics, PluginContext, load_camera_intrinsics
from plugins.depthai.convert import dai_module, frame_from_img, intrinsics_from_calibration

log = logging.getLogger("watchpose.depthai")


def board_socket(dai: Any, name: str) -> Any:
    try:
        return getattr(dai.CameraBoardSocket, name)
    except AttributeError:
        valid = ", ".join(n for n in dir(dai.CameraBoardSocket) if n.startswith("CAM_"))
        raise ConfigError(f"camera.depthai.socket {name!r}: not a board socket ({valid})") from None


def open_device_pipeline(dai: Any, device: str) -> Any:
    """A pipeline on the OAK ``device`` ("" = first found); one clear error when none is
    attached (checked first, so it does not wait out DepthAI's 10 s search)."""
    found = dai.Device.getAllAvailableDevices()
    if not found:
        raise CameraError(
            "depthai: no OAK device found (USB cable, udev rule 03e7, or the device's IP for PoE)"
        )
    try:
        return dai.Pipeline(dai.Device(device)) if device else dai.Pipeline()
    except RuntimeError as exc:
        ids = ", ".join(d.getDeviceId() for d in found)
        raise CameraError(
            f"depthai: cannot open {device or 'the OAK'} ({exc}); found: {ids}"
        ) from None


def probe_oaks() -> list[dict[str, Any]]:
    """The OAKs DepthAI sees (``Device.getAllAvailableDevices``), for ``watchpose doctor``."""
    dai = dai_module()
    return [
        {
            "device": d.getDeviceId(),
            "detail": f"{d.name}, {d.state.name}",
            "key": f"oak-{d.getDeviceId()}",
            "select": f"--set camera.depthai.device={d.getDeviceId()}",
        }
        for d in dai.Device.getAllAvailableDevices()
    ]


class DepthAiCamera:
    """An OAK camera (see the module docstring)."""

    probe_missing = "no OAK device found by DepthAI"
    probe_fix = (
        "plug the OAK into a USB3 port (udev rule for vendor 03e7) or give a PoE OAK's IP "
        "as camera.depthai.device"
    )

    @staticmethod
    def probe() -> list[dict[str, Any]]:
        return probe_oaks()

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        device: str = "",
        socket: str = "CAM_A",
        width: int = 1280,
        height: int = 720,
        fps: float = 30.0,
        frame_type: Literal["BGR888i", "GRAY8"] = "BGR888i",
        exposure_us: int = 0,
        iso: int = 400,
        focus: int = -1,
        queue_size: int = 4,
        intrinsics: str = "",
        calibration: str = "",
        replay: str = "",
    ) -> None:
        if width <= 0 or height <= 0 or fps <= 0 or queue_size < 1:
            raise ConfigError("camera.depthai: width, height, fps and queue_size must be > 0")
        if replay and not Path(replay).exists():
            raise ConfigError(f"camera.depthai.replay: {replay} does not exist")
        self.device_id = device
        self.socket_name = socket
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.frame_type = frame_type
        self.exposure_us, self.iso, self.focus = int(exposure_us), int(iso), int(focus)
        self.queue_size = queue_size
        self.replay = replay
        self.live = not replay
        self._intrinsics_file = intrinsics
        self._calibration_file = calibration
        self._ctx_intrinsics = getattr(ctx, "intrinsics", None)
        self.intrinsics: Intrinsics | None = None
        self.intrinsics_source = ""
        self.calibration: Any = None
        self.key = ""
        self.pipeline: Any = None
        self.queue: Any = None
        self._dai: Any = None
        self._imu: Any = None
        self._index = 0

    @property
    def camera_key(self) -> str:
        """The key its intrinsics are stored under (``oak-<device id>``)."""
        return self.key

    def attach_imu(self, source: Any) -> None:
        """A ``depthai-imu`` source asks to run on this camera's pipeline (before open)."""
        self._imu = source

    def _build(self, dai: Any) -> Any:
        frame_type = getattr(dai.ImgFrame.Type, self.frame_type)
        if self.replay:
            pipeline = dai.Pipeline(False)  # host only: no device
            node = pipeline.create(dai.node.ReplayVideo)
            node.setReplayVideoFile(Path(self.replay))
            meta = Path(self.replay).with_suffix(".mcap")
            if meta.exists():
                node.setReplayMetadataFile(meta)  # the recorded timestamps and sequence
            node.setOutFrameType(frame_type)
            node.setSize(self.width, self.height)
            node.setFps(self.fps)
            node.setLoop(False)
            self.key = f"depthai-replay-{Path(self.replay).stem}"
            return pipeline, node.out
        pipeline = open_device_pipeline(dai, self.device_id)
        socket = board_socket(dai, self.socket_name)
        cam = pipeline.create(dai.node.Camera).build(socket)
        if self.exposure_us > 0:
            cam.initialControl.setManualExposure(self.exposure_us, self.iso)
        if self.focus >= 0:
            cam.initialControl.setManualFocus(self.focus)
        out = cam.requestOutput((self.width, self.height), frame_type, fps=self.fps)
        dev = pipeline.getDefaultDevice()
        self.key = f"oak-{dev.getDeviceId()}"
        self.calibration = dev.readCalibration()
        return pipeline, out

    def _load_intrinsics(self, dai: Any) -> Intrinsics | None:
        size = (self.width, self.height)
        if self._intrinsics_file:
            self.intrinsics_source = self._intrinsics_file
            try:
                return Intrinsics.load(self._intrinsics_file).scaled(*size)
            except ValueError as exc:
                raise ConfigError(f"camera.depthai.intrinsics: {exc}") from None
        stored = load_camera_intrinsics(self.key, size) if self.key else None
        if stored is not None:
            self.intrinsics_source = f"camera store ({self.key})"
            return stored
        if self._calibration_file:
            self.calibration = dai.CalibrationHandler(Path(self._calibration_file))
        if self.calibration is not None:
            socket = board_socket(dai, self.socket_name)
            self.intrinsics_source = "factory calibration"
            return intrinsics_from_calibration(dai, self.calibration, socket, *size)
        if self._ctx_intrinsics is not None:
            self.intrinsics_source = "session.intrinsics"
            return cast("Intrinsics | None", self._ctx_intrinsics)
        return None

    def open(self) -> Intrinsics | None:
        dai = self._dai = dai_module()
        self.pipeline, out = self._build(dai)
        self.intrinsics = self._load_intrinsics(dai)
        if self._imu is not None:
            self._imu.build_on(self.pipeline, self.calibration, self.socket_name)
        # a live OAK: the host queue drops the oldest frame rather than block the device;
        # a replay: the queue blocks, so no frame is lost
        self.queue = out.createOutputQueue(maxSize=self.queue_size, blocking=not self.live)
        try:
            self.pipeline.start()
        except RuntimeError as exc:
            raise CameraError(f"depthai: the pipeline did not start: {exc}") from None
        return self.intrinsics

    def read(self) -> Frame | None:
        dai = self._dai
        if self.queue is None:
            raise CameraError("depthai: read() before open()")
        while True:
            try:
                msg = self.queue.get(_dt.timedelta(seconds=1))
            except dai.MessageQueue.QueueException:
                if self.replay:
                    return None  # the recording ended and stopped the pipeline
                raise CameraError("depthai: the device stopped (unplugged?)") from None
            except RuntimeError as exc:
                raise CameraError(f"depthai: {exc}") from None
            if msg is not None:
                break
            if not self.pipeline.isRunning():
                if self.replay:
                    return None
                raise CameraError("depthai: the pipeline stopped (device unplugged?)")
        i = self._index
        self._index += 1
        return frame_from_img(dai, msg, i, self.intrinsics, f"depthai:{self.key}")

    def close(self) -> None:
        if self.pipeline is not None:
            try:
                self.pipeline.stop()
            except RuntimeError as exc:
                log.warning("depthai: stopping the pipeline: %s", exc)
            self.pipeline = None
            self.queue = None
