"""``live-view`` sink: the AR overlay the operator sees, recorded as a video and a still.

On the device the overlay goes to its screen; on a machine without one this sink keeps
what the screen would have shown: ``live_view.avi`` (Motion-JPEG, every frame the sink
takes, at ``fps``) and ``live_view.jpg`` (the latest frame, replaced atomically about
``still_every_s`` seconds of frame time, for a viewer that polls a file). Frames come from
the loop's frame queue: when encoding falls behind, the loop drops the oldest ones and
counts them, so the live view never slows tracking.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np

from edge import ConfigError, PluginContext, Registration, SessionAbort, hookimpl

log = logging.getLogger("watchpose.liveview")


class LiveViewSink:
    """Writes the overlay (or the raw frame when no overlay was drawn) to a video."""

    wants_frames = True

    def __init__(
        self,
        ctx: PluginContext,
        fps: float = 10.0,
        still_every_s: float = 1.0,
        max_width: int = 1280,
        folder: str = "",
    ) -> None:
        if fps <= 0:
            raise ConfigError(f"sink.live-view.fps must be > 0, got {fps}")
        if max_width < 64:
            raise ConfigError(f"sink.live-view.max_width must be ≥ 64 px, got {max_width}")
        self.fps = fps
        self.still_every_ns = round(still_every_s * 1e9)
        self.max_width = max_width
        self.folder = Path(folder) if folder else ctx.out_dir
        self.writer: cv2.VideoWriter | None = None
        self.size: tuple[int, int] | None = None
        self.frames = 0
        self._last_still_ns: int | None = None

    def open(self, info) -> None:
        folder = self.folder or info.out_dir
        if folder is None:
            raise ConfigError("sink live-view needs an output folder: give --out DIR")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def _image(self, frame, result) -> np.ndarray:
        img = result.overlay if result.overlay is not None else frame.image
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if img.shape[1] > self.max_width:
            h = round(img.shape[0] * self.max_width / img.shape[1])
            img = cv2.resize(img, (self.max_width, h), interpolation=cv2.INTER_AREA)
        return img

    def on_frame(self, frame, result) -> None:
        img = self._image(frame, result)
        size = (img.shape[1], img.shape[0])
        if self.writer is None:
            path = self.folder / "live_view.avi"
            self.writer = cv2.VideoWriter(
                str(path), cv2.VideoWriter_fourcc(*"MJPG"), self.fps, size
            )
            if not self.writer.isOpened():
                raise SessionAbort(f"live-view: cannot open {path} for writing")
            self.size = size
        if size != self.size:
            img = cv2.resize(img, self.size)
        self.writer.write(img)
        self.frames += 1
        if self._last_still_ns is None or frame.t_ns - self._last_still_ns >= self.still_every_ns:
            self._last_still_ns = frame.t_ns
            self._write_still(img)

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

    def on_sample(self, sample, frame) -> None:
        """Samples are the dataset's business; the live view shows frames only."""

    def close(self, summary) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None
            log.info("live view: %d frames in %s", self.frames, self.folder / "live_view.avi")


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [
        Registration("live-view", LiveViewSink, "the AR overlay recorded as video + latest still")
    ]
