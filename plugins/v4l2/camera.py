"""The ``v4l2`` camera: a USB/UVC camera through OpenCV's V4L2 backend (``cv2.CAP_V4L2``).

Config (``[camera.v4l2]``)::

    device = "0"            # index (/dev/video0), path (/dev/v4l/by-id/…), camera key or
                            # part of the name ("C920")
    fourcc = "MJPG"         # "MJPG" | "YUYV" | "" (the driver's default); set before the size
    width = 1280
    height = 720
    fps = 30.0
    buffer_size = 1         # driver buffers: 1 keeps the latest frame, not a stale queue
    exposure_s = 0.0        # > 0: fixed exposure (the paper recommends it); 0: automatic
    gain = -1.0             # ≥ 0: fixed gain (driver units); -1: leave as is
    focus = -1.0            # ≥ 0: autofocus off, fixed focus (driver units); -1: leave as is
    intrinsics = ""         # JSON/YAML file; else the camera store (calibrate-camera), by key
    reconnect_s = 30.0      # unplugged: retry opening with back-off this long, then fail
    sysfs = "/sys/class/video4linux"

``live = True``: the loop drops frames rather than queue them. Timestamps: the V4L2
buffer time OpenCV reports (``CAP_PROP_POS_MSEC``, CLOCK_MONOTONIC for UVC, the clock of
``time.monotonic_ns``), less half the exposure when it is fixed, so ``t_ns`` is the middle
of the exposure; the host's receive time when the driver gives none.

When a read fails (the camera was unplugged) the backend logs it, closes the device and
reopens it with back-off (0.2 s doubling to 2 s) for up to ``reconnect_s``; frames resume
with the next index, and nothing the session already kept is touched. Only when the
camera does not come back does :meth:`V4l2Camera.read` raise :class:`edge.CameraError`.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edge import (
    CameraError,
    ConfigError,
    Frame,
    Intrinsics,
    PluginContext,
    load_camera_intrinsics,
)
from plugins.v4l2.listing import SYSFS, VideoDevice, find_device, list_devices

log = logging.getLogger("watchpose.v4l2")

RETRY_FIRST_S = 0.2
RETRY_MAX_S = 2.0


def fourcc_code(fourcc: str) -> int:
    return cv2.VideoWriter.fourcc(*fourcc) if fourcc else 0


def fourcc_name(code: float) -> str:
    c = int(code)
    return "".join(chr((c >> (8 * k)) & 0xFF) for k in range(4)) if c > 0 else ""


class V4l2Camera:
    """A V4L2 camera (see the module docstring)."""

    live = True
    # The host's monotonic clock (CLOCK_MONOTONIC, ns): the driver's buffer times are on it.
    # A class attribute so a stand-in capture can put the backend on its own clock.
    clock_ns = staticmethod(time.monotonic_ns)
    probe_missing = "no V4L2 capture device (no /dev/video* with a capture node)"
    probe_fix = (
        "plug in a USB (UVC) camera; check `ls /dev/video*` and that this user is in the "
        "'video' group"
    )

    @staticmethod
    def probe() -> list[dict[str, Any]]:
        """What ``watchpose doctor`` lists: :func:`probe_devices`."""
        return probe_devices()

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        device: str = "0",
        fourcc: Literal["MJPG", "YUYV", ""] = "MJPG",
        width: int = 1280,
        height: int = 720,
        fps: float = 30.0,
        buffer_size: int = 1,
        exposure_s: float = 0.0,
        gain: float = -1.0,
        focus: float = -1.0,
        intrinsics: str = "",
        reconnect_s: float = 30.0,
        sysfs: str = str(SYSFS),
    ) -> None:
        if width <= 0 or height <= 0 or fps <= 0:
            raise ConfigError(
                f"camera.v4l2: width, height and fps must be > 0 ({width}x{height} @ {fps})"
            )
        if exposure_s < 0 or reconnect_s < 0 or buffer_size < 1:
            raise ConfigError(
                "camera.v4l2: exposure_s and reconnect_s must be ≥ 0, buffer_size ≥ 1"
            )
        self.spec = device
        self.fourcc = fourcc
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.buffer_size = buffer_size
        self.exposure_s = exposure_s
        self.gain = gain
        self.focus = focus
        self.reconnect_s = reconnect_s
        self.sysfs = sysfs
        self._intrinsics_file = intrinsics
        self._ctx_intrinsics = getattr(ctx, "intrinsics", None)
        self.device: VideoDevice | None = None
        self.path = ""
        self.intrinsics: Intrinsics | None = None
        self.intrinsics_source = ""
        self.actual: dict[str, Any] = {}
        self._cap: Any = None
        self._index = 0
        self.disconnects = 0
        self.reconnects = 0

    @property
    def camera_key(self) -> str:
        """The key its intrinsics are stored under (:mod:`edge.camera_store`)."""
        return self.device.key if self.device is not None else ""

    # -- opening ------------------------------------------------------------------------

    def _resolve(self) -> str:
        devices = list_devices(self.sysfs)
        self.device = find_device(self.spec, devices)
        if self.device is not None:
            return self.device.path
        spec = str(self.spec)
        if spec.isdigit():
            return f"/dev/video{spec}"
        if spec.startswith("/"):
            return spec
        names = ", ".join(f"{d.node} ({d.name})" for d in devices if d.capture) or "none"
        raise CameraError(f"v4l2: no camera matches {spec!r}; capture devices: {names}")

    def _open_capture(self, path: str) -> Any:
        """The OpenCV capture of ``path`` (tests hand in a stand-in for ``cv2.VideoCapture``)."""
        return cv2.VideoCapture(path, cv2.CAP_V4L2)

    def _configure(self, cap: Any) -> None:
        # V4L2 order matters: the FOURCC first, then the size, then the rate
        if self.fourcc:
            cap.set(cv2.CAP_PROP_FOURCC, fourcc_code(self.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, self.buffer_size)
        if self.exposure_s > 0:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2_EXPOSURE_MANUAL
            cap.set(cv2.CAP_PROP_EXPOSURE, self.exposure_s * 1e4)  # exposure_absolute: 100 µs
        if self.gain >= 0:
            cap.set(cv2.CAP_PROP_GAIN, self.gain)
        if self.focus >= 0:
            cap.set(cv2.CAP_PROP_AUTOFOCUS, 0)
            cap.set(cv2.CAP_PROP_FOCUS, self.focus)
        self.actual = {
            "fourcc": fourcc_name(cap.get(cv2.CAP_PROP_FOURCC)),
            "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": float(cap.get(cv2.CAP_PROP_FPS)),
        }
        want = {
            "fourcc": self.fourcc or self.actual["fourcc"],
            "width": self.width,
            "height": self.height,
        }
        got = {k: self.actual[k] for k in want}
        if got != want:
            log.warning("v4l2 %s: asked for %s, the driver gives %s", self.path, want, got)

    def _connect(self) -> None:
        cap = self._open_capture(self.path)
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            raise CameraError(f"v4l2: cannot open {self.path} (unplugged, busy or no permission?)")
        self._configure(cap)
        self._cap = cap

    def _load_intrinsics(self) -> Intrinsics | None:
        size = (self.actual.get("width") or self.width, self.actual.get("height") or self.height)
        intr: Intrinsics | None = None
        if self._intrinsics_file:
            try:
                intr = Intrinsics.load(self._intrinsics_file)
            except ValueError as exc:
                raise ConfigError(f"camera.v4l2.intrinsics: {exc}") from None
            self.intrinsics_source = self._intrinsics_file
        elif self.device is not None:
            intr = load_camera_intrinsics(self.device.key, size)
            self.intrinsics_source = f"camera store ({self.device.key})" if intr else ""
        if intr is None and self._ctx_intrinsics is not None:
            intr = self._ctx_intrinsics
            self.intrinsics_source = "session.intrinsics"
        if intr is not None and intr.size != size:
            intr = intr.scaled(*size)
        return intr

    def open(self) -> Intrinsics | None:
        self.path = self._resolve()
        self._connect()
        self.intrinsics = self._load_intrinsics()
        if self.intrinsics is None:
            log.warning(
                "v4l2 %s: no intrinsics (run `watchpose calibrate-camera --camera v4l2 "
                "--set camera.v4l2.device=%s`)",
                self.path,
                self.spec,
            )
        return self.intrinsics

    # -- frames -------------------------------------------------------------------------

    def _timestamp(self, cap: Any) -> int:
        now = self.clock_ns()
        t = now
        pos = cap.get(cv2.CAP_PROP_POS_MSEC)
        if pos and abs(pos * 1e6 - now) < 1e9:
            t = round(pos * 1e6)  # the driver's buffer time, on CLOCK_MONOTONIC
        if self.exposure_s > 0:
            t -= round(self.exposure_s * 0.5e9)
        return t

    def _reconnect(self, why: str) -> None:
        self.disconnects += 1
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        if self.reconnect_s <= 0:
            raise CameraError(f"v4l2 {self.path}: {why}")
        log.warning("v4l2 %s: %s; reconnecting for up to %g s", self.path, why, self.reconnect_s)
        deadline = time.monotonic() + self.reconnect_s
        wait = RETRY_FIRST_S
        last = why
        while time.monotonic() < deadline:
            time.sleep(min(wait, max(0.0, deadline - time.monotonic())))
            wait = min(RETRY_MAX_S, wait * 2)
            try:
                if os.path.isabs(self.path) and self.device is not None:
                    # a re-plugged camera may come back as another /dev/videoN
                    found = find_device(self.device.key, list_devices(self.sysfs))
                    if found is not None:
                        self.path = found.path
                self._connect()
            except CameraError as exc:
                last = str(exc)
                continue
            self.reconnects += 1
            log.warning("v4l2 %s: reconnected", self.path)
            return
        raise CameraError(f"v4l2 {self.path}: gone for {self.reconnect_s:g} s ({last})")

    def read(self) -> Frame | None:
        while True:
            cap = self._cap
            if cap is None:
                raise CameraError("v4l2: read() before open()")
            try:
                ok, img = cap.read()
            except cv2.error as exc:
                ok, img = False, None
                why = f"read raised {exc}"
            else:
                why = "read failed (unplugged?)"
            if ok and img is not None and img.size:
                break
            self._reconnect(why)
        if img.ndim == 2 or img.shape[2] == 1:
            img = np.ascontiguousarray(img.reshape(img.shape[0], img.shape[1]))
        i = self._index
        self._index += 1
        intr = self.intrinsics
        if intr is not None and (img.shape[1], img.shape[0]) != intr.size:
            intr = intr.scaled(img.shape[1], img.shape[0])
        return Frame(
            image=img,
            t_ns=self._timestamp(cap),
            intrinsics=intr,
            source=f"v4l2:{Path(self.path).name}",
            index=i,
            exposure_s=self.exposure_s or None,
        )

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def probe_devices(sysfs: str | Path = SYSFS) -> list[dict[str, Any]]:
    """The capture nodes on this machine, for ``watchpose doctor``: device, name, key,
    formats (``VIDIOC_ENUM_FMT``, when the node can be opened)."""
    from plugins.v4l2.formats import list_formats

    out = []
    for d in list_devices(sysfs):
        if not d.capture:
            continue
        fmts = ", ".join(f for f, _ in list_formats(d.path)) or "formats: node not readable"
        out.append(
            {
                "device": d.path,
                "detail": f"{d.name}, {d.key}, {fmts}",
                "key": d.key,
                "select": f"--set camera.v4l2.device={d.node[5:]}",
            }
        )
    return out
