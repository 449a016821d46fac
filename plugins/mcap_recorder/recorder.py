"""The ``mcap`` sink: the session recorded to an MCAP file that opens in Foxglove.

Topics and schemas: :mod:`plugins.mcap_recorder.topics`. Frames go in as JPEG for viewing
(``image_format = "jpeg"``; frames are dropped, and recorded as gaps, when encoding falls
behind) or as PNG (``"png"``: lossless, and the recorder then asks the loop for every
frame — back-pressure instead of drops — so the recording replays the session exactly).
The recorder never asks for the AR overlay, so it costs the loop nothing for it.

Durability: the file is written in chunks of ``chunk_size`` bytes and synced to disk at
most every ``sync_every_s`` seconds, so a power cut loses at most the open chunk and
the last second; :class:`plugins.replay.ReplayCamera` plays a cut file up to the cut and
says where it ended. A full disk ends the session cleanly (``SessionAbort``).

Config (``[sink.mcap]``): ``path`` (default ``OUT/session.mcap``), ``image_format``,
``jpeg_quality``, ``png_compression`` (0–9; 1 is fast), ``chunk_size``, ``compression``
(``lz4``, ``zstd`` or ``none``; images do not compress, the JSON does), ``sync_every_s``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import IO, Any, Literal

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from edge import (
    Alert,
    CameraPose,
    ConfigError,
    Frame,
    FrameResult,
    ImuSample,
    Intrinsics,
    PluginContext,
    Sample,
    SessionAbort,
    SessionInfo,
    SessionSummary,
)
from plugins.mcap_recorder import topics as T

log = logging.getLogger("watchpose.mcap")

PROFILE = ""  # no ROS profile: foxglove schemas + JSON
COMPRESSION = {
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
    "none": CompressionType.NONE,
}

# recorders whose session is running: the alert hook forwards to them
_active: set[McapRecorder] = set()
_active_lock = threading.Lock()


def forward_alert(alert: Alert) -> None:
    """``watchpose_warning_raised``: every running recorder stores the alert."""
    with _active_lock:
        recorders = list(_active)
    for r in recorders:
        r.alert(alert)


def _finite(value: Any) -> Any:
    """JSON-safe numbers (NaN/inf → None), numpy values as plain ones."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, np.generic):
        return _finite(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _stamp(unix_ns: int) -> Timestamp:
    return Timestamp(seconds=unix_ns // 1_000_000_000, nanos=unix_ns % 1_000_000_000)


def _pose_msg(pose: CameraPose) -> Pose:
    x, y, z = (float(v) for v in pose.position)
    w, qx, qy, qz = (float(v) for v in pose.quaternion)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=w))


def calibration_msg(intr: Intrinsics, unix_ns: int) -> CameraCalibration:
    """foxglove.CameraCalibration of OpenCV intrinsics (plumb_bob for ≤ 5 coefficients,
    rational_polynomial for 8)."""
    K = [float(v) for v in np.asarray(intr.K, dtype=np.float64).reshape(9)]
    D = [float(v) for v in np.asarray(intr.dist, dtype=np.float64).reshape(-1)]
    model = "rational_polynomial" if len(D) > 5 else "plumb_bob"
    P = [K[0], K[1], K[2], 0.0, K[3], K[4], K[5], 0.0, K[6], K[7], K[8], 0.0]
    return CameraCalibration(
        timestamp=_stamp(unix_ns),
        frame_id="camera",
        width=int(intr.size[0]),
        height=int(intr.size[1]),
        distortion_model=model,
        D=D,
        K=K,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=P,
    )


class McapRecorder:
    """See the module docstring."""

    wants_frames = True
    wants_overlay = False

    def __init__(
        self,
        ctx: PluginContext,
        path: str = "",
        image_format: Literal["jpeg", "png"] = "jpeg",
        jpeg_quality: int = 90,
        png_compression: int = 1,
        chunk_size: int = 1 << 20,
        compression: Literal["lz4", "zstd", "none"] = "lz4",
        sync_every_s: float = 1.0,
    ) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"sink.mcap.jpeg_quality must be in 1 … 100, got {jpeg_quality}")
        if not 0 <= png_compression <= 9:
            raise ConfigError(f"sink.mcap.png_compression must be in 0 … 9, got {png_compression}")
        if chunk_size < 1024:
            raise ConfigError(f"sink.mcap.chunk_size must be ≥ 1024 bytes, got {chunk_size}")
        self.ctx = ctx
        self.path = Path(path) if path else None
        self.image_format = image_format
        # lossless recordings must hold every frame: the loop waits instead of dropping
        self.drop_frames = image_format != "png"
        self.encode_params = (
            [cv2.IMWRITE_PNG_COMPRESSION, png_compression]
            if image_format == "png"
            else [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        )
        self.chunk_size = chunk_size
        self.compression = COMPRESSION[compression]
        self.sync_every_s = sync_every_s
        self._lock = threading.Lock()  # the sink thread and the motion feed both write
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._base: tuple[int, int] | None = None  # (camera-clock ns, unix ns) at the start
        self._last_sync = 0.0
        self._last_index: int | None = None
        self._intrinsics: dict[str, Any] | None = None
        self.frames = 0
        self.gaps = 0
        self.missing = 0
        self.imu = 0
        self.encode_s = 0.0

    # -- file --------------------------------------------------------------------------

    def open(self, info: SessionInfo) -> None:
        path = self.path
        if path is None:
            out = info.out_dir or self.ctx.out_dir
            if out is None:
                raise ConfigError("sink mcap needs sink.mcap.path or an output folder (--out DIR)")
            path = Path(out) / "session.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "wb")  # noqa: SIM115 (closed in close())
        w = Writer(self._file, chunk_size=self.chunk_size, compression=self.compression)
        w.start(profile=PROFILE, library="watchpose mcap-recorder")
        self._writer = w
        proto: list[tuple[str, Any]] = [  # protobuf classes (no stubs: Any)
            (T.IMAGE, CompressedImage),
            (T.CALIBRATION, CameraCalibration),
            (T.POSE, PoseInFrame),
            (T.TF, FrameTransform),
            (T.SAMPLE_POSE, PoseInFrame),
            (T.ALERT, Log),
        ]
        schema_ids: dict[str, int] = {}
        for topic, cls in proto:
            name = cls.DESCRIPTOR.full_name
            if name not in schema_ids:
                data = build_file_descriptor_set(cls).SerializeToString()
                schema_ids[name] = w.register_schema(name=name, encoding="protobuf", data=data)
            self._channels[topic] = w.register_channel(topic, "protobuf", schema_ids[name])
        for topic, name in T.JSON_TOPICS.items():
            if name not in schema_ids:
                schema_ids[name] = w.register_schema(name, "jsonschema", T.schema_bytes(name))
            self._channels[topic] = w.register_channel(topic, "json", schema_ids[name])
        rig = info.rig
        w.add_metadata(
            T.SESSION_METADATA,
            {
                "session_id": info.session_id,
                "started_unix_s": repr(info.started_unix_s),
                "camera": info.camera,
                "tracker": info.tracker or "",
                "motion_source": info.motion_source or "",
                "image_format": self.image_format,
                "config": json.dumps(_finite(info.config), default=str),
                "intrinsics": json.dumps(info.intrinsics.to_dict()) if info.intrinsics else "",
                "rig": json.dumps(rig.to_dict())
                if rig is not None and hasattr(rig, "to_dict")
                else "",
            },
        )
        self._flush(force=True)
        with _active_lock:
            _active.add(self)

    def _log_time(self, t_ns: int) -> int:
        """Unix ns of a camera-clock stamp (see :mod:`plugins.mcap_recorder.topics`)."""
        if self._base is None:
            self._base = (t_ns, time.time_ns())
        return max(0, self._base[1] + (t_ns - self._base[0]))

    def _write(self, topic: str, data: bytes, log_time: int) -> None:
        assert self._writer is not None
        try:
            self._writer.add_message(
                self._channels[topic], log_time=log_time, data=data, publish_time=log_time
            )
        except OSError as exc:
            raise SessionAbort(f"mcap: cannot write {self.path}: {exc.strerror or exc}") from exc

    def _json(self, topic: str, obj: dict[str, Any], log_time: int) -> None:
        self._write(topic, json.dumps(_finite(obj), separators=(",", ":")).encode(), log_time)

    def _flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if self._file is None or (not force and now - self._last_sync < self.sync_every_s):
            return
        self._last_sync = now
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise SessionAbort(f"mcap: cannot write {self.path}: {exc.strerror or exc}") from exc

    # -- what the session hands over ---------------------------------------------------

    def on_frame(self, frame: Frame, result: FrameResult) -> None:
        t0 = time.perf_counter()
        ok, buf = cv2.imencode(
            ".png" if self.image_format == "png" else ".jpg", frame.image, self.encode_params
        )
        if not ok:
            raise SessionAbort(f"mcap: cannot encode frame {frame.index} as {self.image_format}")
        data = buf.tobytes()
        self.encode_s += time.perf_counter() - t0
        with self._lock:
            lt = self._log_time(frame.t_ns)
            if self._last_index is not None and frame.index > self._last_index + 1:
                missing = frame.index - self._last_index - 1
                self.gaps += 1
                self.missing += missing
                self._json(
                    T.GAP,
                    {
                        "after_index": self._last_index,
                        "next_index": frame.index,
                        "missing": missing,
                    },
                    lt,
                )
            self._last_index = frame.index
            info: dict[str, Any] = {
                "index": frame.index,
                "t_ns": frame.t_ns,
                "exposure_s": frame.exposure_s,
                "source": frame.source,
                "tracked": result.tracking.tracked,
                "kept": result.sample is not None,
                "rejected": result.rejected,
                "metrics": result.metrics,
            }
            intr = frame.intrinsics
            if intr is not None:
                d = intr.to_dict()
                if d != self._intrinsics:
                    self._intrinsics = d
                    info["intrinsics"] = d
                    self._write(T.CALIBRATION, calibration_msg(intr, lt).SerializeToString(), lt)
            self._json(T.FRAME, info, lt)
            img = CompressedImage(
                timestamp=_stamp(lt), frame_id="camera", data=data, format=self.image_format
            )
            self._write(T.IMAGE, img.SerializeToString(), lt)
            rp = result.tracking.rig_pose
            if rp is not None:
                pose = _pose_msg(rp.camera_pose())
                msg = PoseInFrame(timestamp=_stamp(lt), frame_id="mcs", pose=pose)
                self._write(T.POSE, msg.SerializeToString(), lt)
                tf = FrameTransform(
                    timestamp=_stamp(lt),
                    parent_frame_id="mcs",
                    child_frame_id="camera",
                    translation=pose.position,
                    rotation=pose.orientation,
                )
                self._write(T.TF, tf.SerializeToString(), lt)
            self.frames += 1
            self._flush()

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        with self._lock:
            lt = self._log_time(sample.t_ns)
            p = sample.pose
            self._json(
                T.SAMPLE,
                {
                    "frame_index": sample.frame_index,
                    "t_ns": sample.t_ns,
                    "position_m": p.position,
                    "quaternion_wxyz": p.quaternion,
                    "pose_frame": sample.pose_frame,
                    "shell_m": sample.shell_m,
                    "viewpoint": sample.viewpoint,
                    "blur": sample.blur,
                    "reprojection_error": sample.reprojection_error,
                    "reliability": sample.reliability,
                    "tracker": sample.tracker,
                    "elements": list(sample.elements),
                    "motion": sample.motion,
                },
                lt,
            )
            msg = PoseInFrame(timestamp=_stamp(lt), frame_id=sample.pose_frame, pose=_pose_msg(p))
            self._write(T.SAMPLE_POSE, msg.SerializeToString(), lt)

    def on_imu(self, sample: ImuSample) -> None:
        """Every IMU sample of the session's motion source (the motion feed's thread)."""
        with self._lock:
            if self._writer is None:
                return
            lt = self._log_time(int(sample.t_ns))
            self._json(
                T.IMU,
                {
                    "t_ns": int(sample.t_ns),
                    "gyro": sample.gyro,
                    "accel": sample.accel,
                    "source": sample.source,
                },
                lt,
            )
            self.imu += 1

    def alert(self, alert: Alert) -> None:
        with self._lock:
            if self._writer is None:
                return
            lt = self._log_time(alert.t_ns) if alert.t_ns else time.time_ns()
            msg = Log(
                timestamp=_stamp(lt), level=Log.WARNING, message=alert.message, name=alert.code
            )
            self._write(T.ALERT, msg.SerializeToString(), lt)

    def close(self, summary: SessionSummary) -> None:
        with _active_lock:
            _active.discard(self)
        with self._lock:
            if self._writer is None:
                return
            extra = {
                "frames": self.frames,
                "gaps": self.gaps,
                "missing_frames": self.missing,
                "imu_samples": self.imu,
                "image_format": self.image_format,
            }
            lt = (
                time.time_ns()
                if self._base is None
                else self._log_time(self._base[0]) + int(summary.duration_s * 1e9)
            )
            try:
                self._json(T.SUMMARY, {**summary.to_dict(), "recorder": extra}, lt)
                self._writer.finish()
                assert self._file is not None
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                assert self._file is not None
                self._file.close()
                self._writer = None
            log.info(
                "mcap: %d frames (%d gaps, %d missing), %d IMU samples in %s",
                self.frames,
                self.gaps,
                self.missing,
                self.imu,
                self.path,
            )
