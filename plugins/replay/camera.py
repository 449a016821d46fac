"""``replay`` camera: plays a video file or a folder of images as a camera.

A folder is read in file-name order (``*.png``, ``*.jpg``, ``*.jpeg``, ``*.bmp``,
``*.tif*``), from the folder itself or its ``frames/`` sub-folder. Next to the images it
picks up, if present:

* ``intrinsics.json`` (:meth:`edge.types.Intrinsics.to_dict` format) — or give
  ``intrinsics = "FILE"`` (JSON or OpenCV YAML);
* ``timestamps.txt`` — one integer per line, the frame's monotonic time in ns (lines
  starting with ``#`` are comments); or ``timestamps = "FILE"``.

A **DepthAI recording** plays too: a video with the ``.mcap`` of ``ImgFrame`` metadata
DepthAI's ``RecordVideo`` writes beside it gives the recorded (host-synced) timestamps, and
a holistic recording's ``.tar`` is unpacked and its stream ``stream`` (a file stem, "" =
the first) played; both need the ``depthai`` extra (:mod:`plugins.depthai.recording`).

Without timestamps, frame *i* is stamped ``i / fps`` seconds.

A ``*.mcap`` path is a recording of the ``mcap`` sink (:mod:`plugins.replay.mcap_source`):
its frames come back with their own stamps, indices, exposure and intrinsics (a lossless
recording replays a session exactly; pair ``--motion-source replay-imu`` for its IMU). A
recording cut short plays up to the cut, and the camera logs where it ended
(:attr:`ReplayCamera.end`).

``realtime = true`` paces playback at the timestamps (the original timing) and makes the
source *live* (the loop may then drop frames, like with a real camera); otherwise
playback runs as fast as the loop consumes.

``read`` and ``close`` exclude each other (a lock): the loop closes the camera while its
capture thread may be inside ``read``; a decoder released under a running read crashed
the process (OpenCV's ``VideoCapture``). After ``close``, ``read`` returns None.
"""

from __future__ import annotations

import logging
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edge import CameraError, ConfigError, Frame, Intrinsics, PluginContext
from plugins.replay.mcap_source import ImuBuffer, McapFrames

log = logging.getLogger("watchpose.replay")

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def list_images(folder: Path) -> list[Path]:
    """Image files of ``folder`` (or its ``frames/`` sub-folder) in name order."""
    sub = folder / "frames"
    where = sub if sub.is_dir() else folder
    return sorted(p for p in where.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def read_timestamps(path: Path) -> list[int]:
    """Integer ns timestamps, one per line; one clear error for a malformed line."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        try:
            out.append(int(text.split(",")[-1]))
        except ValueError:
            raise ConfigError(
                f"{path}:{n}: expected an integer timestamp in ns, got {text!r}"
            ) from None
    return out


class ReplayCamera:
    """Frames from a video file or an image folder (see module docstring)."""

    def __init__(
        self,
        ctx: PluginContext,
        path: str = "",
        fps: float = 30.0,
        intrinsics: str = "",
        timestamps: str = "",
        realtime: bool = False,
        loop: bool = False,
        on_corrupt: Literal["stop", "skip"] = "stop",
        stream: str = "",
    ) -> None:
        if not path:
            raise ConfigError("camera.replay.path is required: a video file or a folder of images")
        self.path = Path(path)
        if not self.path.exists():
            raise ConfigError(f"camera.replay.path: {self.path} does not exist")
        if fps <= 0:
            raise ConfigError(f"camera.replay.fps must be > 0, got {fps}")
        self.fps = fps
        self.live = realtime
        self.loop = loop
        self.on_corrupt = on_corrupt
        self._intrinsics_path = Path(intrinsics) if intrinsics else None
        self._timestamps_path = Path(timestamps) if timestamps else None
        self._images: list[Path] | None = None
        self._video: cv2.VideoCapture | None = None
        self._timestamps: list[int] = []
        self._index = 0
        self._intrinsics: Intrinsics | None = None
        self._t_start: float | None = None
        self.skipped = 0
        self.stream = stream
        self._unpacked: Any = None
        self.mcap: McapFrames | None = None
        self._lock = threading.Lock()  # read() and close() exclude each other
        self._closed = False
        self.is_recording = self.path.suffix.lower() == ".mcap"
        if self.is_recording and loop:
            raise ConfigError("camera.replay.loop is not supported for an MCAP recording")

    @property
    def end(self) -> dict[str, Any] | None:
        """Where an MCAP recording ended once it has (``truncated``, ``end_offset`` in
        bytes, ``size``, ``frames``, ``last_index``, ``last_t_ns``, ``gaps``); else None."""
        return None if self.mcap is None else self.mcap.end

    def imu_buffer(self) -> ImuBuffer | None:
        """The recording's IMU samples (``replay-imu``); None for videos and folders."""
        return None if self.mcap is None else self.mcap.imu

    def t_start(self) -> float | None:
        """Monotonic time (s) at which ``t_ns = 0`` is due when ``realtime`` (else None)."""
        return self._t_start

    def open(self) -> Intrinsics | None:
        if self.is_recording:
            self.mcap = McapFrames(self.path)
            intr = self.mcap.open()
            self._intrinsics = (
                Intrinsics.load(self._intrinsics_path) if self._intrinsics_path else intr
            )
            return self._intrinsics
        if self.path.is_dir():
            self._images = list_images(self.path)
            if not self._images:
                raise CameraError(f"replay: no images in {self.path}")
            base = self._images[0].parent
            folder = self.path
        else:
            video = self.path
            if video.suffix.lower() == ".tar":  # a DepthAI holistic recording
                from plugins.depthai.recording import unpack_holistic

                self._unpacked = tempfile.TemporaryDirectory(prefix="watchpose-replay-")
                video = unpack_holistic(video, self._unpacked.name, self.stream)
            self._video = cv2.VideoCapture(str(video))
            if not self._video.isOpened():
                raise CameraError(f"replay: cannot open video {video}")
            base = folder = self.path.parent
            meta = video.with_suffix(".mcap")
            if self._timestamps_path is None and meta.exists():
                from plugins.depthai.recording import recording_timestamps

                self._timestamps = recording_timestamps(meta)
        ipath = self._intrinsics_path
        if ipath is None:
            for cand in (folder / "intrinsics.json", base / "intrinsics.json"):
                if cand.exists():
                    ipath = cand
                    break
        if ipath is not None:
            self._intrinsics = Intrinsics.load(ipath)
        tpath = self._timestamps_path
        if tpath is None and not self._timestamps and (folder / "timestamps.txt").exists():
            tpath = folder / "timestamps.txt"
        if tpath is not None:
            self._timestamps = read_timestamps(tpath)
        return self._intrinsics

    def frame_count(self) -> int | None:
        """Frames the recording holds (``KnowsItsLength``); None when it loops or a video
        does not say."""
        if self.loop:
            return None
        if self._images is not None:
            return len(self._images)
        if self._video is not None:
            n = int(self._video.get(cv2.CAP_PROP_FRAME_COUNT))
            return n if n > 0 else None
        return None

    def _timestamp(self, i: int) -> int:
        if i < len(self._timestamps):
            return self._timestamps[i]
        return round(i / self.fps * 1e9)

    def _next_image(self) -> tuple[np.ndarray, str] | None:
        assert self._images is not None
        while True:
            if self._index >= len(self._images):
                if not self.loop:
                    return None
                self._index = 0
            p = self._images[self._index]
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is None or img.size == 0:
                if self.on_corrupt == "skip":
                    self.skipped += 1
                    log.warning("replay: skipping unreadable image %s", p)
                    self._index += 1
                    continue
                raise CameraError(f"replay: cannot decode image {p} (corrupt or not an image)")
            if img.ndim == 3 and img.shape[2] == 4:
                img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
            if img.dtype != np.uint8:
                img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
            return img, p.name

    def _read_locked(self) -> Frame | None:
        exposure: float | None = None
        intr = self._intrinsics
        if self.mcap is not None:
            got = self.mcap.read()
            if got is None:
                return None
            img, info, rec_intr = got
            if rec_intr is not None and self._intrinsics_path is None:
                intr = rec_intr
            i, t_ns = int(info["index"]), int(info["t_ns"])
            exposure = info.get("exposure_s")
            name = f"{self.path.name}#{i}"
            file_name = None
        else:
            if self._images is not None:
                got_img = self._next_image()
                if got_img is None:
                    return None
                img, name = got_img
                file_name = name
            elif self._video is not None:
                ok, img = self._video.read()
                if not ok and self.loop:
                    self._video.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    ok, img = self._video.read()
                if not ok:
                    return None
                name = f"{self.path.name}#{self._index}"
                file_name = None
            else:
                raise CameraError("replay: read() before open()")
            i = self._index
            t_ns = self._timestamp(i)
        self._index += 1
        if intr is not None and (img.shape[1], img.shape[0]) != intr.size:
            intr = intr.scaled(img.shape[1], img.shape[0])
        return Frame(
            image=img,
            t_ns=t_ns,
            intrinsics=intr,
            source=f"replay:{name}",
            index=i,
            exposure_s=None if exposure is None else float(exposure),
            image_name=file_name,
        )

    def read(self) -> Frame | None:
        with self._lock:
            if self._closed:
                return None
            frame = self._read_locked()
        if frame is not None and self.live:  # pacing outside the lock: close() never waits on it
            if self._t_start is None:
                self._t_start = time.monotonic() - frame.t_ns / 1e9
            delay = self._t_start + frame.t_ns / 1e9 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return frame

    def close(self) -> None:
        with self._lock:
            self._closed = True
            if self._video is not None:
                self._video.release()
                self._video = None
            if self.mcap is not None:
                self.mcap.close()
            if self._unpacked is not None:
                self._unpacked.cleanup()
                self._unpacked = None
