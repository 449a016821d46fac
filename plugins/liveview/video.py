"""The live view kept as files: ``live_view.avi`` and ``live_view.jpg`` in the output folder.

``live_view.avi`` is Motion-JPEG, every frame the sink takes, at ``fps``;
``live_view.jpg`` is the latest frame, replaced atomically about every ``still_every_s``
seconds of frame time, for a viewer that polls a file; once a frame's overlay was complete
(``FrameResult.overlay_complete``: a localization's frame with both boxes), only complete
ones replace it, and the last of them is written at the end. This is what the ``live-view``
sink wrote before it served a page; ``sink.live-view.video = false`` turns it off.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np

from edge import SessionAbort

log = logging.getLogger("watchpose.liveview")


class VideoRecorder:
    """Writes images to ``folder/live_view.avi`` and the still ``live_view.jpg``."""

    def __init__(self, folder: Path, fps: float, still_every_s: float) -> None:
        self.folder = Path(folder)
        self.fps = fps
        self.still_every_ns = round(still_every_s * 1e9)
        self.writer: cv2.VideoWriter | None = None
        self.size: tuple[int, int] | None = None
        self.frames = 0
        self._last_still_ns: int | None = None
        self._seen_complete = False
        self._unwritten_still: np.ndarray | None = None  # the latest complete frame, if due
        self.folder.mkdir(parents=True, exist_ok=True)

    def write(self, img: np.ndarray, t_ns: int, complete: bool = True) -> None:
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        size = (img.shape[1], img.shape[0])
        if self.writer is None:
            path = self.folder / "live_view.avi"
            self.writer = cv2.VideoWriter(
                str(path), cv2.VideoWriter.fourcc(*"MJPG"), self.fps, size
            )
            if not self.writer.isOpened():
                raise SessionAbort(f"live-view: cannot open {path} for writing")
            self.size = size
        if size != self.size:
            img = cv2.resize(img, self.size)
        self.writer.write(img)
        self.frames += 1
        if self._seen_complete and not complete:
            return  # the still keeps showing a complete frame
        if complete and not self._seen_complete:
            self._seen_complete = True
            self._last_still_ns = None  # the first complete frame replaces the still now
        if self._last_still_ns is None or t_ns - self._last_still_ns >= self.still_every_ns:
            self._last_still_ns = t_ns
            self._write_still(img)
            self._unwritten_still = None
        elif complete:
            self._unwritten_still = img

    def _write_still(self, img: np.ndarray) -> None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            return
        tmp = self.folder / ".live_view.jpg.tmp"
        try:
            tmp.write_bytes(buf.tobytes())
            os.replace(tmp, self.folder / "live_view.jpg")
        except OSError as exc:  # the live view is a convenience: never end a session for it
            log.warning("live-view: cannot write the still: %s", exc)

    def close(self) -> None:
        if self._unwritten_still is not None:
            self._write_still(self._unwritten_still)
            self._unwritten_still = None
        if self.writer is not None:
            self.writer.release()
            self.writer = None
            log.info("live view: %d frames in %s", self.frames, self.folder / "live_view.avi")
