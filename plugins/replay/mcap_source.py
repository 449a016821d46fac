"""Playing a WatchPose MCAP recording (:mod:`plugins.mcap_recorder`) as a camera, with
its IMU samples for the paired ``replay-imu`` motion source.

Frames are rebuilt exactly as the session saw them: the image (PNG decodes to the same
pixels; JPEG to the viewed ones), the camera-clock ``t_ns``, ``index``, exposure and the
intrinsics stored with the frames. IMU samples met while reading the file go to an
:class:`ImuBuffer` that ``replay-imu`` drains. When the file ends without its footer (cut
short) the frames up to the cut are played and :attr:`McapFrames.end` says where the
readable part ended; the recorder's gaps (frames it never got) are counted.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from edge import CameraError, ImuSample, Intrinsics
from plugins.mcap_recorder import topics as T
from plugins.mcap_recorder.reading import RecordingReader

log = logging.getLogger("watchpose.replay")


class ImuBuffer:
    """IMU samples read from the recording, in file order, for ``replay-imu`` (thread-safe)."""

    def __init__(self) -> None:
        self._items: collections.deque[ImuSample] = collections.deque()
        self._cond = threading.Condition()
        self.ended = False
        self.total = 0

    def put(self, sample: ImuSample) -> None:
        with self._cond:
            self._items.append(sample)
            self.total += 1
            self._cond.notify_all()

    def end(self) -> None:
        with self._cond:
            self.ended = True
            self._cond.notify_all()

    def peek(self, timeout_s: float) -> ImuSample | None:
        """The oldest sample not yet taken (waits at most ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._items:
                left = deadline - time.monotonic()
                if left <= 0 or self.ended:
                    return None
                self._cond.wait(left)
            return self._items[0]

    def pop(self) -> None:
        with self._cond:
            self._items.popleft()


class McapFrames:
    """Frames of one recording, in order (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.reader = RecordingReader(path)
        self.imu = ImuBuffer()
        self._it = self.reader.messages()
        self._info: dict[str, Any] | None = None
        self._intrinsics: Intrinsics | None = None
        self._ahead: tuple[np.ndarray, dict[str, Any], Intrinsics | None] | None = None
        self.frames = 0
        self.last: tuple[int, int] | None = None  # (index, t_ns) of the last frame read
        self.gaps = 0
        self.missing = 0
        self.summary: dict[str, Any] | None = None
        self.end: dict[str, Any] | None = None  # where the recording ended, once it did

    def open(self) -> Intrinsics | None:
        """Read up to the first frame; its intrinsics (or the session's) are the camera's."""
        self._ahead = self._next()
        if self._ahead is None:
            if self.frames == 0 and self.end is not None and self.end.get("truncated"):
                raise CameraError(
                    f"replay: {self.path} holds no complete frame (cut at byte "
                    f"{self.end['end_offset']})"
                )
            raise CameraError(f"replay: {self.path} holds no frame")
        if self._ahead[2] is not None:
            return self._ahead[2]
        meta = self.reader.metadata.get(T.SESSION_METADATA, {})
        if meta.get("intrinsics"):
            import json

            return Intrinsics.from_dict(json.loads(meta["intrinsics"]))
        return None

    def read(self) -> tuple[np.ndarray, dict[str, Any], Intrinsics | None] | None:
        """``(image, frame info, intrinsics)`` of the next frame, None at the end."""
        if self._ahead is not None:
            got, self._ahead = self._ahead, None
            return got
        return self._next()

    def _next(self) -> tuple[np.ndarray, dict[str, Any], Intrinsics | None] | None:
        for msg in self._it:
            topic = msg.topic
            if topic == T.IMU:
                d = msg.json()
                self.imu.put(
                    ImuSample(
                        t_ns=int(d["t_ns"]),
                        gyro=np.asarray(d["gyro"], float),
                        accel=np.asarray(d["accel"], float),
                        source=str(d.get("source", "")) or "replay",
                    )
                )
            elif topic == T.FRAME:
                self._info = msg.json()
                if "intrinsics" in self._info:
                    self._intrinsics = Intrinsics.from_dict(self._info["intrinsics"])
            elif topic == T.IMAGE:
                info = self._info
                if info is None:
                    continue  # an image without its frame record: not one of ours
                self._info = None
                data = CompressedImage.FromString(msg.data).data
                img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise CameraError(
                        f"replay: {self.path}: frame {info.get('index')} does "
                        "not decode (corrupt image)"
                    )
                self.frames += 1
                self.last = (int(info["index"]), int(info["t_ns"]))
                return img, info, self._intrinsics
            elif topic == T.GAP:
                self.gaps += 1
                self.missing += int(msg.json().get("missing", 0))
            elif topic == T.SUMMARY:
                self.summary = msg.json()
        self._finish()
        return None

    def _finish(self) -> None:
        if self.end is not None:
            return
        r = self.reader
        self.imu.end()
        last_index, last_t = self.last if self.last is not None else (None, None)
        self.end = {
            "truncated": r.truncated,
            "end_offset": r.end_offset,
            "size": r.size,
            "frames": self.frames,
            "last_index": last_index,
            "last_t_ns": last_t,
            "gaps": self.gaps,
            "missing_frames": self.missing,
        }
        if r.truncated:
            log.warning(
                "replay: %s was cut short (no footer%s): readable up to byte %d of %d; "
                "%d frames played, the last frame index %s at t_ns %s",
                self.path,
                f", {r.error}" if r.error else "",
                r.end_offset,
                r.size,
                self.frames,
                last_index,
                last_t,
            )
        if self.gaps:
            log.warning(
                "replay: %s has %d gaps (%d frames the recorder did not get): this "
                "replay is not the whole session",
                self.path,
                self.gaps,
                self.missing,
            )

    def close(self) -> None:
        self.imu.end()
        self.reader.close()
