"""Protocols that plugin objects follow. Duck-typed: a plugin need not import this module.

Units and frames are those of :mod:`edge.types`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

    from edge.host.control import Command
    from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
    from edge.rig import RigElement
    from edge.types import (
        Alert,
        Frame,
        ImuSample,
        Intrinsics,
        ObjectInfo,
        PoseEstimate,
        Sample,
        Tracking,
    )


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
class KnowsItsMarker(Protocol):
    """A camera that knows which marker rig it sees (a simulator prints its own), and so
    which tracker plugin follows it. A session given no tracker (``watchpose collect``
    without ``--tracker``) takes that one; with any other camera it must be named."""

    @property
    def preferred_tracker(self) -> str:
        """The tracker plugin's name (``"aruco"`` …) for the rig in view; "" if unknown."""


@runtime_checkable
class KnowsItsLength(Protocol):
    """A camera that knows how many frames its stream holds (a recording, a simulator's
    finite trajectory): the status line counts against it."""

    def frame_count(self) -> int | None:
        """Frames the stream will deliver once opened; None when endless or unknown."""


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

    ``on_frame`` and ``on_sample`` may return alerts (disk low …): the loop fires them as
    ``watchpose_warning_raised`` on the processing thread, like every other event hook, so
    a sink never fires hooks itself.

    Optional: ``drop_frames = False`` gives the sink every frame (the loop waits when its
    queue is full: a lossless recorder); ``wants_overlay = False`` says it does not use
    ``result.overlay`` (the loop then draws none for it). A sink with ``on_imu(sample)``
    (:class:`ImuSink`) receives every IMU sample of the session's
    motion source (:class:`edge.host.motion_feed.MotionTap`), on the motion feed's thread —
    a recorder stores them; keep it cheap and thread-safe. A sink that writes files may
    count them in ``bytes_written`` (int, read from the processing thread): the status
    line shows the disk used and the estimate for the whole session.
    """

    wants_frames: bool

    def open(self, info: SessionInfo) -> None: ...

    def on_frame(self, frame: Frame, result: FrameResult) -> list[Alert] | None: ...

    def on_sample(self, sample: Sample, frame: Frame) -> list[Alert] | None: ...

    def close(self, summary: SessionSummary) -> None: ...


@runtime_checkable
class ImuSink(Protocol):
    """A sink that records the session's IMU samples (the MCAP recorder): ``on_imu`` gets
    every sample of the motion source, on the motion feed's thread (keep it cheap and
    thread-safe)."""

    def on_imu(self, sample: ImuSample) -> None: ...


@runtime_checkable
class PoseEstimator(Protocol):
    """Localizes the camera from the image alone, for one or more objects.

    The localization processor calls, and only calls: :meth:`objects` and
    :meth:`object_info` (which objects, in which frame, marked by which rigs),
    :meth:`select_for_rig` each frame with the rig the tracker sees (None: no marker in
    view), :meth:`estimate` each frame for the selected object, :meth:`close` once at the
    end. ``estimate`` never raises for a frame it cannot localize: it returns a
    :class:`~edge.types.PoseEstimate` with ``source "none"``. Options are the factory's
    keyword parameters (``[estimator.NAME]``), checked before any frame.
    """

    def objects(self) -> list[str]:
        """The object ids this estimator localizes (at least one)."""

    def object_info(self, object_id: str) -> ObjectInfo:
        """The pose frame, rigs, object calibration and rig of ``object_id``."""

    def select_for_rig(self, rig_name: str | None) -> str:
        """The object to localize now: the one whose rig ``rig_name`` is in view if the
        estimator has it, else the current one (the first at the start)."""

    def estimate(self, frame: Frame, object_id: str) -> PoseEstimate:
        """The camera pose of ``frame`` for ``object_id``, in that object's model frame."""

    def close(self) -> None:
        """Release models and threads; safe to call twice."""


class MotionSource(Protocol):
    """IMU or gimbal samples, camera frame, on a monotonic ns clock.

    ``open`` and ``read`` raise :class:`edge.errors.MotionSourceError` when the device
    fails (unplugged port, protocol gone); the session then carries on without it. A
    source may also be :class:`ReportsConnection` (its connection alerts) and
    :class:`FollowsFrames` (paced by a non-live camera's frames).
    """

    def open(self) -> None: ...

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """Next sample, or None if none arrived within ``timeout_s``."""

    def close(self) -> None: ...


@runtime_checkable
class ReportsConnection(Protocol):
    """A motion source that reports its connection (lost, back, failed) as alerts, taken
    after each read and handed to the motion sink's :meth:`NotesAlerts.note`."""

    def take_alerts(self) -> list[Alert]: ...


@runtime_checkable
class FollowsFrames(Protocol):
    """A motion source that is paced by the session's frames (a simulated or replayed
    IMU with a non-live camera): ``follow(clock)`` with the loop's frame clock (ns of the
    frame being processed, None before the first)."""

    def follow(self, clock: Callable[[], int | None]) -> None: ...


class MotionSink(Protocol):
    """Where the loop's motion feed puts a motion source's samples (the collection's
    motion monitor is one). ``focal_px`` (pixels) and ``exposure_s`` (seconds) follow the
    frames: the loop sets them from each frame's intrinsics and exposure."""

    focal_px: float
    exposure_s: float

    def push(self, sample: ImuSample) -> None:
        """Add one sample (called from the feed's thread; must be thread-safe)."""


@runtime_checkable
class NotesAlerts(Protocol):
    """A motion sink that shows the motion source's connection alerts (the collection's
    motion monitor raises them as the session's warnings)."""

    def note(self, alert: Alert) -> None: ...


class Processor(Protocol):
    """Per-frame logic between tracking and the sinks (collection, localization).

    The loop calls :meth:`process` for every frame, :meth:`draw_overlay` only when a sink
    will take the frame, :meth:`apply` between frames for each command of the session's
    control channel, :meth:`status` for the status line and :meth:`summary_extra` once at
    the end. ``motion_monitor`` is where the session's motion source feeds (None: the
    processor takes no IMU); ``keeps_samples`` says whether it turns frames into samples
    (a collection does, a localization does not: its status line shows no "kept").
    """

    keeps_samples: bool

    @property
    def motion_monitor(self) -> MotionSink | None: ...

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult: ...

    def draw_overlay(self, frame: Frame, result: FrameResult) -> np.ndarray | None: ...

    def apply(self, command: Command) -> str:
        """Carry out a command (pause, set λ …); return what was done, in words, or raise
        :class:`edge.host.control.CommandRefused` naming why not."""

    def status(self) -> str:
        """The processor's part of the status line (coverage per shell …), cheap."""

    def summary_extra(self) -> dict[str, object]:
        """What the session summary adds under ``extra``."""


class MarkerFamily(Protocol):
    """A kind of printable marker. ``name`` is the part of a rig element's ``family``
    before the first colon (``"aruco"`` in ``"aruco:DICT_4X4_50"``)."""

    name: str

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        """The element's printed square, uint8 grey, ``round(size_m · px_per_m)`` pixels
        on a side, edge to edge (no quiet zone). Nested children are drawn separately."""


@runtime_checkable
class ReferencePointSource(Protocol):
    """A camera that plays the person of ``watchpose calibrate-object``: it knows where the
    object's reference points appear in its own frames (a simulator's ground truth) and
    clicks them itself, so that the object calibration runs unattended and can be checked
    against the truth.

    ``calibrate-object`` uses it when ``clicks_reference_points`` is True (the simulator
    sets it through its own flag); otherwise a person types the clicks. For every frame it
    first takes the marker pose (the tracker's, else :meth:`marker_pose_truth`), then asks
    :meth:`click_reference_points`; a frame that gets clicks becomes a view, until enough
    views are found. Poses are ``T_a←b`` as ``(R 3×3, t (3,))`` with ``X_a = R·X_b + t``
    (metres); pixels are distorted, as seen, in OpenCV's convention.
    """

    clicks_reference_points: bool
    #: the reference points that fix the object frame: (origin, x-axis point, plane point),
    #: the defaults of ``--origin``, ``--x-point`` and ``--plane-point``
    object_frame_points: tuple[str, str, str]
    #: how reports name the truth the result is checked against, e.g. "the simulator's truth"
    truth_name: str

    def marker_pose_truth(self, frame: Frame) -> tuple[np.ndarray, np.ndarray] | None:
        """``T_cam←MCS`` of the marker in ``frame`` as the source knows it (used without a
        tracker); None if unknown."""

    def click_reference_points(self, frame: Frame) -> dict[str, tuple[float, float]] | None:
        """The pixel ``(u, v)`` of every reference point a person would click in ``frame``
        (by name), or None to pass the frame over. The source may keep state: a clicked
        frame is used as a view, so it can keep views apart."""

    def object_frame_truth(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The true ``T_MCS←object`` to check the calibration against; None if unknown."""
