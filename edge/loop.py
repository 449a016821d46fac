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

from edge.config import Config
from edge.errors import CameraError, ConfigError, SessionAbort
from edge.registry import PluginContext, PluginHost, validate_options
from edge.rig import Rig
from edge.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import Frame, Intrinsics, NavigationHint, Tracking

log = logging.getLogger("watchpose.loop")

# A tracker that fails this many frames in a row ends the session (it cannot recover).
MAX_TRACKER_FAILURES = 10
# A sink that fails this many calls in a row is disabled for the rest of the session.
MAX_SINK_FAILURES = 3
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


@dataclass
class SessionParts:
    """Everything a session runs, built and validated before any device opens."""

    camera_name: str
    camera: Any
    tracker_name: str
    tracker: Any
    sinks: dict[str, Any]
    rig: Rig | None
    ctx: PluginContext


def build_parts(host: PluginHost, config: Config) -> SessionParts:
    """Resolve and construct the camera, tracker and sinks named in the config.

    Every plugin name and option is checked first, so a typo fails before a device opens.
    """
    s = config.session
    names = [("camera", s.camera)]
    if s.tracker:
        names.append(("tracker", s.tracker))
    names += [("sink", n) for n in s.sinks]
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
    return SessionParts(s.camera, camera, s.tracker, tracker, sinks, rig, ctx)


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
