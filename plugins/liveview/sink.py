"""The ``live-view`` sink: the session on the device's web page (and, optionally, on disk).

Per frame it hands the AR overlay (the raw frame when the loop drew none), the frame's
decision and metrics and the processor's view state (:attr:`edge.FrameResult.state`) to
the station's hub, which encodes a JPEG only when a page is ready for one
(:mod:`plugins.liveview.hub`). ``on_frame`` is therefore cheap and the sink's queue rarely
fills; the AR overlay itself is drawn by the loop for every frame a sink takes.
Kept samples and alerts (the ``watchpose_warning_raised`` hook) go to the page as
messages, so none is lost when frames are dropped. Commands from the page reach the
session through ``ctx.control`` (:mod:`edge.host.control`).

Config (``[sink.live-view]``): ``host`` (127.0.0.1), ``port`` (8321; 0 = a free one),
``token`` (required off loopback, at least 16 characters; generated and printed when not
given), ``token_file`` (the token from a file: ``serve --token-file``; else the
``WATCHPOSE_TOKEN`` environment variable — both keep it out of ``ps``),
``allowed_origins``, ``controls`` (false: view-only), ``jpeg_quality``, ``max_width`` (px;
wider frames are scaled down), ``max_in_flight`` (frames sent but not yet drawn, per
page), ``serve`` (false: no page), ``video`` / ``fps`` / ``still_every_s`` / ``folder``
(``live_view.avi`` + ``live_view.jpg``, :mod:`plugins.liveview.video`).
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

from edge import (
    Alert,
    ConfigError,
    Frame,
    FrameResult,
    PluginContext,
    Sample,
    SessionInfo,
    SessionSummary,
)
from plugins.liveview import station as station_mod
from plugins.liveview.options import ServerOptions
from plugins.liveview.server import resolve_token
from plugins.liveview.station import Launcher, Station
from plugins.liveview.video import VideoRecorder

log = logging.getLogger("watchpose.liveview")

# sinks whose session is running: the alert hook forwards to their stations
_active: set[LiveViewSink] = set()
_active_lock = threading.Lock()


def forward_alert(alert: Alert) -> None:
    """``watchpose_warning_raised``: every running live view shows the alert."""
    with _active_lock:
        sinks = list(_active)
    for sink in sinks:
        sink.alert(alert)


class LiveViewSink:
    """See the module docstring."""

    wants_frames = True

    def __init__(
        self,
        ctx: PluginContext,
        host: str = "127.0.0.1",
        port: int = 8321,
        token: str = "",
        token_file: str = "",
        allowed_origins: tuple[str, ...] = (),
        controls: bool = True,
        jpeg_quality: int = 80,
        max_width: int = 1280,
        max_in_flight: int = 1,
        serve: bool = True,
        video: bool = True,
        fps: float = 10.0,
        still_every_s: float = 1.0,
        folder: str = "",
    ) -> None:
        if fps <= 0:
            raise ConfigError(f"sink.live-view.fps must be > 0, got {fps}")
        self.ctx = ctx
        self.options = ServerOptions(
            host, port, resolve_token(token, token_file), tuple(allowed_origins), controls,
            jpeg_quality, max_width, max_in_flight,
        )  # fmt: skip
        self.serve_page = serve
        self.video_on = video
        self.fps = fps
        self.still_every_s = still_every_s
        self.max_width = max_width
        self.folder = Path(folder) if folder else None
        self.station: Station | None = None
        self._owns_station = False
        if serve and station_mod.shared() is None:
            # bound now, served from open(): a port in use fails while the session is
            # still being built (one line, exit 2), before any device opens
            self.station = Station(self.options)
            self._owns_station = True
        self.video: VideoRecorder | None = None
        self.frames = 0

    # -- the page without a session (watchpose serve) -----------------------------------

    def serve(self, launcher: Launcher) -> str:
        """Open the station as the process's shared one, with ``launcher`` for runs
        started from the page; returns the page's address. Every live-view sink of a
        session in this process then shows its session there."""
        station = self.station if self._owns_station else None
        if station is None:
            station = Station(self.options)
        station.launcher = launcher
        launcher.on_change = station.launcher_status
        station.start()
        station_mod.set_shared(station)
        self.station = station
        self._owns_station = True
        return station.url

    def shutdown(self) -> None:
        """Close the shared station opened by :meth:`serve`."""
        if self.station is not None and self._owns_station:
            station_mod.set_shared(None)
            self.station.close()
            self.station = None

    # -- the sink ------------------------------------------------------------------------

    def open(self, info: SessionInfo) -> None:
        folder = self.folder or info.out_dir or self.ctx.out_dir
        if self.video_on and folder is not None:
            self.video = VideoRecorder(Path(folder), self.fps, self.still_every_s)
        if not self.serve_page:
            return
        if self._owns_station and self.station is not None:
            self.station.start()
        elif station_mod.shared() is not None:
            self.station = station_mod.shared()
        else:
            self.station = Station(self.options)
            self.station.start()
            self._owns_station = True
        station = self.station
        assert station is not None
        intr = info.intrinsics
        collect = info.config.get("collect", {}) if isinstance(info.config, dict) else {}
        station.attach(
            {
                "session_id": info.session_id,
                "camera": info.camera,
                "tracker": info.tracker,
                "sinks": info.sinks,
                "motion_source": info.motion_source,
                "out_dir": str(info.out_dir) if info.out_dir else None,
                "image_size": None if intr is None else list(intr.size),
                "shells": collect.get("shells"),
                "started_unix_s": info.started_unix_s,
            },
            self.ctx.control,
        )
        with _active_lock:
            _active.add(self)

    @property
    def url(self) -> str | None:
        return None if self.station is None else self.station.url

    @property
    def bytes_written(self) -> int:
        """Size of ``live_view.avi`` so far (bytes; the status line's disk estimate)."""
        if self.video is None or self.video.writer is None:
            return 0
        try:
            return (self.video.folder / "live_view.avi").stat().st_size
        except OSError:
            return 0

    def on_frame(self, frame: Frame, result: FrameResult) -> None:
        received = time.time_ns()
        overlay = result.overlay is not None
        img = frame.image if result.overlay is None else result.overlay
        self.frames += 1
        if self.station is not None:
            state = result.state
            header: dict[str, Any] = {
                "index": frame.index,
                "t_ns": frame.t_ns,
                "received_unix_ns": received,
                "overlay": overlay,
                "rejected": result.rejected,
                "kept": result.sample is not None,
                "tracked": result.tracking.tracked,
                "metrics": result.metrics,
                "state": {k: v for k, v in state.items() if k != "balls"},
            }
            self.station.hub.offer(img, header, state)
        if self.video is not None:
            self.video.write(self._fit(img), frame.t_ns, complete=result.overlay_complete)

    def _fit(self, img: Any) -> Any:
        if img.shape[1] <= self.max_width:
            return img
        import cv2

        h = round(img.shape[0] * self.max_width / img.shape[1])
        return cv2.resize(img, (self.max_width, h), interpolation=cv2.INTER_AREA)

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        if self.station is not None:
            self.station.hub.broadcast(
                {
                    "type": "sample",
                    "index": sample.frame_index,
                    "shell_m": sample.shell_m,
                    "t_ns": sample.t_ns,
                }
            )

    def alert(self, alert: Alert) -> None:
        if self.station is not None:
            self.station.hub.broadcast(
                {"type": "alert", "code": alert.code, "message": alert.message, "t_ns": alert.t_ns}
            )

    def close(self, summary: SessionSummary) -> None:
        with _active_lock:
            _active.discard(self)
        if self.video is not None:
            self.video.close()
            self.video = None
        station = self.station
        if station is None:
            return
        station.detach(summary.to_dict())
        if self._owns_station:
            # let the pages receive the end of the session before the socket closes
            time.sleep(0.2)
            station.close()
            self.station = None
