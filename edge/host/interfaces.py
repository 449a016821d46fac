"""Protocols that plugin objects follow. Duck-typed: a plugin need not import this module.

Units and frames are those of :mod:`edge.types`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

    from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
    from edge.rig import RigElement
    from edge.types import CameraPose, Frame, ImuSample, Intrinsics, Sample, Tracking


@runtime_checkable
class Camera(Protocol):
    """A source of frames.

    ``live`` is True for real-time sources (a real camera): when processing falls behind,
    the loop drops the oldest queued frame and counts it. File and simulated sources set
    ``live = False``: the loop applies back-pressure and drops nothing.
    """

    live: bool

    def open(self) -> Intrinsics | None:
        """Start streaming; return the intrinsics if the source knows them."""

    def read(self) -> Frame | None:
        """Block until the next frame; ``None`` at end of stream.

        Raise :class:`edge.errors.CameraError` when the device fails or the data is corrupt.
        """

    def close(self) -> None:
        """Release the device; safe to call twice."""


@runtime_checkable
class Tracker(Protocol):
    """Turns a frame into marker observations and the rig pose."""

    def track(self, frame: Frame) -> Tracking:
        """Detect every marker element in ``frame``; solve the rig pose if a rig is set."""

    def close(self) -> None:
        """Free detector resources."""


class Sink(Protocol):
    """Consumes the session's output on its own thread.

    ``wants_frames`` (class attribute, default False) asks for every processed frame via
    :meth:`on_frame`; frames to a slow sink are dropped oldest-first and counted, while
    :meth:`on_sample` calls are never dropped (the loop waits instead).
    """

    wants_frames: bool

    def open(self, info: SessionInfo) -> None: ...

    def on_frame(self, frame: Frame, result: FrameResult) -> None: ...

    def on_sample(self, sample: Sample, frame: Frame) -> None: ...

    def close(self, summary: SessionSummary) -> None: ...


class PoseEstimator(Protocol):
    """Regresses the camera pose from the image alone (MCS or object frame)."""

    def estimate(self, frame: Frame) -> CameraPose: ...


class MotionSource(Protocol):
    """IMU or gimbal samples, camera frame, on a monotonic ns clock."""

    def open(self) -> None: ...

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """Next sample, or None if none arrived within ``timeout_s``."""

    def close(self) -> None: ...


class MarkerFamily(Protocol):
    """A kind of printable marker. ``name`` is the part of a rig element's ``family``
    before the first colon (``"aruco"`` in ``"aruco:DICT_4X4_50"``)."""

    name: str

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        """The element's printed square, uint8 grey, ``round(size_m · px_per_m)`` pixels
        on a side, edge to edge (no quiet zone). Nested children are drawn separately."""
