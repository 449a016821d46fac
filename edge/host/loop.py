"""The frame loop: camera → tracker → processor → event hooks → sinks, at camera rate.

Threads and queues::

    capture thread ──frames──▶ [bounded FrameQueue] ──▶ processing (caller's thread)
                                                         │ tracker.track, processor.process,
                                                         │ event hooks
                                                         ├──▶ [SinkRunner queue] ──▶ sink thread
                                                         └──▶ [SinkRunner queue] ──▶ sink thread

* The capture queue is bounded. A *live* camera (``camera.live``) never waits: when the
  queue is full the oldest frame is dropped and counted. A file or simulated source waits
  instead (back-pressure), so nothing is dropped.
* Every sink has its own thread. Frames to a slow sink are dropped oldest-first and
  counted per sink; kept samples are never dropped — the loop waits for the sink.
* A motion source (``session.motion_source``, an IMU) is read on its own thread into a
  :class:`edge.collection.motion.MotionMonitor` (:class:`MotionFeed`), which the processor
  factory receives; its too-fast warnings are fired as alerts when they change. A source
  that fails (unplugged serial port) is logged once and the session carries on without
  IMU (the monitor goes stale and the gates fall back to pose-derived motion). With a
  camera that is not live (simulator, files), a source that offers ``follow(clock)`` is
  paced to the captured frames' clock, and each frame waits (at most
  :data:`MOTION_WAIT_S`) until the IMU has reached the end of its exposure.
* The session ends at end of stream, at ``max_frames`` / ``duration_s``, on Ctrl-C, or
  when a sink raises :class:`SessionAbort`. Queued frames are processed on a normal end
  and counted as dropped on an interrupt, so ``captured == processed + dropped`` always.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from edge.errors import CameraError, ConfigError, SessionAbort
from edge.host.config import Config
from edge.host.registry import PluginContext, PluginHost, validate_options
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.rig import Rig
from edge.types import Frame, Intrinsics, NavigationHint, Tracking

log = logging.getLogger("watchpose.loop")

# A tracker that fails this many frames in a row ends the session (it cannot recover).
MAX_TRACKER_FAILURES = 10
# A sink that fails this many calls in a row is disabled for the rest of the session.
MAX_SINK_FAILURES = 3
# With a camera that is not live, a frame waits at most this long (s) for the IMU to reach
# its exposure end; after MOTION_WAIT_GIVE_UP such waits in a row time out (the IMU is on
# another clock or has stopped), frames no longer wait.
MOTION_WAIT_S = 1.0
MOTION_WAIT_GIVE_UP = 3
_END = object()


class Processor(Protocol):
    """Per-frame logic between tracking and sinks (the collection session is one)."""

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult: ...


class TrackingOnly:
    """The processor when no collection logic runs: passes the tracking through."""

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        return FrameResult(tracking=tracking)


class FrameQueue:
    """Bounded FIFO between the capture thread and processing, with an explicit policy.

    ``drop_oldest=True``: ``put`` never blocks; a full queue loses its oldest frame
    (counted in :attr:`dropped`). ``drop_oldest=False``: ``put`` waits for room.
    """

    def __init__(self, maxsize: int, drop_oldest: bool) -> None:
        self.maxsize = max(1, maxsize)
        self.drop_oldest = drop_oldest
        self._items: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.dropped = 0

    def put(self, item: Any) -> bool:
        """Queue ``item``; False if the queue was closed (the consumer is gone)."""
        with self._cond:
            while not self.drop_oldest and len(self._items) >= self.maxsize and not self._closed:
                self._cond.wait(0.1)
            if self._closed:
                return False
            if len(self._items) >= self.maxsize:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify_all()
            return True

    def put_end(self) -> None:
        """Mark the end of the stream (never dropped, never blocks)."""
        with self._cond:
            self._items.append(_END)
            self._cond.notify_all()

    def get(self, timeout: float) -> Any:
        """Next item, or None after ``timeout`` seconds."""
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            if not self._items:
                return None
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def close(self) -> list[Any]:
        """Stop accepting; return what was still queued (without the end marker)."""
        with self._cond:
            self._closed = True
            rest = [i for i in self._items if i is not _END]
            self._items.clear()
            self._cond.notify_all()
            return rest


class SinkRunner:
    """Runs one sink on its own thread behind a bounded queue."""

    def __init__(self, name: str, sink: Any, maxsize: int, on_abort: Callable[[str], None]):
        self.name = name
        self.sink = sink
        self.wants_frames = bool(getattr(sink, "wants_frames", False))
        self.maxsize = max(1, maxsize)
        self._items: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._on_abort = on_abort
        self.frames_dropped = 0
        self.errors = 0
        self._consecutive = 0
        self.disabled = False
        self._thread = threading.Thread(target=self._run, name=f"sink-{name}", daemon=True)

    def start(self, info: SessionInfo) -> None:
        self.sink.open(info)
        self._thread.start()

    def can_take_frame(self) -> bool:
        """True when a frame offered now would not push out an older one."""
        return self.wants_frames and not self.disabled and len(self._items) < self.maxsize

    def offer_frame(self, frame: Frame, result: FrameResult) -> None:
        if not self.wants_frames or self.disabled:
            return
        with self._cond:
            if len(self._items) >= self.maxsize:
                # drop the oldest *frame*; samples in the queue are never dropped
                for i, item in enumerate(self._items):
                    if item[0] == "frame":
                        del self._items[i]
                        self.frames_dropped += 1
                        break
                else:
                    self.frames_dropped += 1
                    return
            self._items.append(("frame", frame, result))
            self._cond.notify_all()

    def put_sample(self, sample: Any, frame: Frame) -> None:
        """Queue a kept sample; waits while the queue is full of samples (never drops)."""
        if self.disabled:
            return
        with self._cond:
            while (
                sum(1 for i in self._items if i[0] == "sample") >= self.maxsize
                and not self.disabled
            ):
                self._cond.wait(0.1)
            self._items.append(("sample", sample, frame))
            self._cond.notify_all()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items:
                    self._cond.wait()
                item = self._items.popleft()
                self._cond.notify_all()
            if item[0] == "end":
                return
            if self.disabled:
                continue
            try:
                if item[0] == "frame":
                    self.sink.on_frame(item[1], item[2])
                else:
                    self.sink.on_sample(item[1], item[2])
                self._consecutive = 0
            except SessionAbort as exc:
                log.error("sink %r stopped the session: %s", self.name, exc)
                self._on_abort(f"sink '{self.name}': {exc}")
                self.disabled = True
            except Exception as exc:
                self.errors += 1
                self._consecutive += 1
                log.exception("sink %r raised %s: %s", self.name, type(exc).__name__, exc)
                if self._consecutive >= MAX_SINK_FAILURES:
                    log.error(
                        "sink %r failed %d times in a row; disabled", self.name, self._consecutive
                    )
                    self.disabled = True

    def finish(self, summary: SessionSummary) -> None:
        """Flush everything queued, then close the sink."""
        with self._cond:
            self._items.append(("end",))
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()
        try:
            self.sink.close(summary)
        except Exception as exc:
            self.errors += 1
            log.exception("sink %r raised while closing: %s", self.name, exc)


class MotionFeed:
    """Reads a motion source on its own thread and pushes its samples into ``monitor``.

    :meth:`start` opens the source; a failure to open or to read (``CameraError`` from an
    unplugged WT901, or anything a backend raises) is logged once, kept in :attr:`error`
    and ends the feed: the monitor receives no more samples and goes stale, and the
    session carries on. :attr:`samples` counts the samples pushed; :attr:`latest_t_ns` is
    the newest one's time (ns, the source's clock).
    """

    def __init__(self, name: str, source: Any, monitor: Any) -> None:
        self.name = name
        self.source = source
        self.monitor = monitor
        self.samples = 0
        self.latest_t_ns: int | None = None
        self.error: str | None = None
        self.opened = False
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=f"motion-{name}", daemon=True)

    @property
    def alive(self) -> bool:
        """The reader thread is running (not stopped, not failed)."""
        return self._thread.is_alive()

    def start(self) -> bool:
        """Open the source and start reading; False (logged) if it could not be opened."""
        try:
            self.source.open()
        except Exception as exc:
            self._fail(f"could not open: {exc}")
            return False
        self.opened = True
        self._thread.start()
        return True

    def _fail(self, what: str) -> None:
        self.error = what
        log.error(
            "motion source %r failed: %s; continuing without IMU (motion from poses)",
            self.name,
            what,
        )
        with self._cond:
            self._cond.notify_all()

    def _run(self) -> None:
        monitor = self.monitor
        try:
            while not self._stop.is_set():
                sample = self.source.read(0.1)
                if sample is None:
                    continue
                monitor.push(sample)
                with self._cond:
                    self.samples += 1
                    self.latest_t_ns = int(sample.t_ns)
                    self._cond.notify_all()
        except Exception as exc:  # CameraError (unplugged) and anything a backend raises
            if not self._stop.is_set():
                self._fail(str(exc) or type(exc).__name__)
        finally:
            with self._cond:
                self._cond.notify_all()

    def wait_until(self, t_ns: int, timeout_s: float) -> bool:
        """Wait until a sample at or after ``t_ns`` was pushed (True), or the feed ended or
        ``timeout_s`` passed (False)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.latest_t_ns is None or self.latest_t_ns < t_ns:
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None or not self._thread.is_alive():
                    return False
                self._cond.wait(min(left, 0.05))
            return True

    def stop(self) -> None:
        """Stop the reader thread and close the source (errors while closing are logged)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=3.0)
        if self.opened:
            try:
                self.source.close()
            except Exception as exc:
                log.error("motion source %r raised while closing: %s", self.name, exc)

    def summary(self) -> dict[str, Any]:
        """What the session summary records under ``extra["motion"]``."""
        out: dict[str, Any] = {"source": self.name, "imu_samples": self.samples}
        if self.error is not None:
            out["error"] = self.error
        stats = getattr(self.source, "stats", None)
        if callable(stats):
            with contextlib.suppress(Exception):
                out["source_stats"] = dict(stats())
        return out


@dataclass
class SessionParts:
    """Everything a session runs, built and validated before any device opens.

    ``motion_monitor`` exists when a motion source is configured; hand it to the
    processor factory (``edge.collection.processor.processor_factory(..., motion_monitor=...)``).
    """

    camera_name: str
    camera: Any
    tracker_name: str
    tracker: Any
    sinks: dict[str, Any]
    rig: Rig | None
    ctx: PluginContext
    motion_source_name: str = ""
    motion_source: Any = None
    motion_monitor: Any = None


def make_motion_monitor(config: Config, intrinsics: Intrinsics | None) -> Any:
    """The motion monitor of a session: limits from ``[collect]`` when that table is
    registered (so its warnings agree with the motion gate), focal length (px) from the
    intrinsics (updated from the frames' intrinsics later), exposure (s) from
    ``collect.default_exposure_s`` until frames carry ``exposure_s``."""
    from edge.collection.motion import MotionMonitor, MotionThresholds

    coll = config.sections.get("collect")
    if coll is not None:
        th = MotionThresholds(
            max_angular_speed_rad_s=coll.max_angular_speed_rad_s,
            max_blur_px=coll.max_motion_blur_px,
            max_accel_excess_mps2=coll.max_accel_excess_mps2,
        )
        exposure = coll.default_exposure_s
    else:
        th = MotionThresholds()
        exposure = 0.01
    focal = float(intrinsics.fx) if intrinsics is not None else 1.0
    return MotionMonitor(focal, exposure, th)


def build_parts(host: PluginHost, config: Config) -> SessionParts:
    """Resolve and construct the camera, tracker and sinks named in the config.

    Every plugin name and option is checked first, so a typo fails before a device opens.
    """
    s = config.session
    names = [("camera", s.camera)]
    if s.tracker:
        names.append(("tracker", s.tracker))
    names += [("sink", n) for n in s.sinks]
    if s.motion_source:
        names.append(("motion_source", s.motion_source))
    for kind, name in names:  # fail fast, one clear line for the first problem
        validate_options(
            kind, name, host.registration(kind, name).factory, config.options(kind, name)
        )
    for kind, tables in config.plugin_options.items():
        for name in tables:
            if (kind, name) not in names and name not in host.available(kind):
                raise ConfigError(
                    f"config has options for {kind} '{name}', which is not installed; "
                    f"installed {kind}s: " + (", ".join(sorted(host.available(kind))) or "(none)")
                )
    rig = Rig.load(s.rig) if s.rig else None
    intrinsics = Intrinsics.load(s.intrinsics) if s.intrinsics else None
    out_dir = Path(s.out) if s.out else None
    ctx = PluginContext(
        host=host, config=config.to_dict(), rig=rig, out_dir=out_dir, intrinsics=intrinsics
    )
    camera = host.create("camera", s.camera, ctx, config.options("camera", s.camera))
    tracker = (
        host.create("tracker", s.tracker, ctx, config.options("tracker", s.tracker))
        if s.tracker
        else None
    )
    sinks = {n: host.create("sink", n, ctx, config.options("sink", n)) for n in s.sinks}
    motion_source = monitor = None
    if s.motion_source:
        ctx.camera = camera  # e.g. sim-imu follows the sim camera's own trajectory
        motion_source = host.create(
            "motion_source", s.motion_source, ctx, config.options("motion_source", s.motion_source)
        )
        monitor = make_motion_monitor(config, intrinsics or getattr(camera, "intrinsics", None))
    return SessionParts(
        s.camera,
        camera,
        s.tracker,
        tracker,
        sinks,
        rig,
        ctx,
        motion_source_name=s.motion_source,
        motion_source=motion_source,
        motion_monitor=monitor,
    )


class Session:
    """One run of the frame loop. Build with :func:`build_parts`, then :meth:`run`."""

    def __init__(
        self,
        host: PluginHost,
        config: Config,
        parts: SessionParts,
        processor_factory: Callable[[SessionInfo], Processor] | None = None,
        resume: bool = False,
    ) -> None:
        self.host = host
        self.config = config
        self.parts = parts
        self.processor_factory = processor_factory
        self.resume = resume
        self.summary = SessionSummary(
            session_id=time.strftime("%Y%m%d-%H%M%S-") + uuid.uuid4().hex[:6]
        )
        self._stop = threading.Event()
        self._hard_stop = threading.Event()
        self._queue: FrameQueue | None = None
        self._abort_reason: str | None = None
        self._camera_error: BaseException | None = None
        self._lock = threading.Lock()
        self._last_hint: NavigationHint | None = None
        self.last_result: FrameResult | None = None
        self.motion_feed: MotionFeed | None = None
        self._frame_t_ns: int | None = None  # newest captured frame (the frame clock)
        self._motion_codes: frozenset[str] = frozenset()
        self._motion_waits_failed = 0
        self._motion_pacing = False
        self._motion_alert_counts: collections.Counter[str] = collections.Counter()

    def frame_clock(self) -> int | None:
        """``t_ns`` of the newest captured frame (None before the first): the clock a
        motion source of a non-live camera is paced to (thread-safe)."""
        return self._frame_t_ns

    # -- control ---------------------------------------------------------------------

    def stop(self, reason: str = "stopped", drain: bool = True) -> None:
        """Ask the session to end (thread-safe).

        With ``drain`` the frames already queued are still processed; without it (a sink
        aborted, Ctrl-C) processing ends at once and queued frames count as dropped.
        """
        with self._lock:
            if self._abort_reason is None:
                self._abort_reason = reason
        if not drain:
            self._hard_stop.set()
        self._stop.set()

    def _abort(self, reason: str) -> None:
        self.stop(reason, drain=False)

    # -- capture thread --------------------------------------------------------------

    def _capture(self, queue: FrameQueue) -> None:
        s = self.config.session
        camera = self.parts.camera
        started = time.monotonic()
        try:
            while not self._stop.is_set():
                if s.max_frames and self.summary.captured >= s.max_frames:
                    self.stop(f"max_frames {s.max_frames} reached")
                    break
                if s.duration_s and time.monotonic() - started >= s.duration_s:
                    self.stop(f"duration {s.duration_s:g} s reached")
                    break
                frame = camera.read()
                if frame is None:
                    self.stop("end of stream")
                    break
                self.summary.captured += 1
                self._frame_t_ns = frame.t_ns
                if not queue.put(frame):
                    self.summary.dropped += 1
                    break
        except Exception as exc:  # CameraError and anything a backend raises
            self._camera_error = exc
            kind = "camera" if isinstance(exc, CameraError) else f"camera ({type(exc).__name__})"
            self.stop(f"{kind} '{self.parts.camera_name}' failed: {exc}")
        finally:
            queue.put_end()

    # -- main loop --------------------------------------------------------------------

    def run(self) -> SessionSummary:
        """Run to the end; always closes camera, tracker and sinks (nothing queued is lost)."""
        s = self.config.session
        parts = self.parts
        camera_intrinsics = parts.camera.open()
        intrinsics = parts.ctx.intrinsics or camera_intrinsics
        info = SessionInfo(
            session_id=self.summary.session_id,
            started_unix_s=time.time(),
            camera=parts.camera_name,
            tracker=parts.tracker_name or None,
            sinks=list(parts.sinks),
            intrinsics=intrinsics,
            rig=parts.rig or getattr(parts.tracker, "rig", None),
            out_dir=parts.ctx.out_dir,
            config=parts.ctx.config,
            resume=self.resume,
        )
        self.info = info
        self._start_motion(intrinsics)
        processor = self.processor_factory(info) if self.processor_factory else TrackingOnly()
        self.processor = processor
        runners: list[SinkRunner] = []
        queue = FrameQueue(s.queue_size, drop_oldest=bool(getattr(parts.camera, "live", False)))
        self._queue = queue
        capture = threading.Thread(target=self._capture, args=(queue,), name="capture", daemon=True)
        t0 = time.monotonic()
        interrupted = False
        try:
            for name, sink in parts.sinks.items():
                runner = SinkRunner(name, sink, s.sink_queue_size, self._abort)
                runner.start(info)
                runners.append(runner)
            self.host.fire("watchpose_session_started", info=info)
            capture.start()
            self._process_until_end(queue, processor, runners, intrinsics, t0)
        except KeyboardInterrupt:
            interrupted = True
            self.stop("interrupted (Ctrl-C)", drain=False)
        finally:
            self._stop.set()
            rest = queue.close()
            self.summary.dropped += len(rest) + queue.dropped
            try:
                parts.camera.close()
            except Exception as exc:
                log.error("camera %r raised while closing: %s", parts.camera_name, exc)
            capture.join(timeout=5.0)
            if self.motion_feed is not None:
                self.motion_feed.stop()
                motion = self.motion_feed.summary()
                motion["alerts"] = dict(self._motion_alert_counts)
                self.summary.extra["motion"] = motion
            self.summary.end_reason = self._abort_reason or (
                "interrupted" if interrupted else "stopped"
            )
            self.summary.duration_s = time.monotonic() - t0
            extra = getattr(processor, "summary_extra", None)
            if extra is not None:
                self.summary.extra.update(extra())
            for runner in runners:
                runner.finish(self.summary)
                self.summary.sink_frames_dropped[runner.name] = runner.frames_dropped
                if runner.errors:
                    self.summary.plugin_errors[f"sink:{runner.name}"] = runner.errors
            if parts.tracker is not None:
                try:
                    parts.tracker.close()
                except Exception as exc:
                    log.error("tracker %r raised while closing: %s", parts.tracker_name, exc)
            for name, n in self.host.error_counts.items():
                self.summary.plugin_errors[name] = n
            self.host.fire("watchpose_session_stopped", summary=self.summary)
        return self.summary

    def _start_motion(self, intrinsics: Intrinsics | None) -> None:
        """Open the motion source (after the camera) and start feeding the monitor."""
        parts = self.parts
        if parts.motion_source is None or parts.motion_monitor is None:
            return
        if intrinsics is not None:
            parts.motion_monitor.focal_px = float(intrinsics.fx)
        live = bool(getattr(parts.camera, "live", False))
        follow = getattr(parts.motion_source, "follow", None)
        if not live and callable(follow):
            follow(self.frame_clock)
        self._motion_pacing = not live
        feed = MotionFeed(parts.motion_source_name, parts.motion_source, parts.motion_monitor)
        self.motion_feed = feed
        feed.start()

    def _motion_before(self, frame: Frame) -> None:
        """Per frame, before tracking: the monitor's focal length and exposure follow the
        frame; with a non-live camera, wait for the IMU to reach the exposure's end."""
        feed = self.motion_feed
        if feed is None:
            return
        mon = feed.monitor
        if frame.intrinsics is not None and frame.intrinsics.fx > 0:
            mon.focal_px = float(frame.intrinsics.fx)
        if frame.exposure_s:
            mon.exposure_s = float(frame.exposure_s)
        if not self._motion_pacing or not feed.alive:
            return
        end = frame.t_ns + round(0.5 * mon.exposure_s * 1e9)
        if feed.wait_until(end, MOTION_WAIT_S):
            self._motion_waits_failed = 0
            return
        self._motion_waits_failed += 1
        if self._motion_waits_failed >= MOTION_WAIT_GIVE_UP:
            self._motion_pacing = False
            log.warning(
                "motion source %r: no IMU sample reached the frame clock within %g s "
                "%d times in a row (another clock, or the stream stopped); frames no "
                "longer wait for it",
                feed.name,
                MOTION_WAIT_S,
                MOTION_WAIT_GIVE_UP,
            )

    def _motion_alerts(self, frame: Frame, result: FrameResult) -> None:
        """Add the monitor's warnings to ``result.alerts`` when the set of codes changes
        (a warning is raised once when it starts, not on every frame it lasts)."""
        feed = self.motion_feed
        if feed is None:
            return
        depth = result.metrics.get("distance_m")
        mon = feed.monitor
        state = mon.state_at(frame.t_ns, depth_m=depth)
        alerts = mon.alerts(state=state)
        codes = frozenset(a.code for a in alerts)
        new = [a for a in alerts if a.code not in self._motion_codes]
        self._motion_codes = codes
        result.alerts.extend(new)
        for a in new:
            self._motion_alert_counts[a.code] += 1

    def _process_until_end(self, queue, processor, runners, intrinsics, t0) -> None:
        s = self.config.session
        parts = self.parts
        tracker = parts.tracker
        host = self.host
        frame_sinks = [r for r in runners if r.wants_frames]
        draw = getattr(processor, "draw_overlay", None)
        tracker_failures = 0
        next_status = time.monotonic() + s.status_interval_s
        while True:
            if self._hard_stop.is_set():
                return
            item = queue.get(timeout=0.2)
            if item is None:
                continue
            if item is _END:
                return
            frame: Frame = item
            if frame.intrinsics is None:
                frame.intrinsics = intrinsics
            self._motion_before(frame)
            if tracker is not None:
                try:
                    tracking = tracker.track(frame)
                    tracker_failures = 0
                except Exception as exc:
                    tracker_failures += 1
                    key = f"tracker:{parts.tracker_name}"
                    self.summary.plugin_errors[key] = self.summary.plugin_errors.get(key, 0) + 1
                    log.error(
                        "tracker %r raised on frame %d: %s: %s",
                        parts.tracker_name,
                        frame.index,
                        type(exc).__name__,
                        exc,
                    )
                    if tracker_failures >= MAX_TRACKER_FAILURES:
                        self._abort(
                            f"tracker '{parts.tracker_name}' failed {tracker_failures} "
                            f"frames in a row: {exc}"
                        )
                        self.summary.dropped += 1  # this frame was not processed
                        return
                    tracking = Tracking()
            else:
                tracking = Tracking()
            self.summary.processed += 1
            if tracking.tracked:
                self.summary.tracked += 1
            host.fire("watchpose_frame_tracked", frame=frame, tracking=tracking)
            result = processor.process(frame, tracking)
            self._motion_alerts(frame, result)
            self.last_result = result
            if result.rejected:
                self.summary.rejected[result.rejected] += 1
            for alert in result.alerts:
                host.fire("watchpose_warning_raised", alert=alert)
            if result.hint is not None and not _same_hint(result.hint, self._last_hint):
                self._last_hint = result.hint
                host.fire("watchpose_navigation_updated", hint=result.hint)
            if result.sample is not None:
                self.summary.accepted += 1
                host.fire("watchpose_sample_accepted", sample=result.sample)
                for runner in runners:
                    runner.put_sample(result.sample, frame)
            if frame_sinks:
                # draw the overlay only if a sink will take the frame (skippable work)
                if draw is not None and any(r.can_take_frame() for r in frame_sinks):
                    result.overlay = draw(frame, result)
                for runner in frame_sinks:
                    runner.offer_frame(frame, result)
            now = time.monotonic()
            if now >= next_status:
                next_status = now + s.status_interval_s
                log.info("%s", self.status_line(now - t0))

    def status_line(self, elapsed_s: float) -> str:
        m = self.summary
        fps = m.processed / elapsed_s if elapsed_s > 0 else 0.0
        dropped = m.dropped + (self._queue.dropped if self._queue else 0)
        line = (
            f"frames {m.processed} ({fps:.1f} fps), tracked {m.tracked}, kept {m.accepted}, "
            f"dropped {dropped}"
        )
        if m.rejected:
            reason, n = m.rejected.most_common(1)[0]
            line += f", most rejected: {reason} ({n})"
        cov = getattr(self.processor, "coverage", None)
        if cov is not None:
            with contextlib.suppress(Exception):  # a status line must never end a session
                line += ", coverage " + " ".join(
                    f"{k}:{v:.0%}" for k, v in cov().items() if isinstance(v, float)
                )
        return line


def _same_hint(a: NavigationHint, b: NavigationHint | None) -> bool:
    return (
        b is not None
        and a.shell_m == b.shell_m
        and bool(np.allclose(a.direction, b.direction, atol=1e-9))
    )
