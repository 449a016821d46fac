"""The frame loop: camera → tracker → processor → event hooks → sinks, at camera rate.

Threads and queues::

    capture thread ──frames──▶ [bounded FrameQueue] ──▶ processing (caller's thread)
                                                         │ control commands (between frames)
                                                         │ tracker.track, processor.process,
                                                         │ event hooks (also sinks' alerts)
                                                         ├──▶ [SinkRunner queue] ──▶ sink thread
                                                         └──▶ [SinkRunner queue] ──▶ sink thread

* The capture queue is bounded (:mod:`edge.host.queues`). A *live* camera
  (``camera.live``) never waits: when the queue is full the oldest frame is dropped and
  counted. A file or simulated source waits instead (back-pressure), so nothing is dropped.
* Every sink has its own thread (:mod:`edge.host.sinks`). Frames to a slow sink are
  dropped oldest-first and counted per sink; kept samples are never dropped — the loop
  waits for the sink. Alerts a sink returns are fired here, on the processing thread.
* Commands (:mod:`edge.host.control`: pause, resume, stop, reset a shell, set λ or ρ) are
  applied between frames, acknowledged and logged.
* A motion source (``session.motion_source``, an IMU) is read on its own thread
  (:mod:`edge.host.motion_feed`) into the processor's ``motion_monitor``. A source that
  fails (unplugged serial port) is logged once and the session carries on without IMU.
  With a camera that is not live (simulator, files), a source that offers
  ``follow(clock)`` is paced to the captured frames' clock, and each frame waits (at most
  :data:`MOTION_WAIT_S`) until the IMU has reached the end of its exposure.
* The session ends at end of stream, at ``max_frames`` / ``duration_s``, on a ``stop``
  command, on Ctrl-C, or when a sink raises :class:`SessionAbort`. Queued frames are
  processed on a normal end and counted as dropped on an interrupt, so
  ``captured == processed + dropped`` always.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
import uuid
from collections.abc import Callable

import numpy as np

from edge.errors import CameraError, ConfigError
from edge.host.config import Config
from edge.host.control import Command, CommandRefused, ControlChannel
from edge.host.held_logs import info_held_until_success
from edge.host.interfaces import FollowsFrames, KnowsItsLength, MotionSink, Processor
from edge.host.motion_feed import MotionFeed
from edge.host.parts import SessionParts
from edge.host.queues import END, FrameQueue
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.host.sinks import SinkRunner
from edge.types import Frame, Intrinsics, NavigationHint, Tracking

log = logging.getLogger("watchpose.loop")

# A tracker that fails this many frames in a row ends the session (it cannot recover).
MAX_TRACKER_FAILURES = 10
# With a camera that is not live, a frame waits at most this long (s) for the IMU to reach
# its exposure end; after MOTION_WAIT_GIVE_UP such waits in a row time out (the IMU is on
# another clock or has stopped), frames no longer wait.
MOTION_WAIT_S = 1.0
MOTION_WAIT_GIVE_UP = 3
# At the end of a session the capture thread gets this long (s) to finish its current
# read before the camera is closed under it.
CAPTURE_JOIN_S = 2.0


class TrackingOnly:
    """The processor when no collection logic runs: passes the tracking through. Also a
    base class for processors that do not need every part of the protocol."""

    keeps_samples = False

    @property
    def motion_monitor(self) -> MotionSink | None:
        return None

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        return FrameResult(tracking=tracking)

    def draw_overlay(self, frame: Frame, result: FrameResult) -> np.ndarray | None:
        return None

    def apply(self, command: Command) -> str:
        raise CommandRefused(f"{command.name}: this session has no collection to control")

    def status(self) -> str:
        return ""

    def summary_extra(self) -> dict[str, object]:
        return {}


class Session:
    """One run of the frame loop. Build the parts with
    :func:`edge.host.parts.build_parts`, then :meth:`run`. :attr:`control` takes commands
    from any thread while it runs."""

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
        self.control = ControlChannel()
        parts.ctx.control = self.control  # sinks (the live view) send commands through it
        self.processor: Processor = TrackingOnly()
        self.runners: list[SinkRunner] = []
        self.info: SessionInfo | None = None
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
        self._motion_waits_failed = 0
        self._motion_pacing = False
        self._tracker_failures = 0
        self._fitted: dict[tuple[int, int], Intrinsics] = {}  # session intrinsics per size
        #: True when Ctrl-C (or SIGTERM, which the CLI turns into one) ended the session
        self.interrupted = False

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

    def _apply(self, command: Command) -> str:
        """One command, on the processing thread: the host's own, or the processor's."""
        if command.name == "stop":
            self.stop(f"stopped by command{f' from {command.source}' if command.source else ''}")
            return "stopping after the queued frames"
        return self.processor.apply(command)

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
        """Open the parts, run to the end, close everything (nothing queued is lost).

        A part that fails to open — the camera, the processor (it may refuse the session,
        e.g. a camera without intrinsics) or a sink (a dataset folder that is taken) —
        ends the run before the capture thread starts: what was opened is closed again
        and the error propagates. The INFO lines of the opening (and the parts' ``notes``)
        come out only once every part has opened, so a refusal is the one line the CLI
        prints (:func:`edge.host.held_logs.info_held_until_success`)."""
        runners: list[SinkRunner] = []
        self.runners = runners  # what the session's sinks have queued, for status views
        try:
            with info_held_until_success():
                for note in self.parts.notes:  # what was chosen for the user, first
                    log.info("%s", note)
                info, intrinsics = self._open(runners)
        except BaseException as exc:
            self._close_unstarted(runners, exc)
            raise
        return self._run_opened(info, intrinsics, runners)

    def _open(self, runners: list[SinkRunner]) -> tuple[SessionInfo, Intrinsics | None]:
        """Open the camera, build the processor, start the motion feed and open every
        sink (each opened one is appended to ``runners``)."""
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
            motion_source=parts.motion_source_name or None,
        )
        self.info = info
        if self.processor_factory is not None:
            self.processor = self.processor_factory(info)
        self.summary.keeps_samples = self.processor.keeps_samples
        self._start_motion(intrinsics, self.processor)
        for name, sink in parts.sinks.items():
            runner = SinkRunner(name, sink, s.sink_queue_size, self._abort)
            runner.start(info)
            runners.append(runner)
        return info, intrinsics

    def _close_unstarted(self, runners: list[SinkRunner], exc: BaseException) -> None:
        """Close what :meth:`_open` opened before it failed with ``exc`` (no frame was
        captured, no session hook fired)."""
        self.summary.end_reason = f"not started: {exc}"
        if self.motion_feed is not None:
            self.motion_feed.stop()
        for runner in runners:
            runner.finish(self.summary)
        self._close_devices()

    def _close_devices(self) -> None:
        """Close the camera and the tracker; a failure to close is logged, not raised."""
        parts = self.parts
        try:
            parts.camera.close()
        except Exception as exc:
            log.error("camera %r raised while closing: %s", parts.camera_name, exc)
        if parts.tracker is not None:
            try:
                parts.tracker.close()
            except Exception as exc:
                log.error("tracker %r raised while closing: %s", parts.tracker_name, exc)

    def _join_capture(self, capture: threading.Thread) -> None:
        """Wait for the capture thread to leave ``camera.read()`` before the camera is
        closed: closing a device while a read is under way may crash its driver (OpenCV's
        ``VideoCapture.release`` during ``read`` segfaults). The queue is closed already,
        so the thread ends after its current read; a read that blocks longer than
        :data:`CAPTURE_JOIN_S` (a stalled device) is left to the camera's ``close``."""
        if capture.ident is None:
            return
        capture.join(timeout=CAPTURE_JOIN_S)
        if capture.is_alive():
            log.warning(
                "camera %r: read() still blocked after %g s; closing the camera under it",
                self.parts.camera_name,
                CAPTURE_JOIN_S,
            )

    def _run_opened(
        self, info: SessionInfo, intrinsics: Intrinsics | None, runners: list[SinkRunner]
    ) -> SessionSummary:
        s = self.config.session
        processor = self.processor
        queue = FrameQueue(
            s.queue_size, drop_oldest=bool(getattr(self.parts.camera, "live", False))
        )
        self._queue = queue
        capture = threading.Thread(target=self._capture, args=(queue,), name="capture", daemon=True)
        t0 = time.monotonic()
        try:
            self.host.fire("watchpose_session_started", info=info)
            capture.start()
            self._process_until_end(queue, processor, runners, intrinsics, t0)
        except KeyboardInterrupt:
            self.interrupted = True
            self.stop("interrupted (Ctrl-C)", drain=False)
        finally:
            self._stop.set()
            rest = queue.close()
            self._join_capture(capture)
            self.summary.dropped += len(rest) + queue.dropped
            self._close_devices()
            capture.join(timeout=1.0)
            if self.motion_feed is not None:
                self.motion_feed.stop()
                self.summary.extra["motion"] = self.motion_feed.summary()
            self.summary.end_reason = self._abort_reason or (
                "interrupted" if self.interrupted else "stopped"
            )
            self.summary.duration_s = time.monotonic() - t0
            self.summary.extra.update(processor.summary_extra())
            if self.control.acks:
                self.summary.extra["commands"] = [
                    {"command": a.command.name, "ok": a.ok, "frame": a.frame}
                    for a in self.control.acks
                ]
            for runner in runners:
                runner.finish(self.summary)
                self._fire_alerts(runner)
                self.summary.sink_frames_dropped[runner.name] = runner.frames_dropped
                if runner.samples_lost:
                    self.summary.sink_samples_stored[runner.name] = runner.samples_taken
                if runner.errors:
                    self.summary.plugin_errors[f"sink:{runner.name}"] = runner.errors
            for name, n in self.host.error_counts.items():
                self.summary.plugin_errors[name] = n
            self.host.fire("watchpose_session_stopped", summary=self.summary)
        return self.summary

    def _fire_alerts(self, runner: SinkRunner) -> None:
        for alert in runner.take_alerts():
            self.host.fire("watchpose_warning_raised", alert=alert)

    def _start_motion(self, intrinsics: Intrinsics | None, processor: Processor) -> None:
        """Open the motion source (after the camera) and feed the processor's monitor."""
        parts = self.parts
        if parts.motion_source is None:
            return
        monitor = processor.motion_monitor
        if monitor is None:
            log.warning(
                "motion source %r is not used: this session's processor takes no IMU",
                parts.motion_source_name,
            )
            return
        if intrinsics is not None:
            monitor.focal_px = float(intrinsics.fx)
        live = bool(getattr(parts.camera, "live", False))
        if not live and isinstance(parts.motion_source, FollowsFrames):
            parts.motion_source.follow(self.frame_clock)
        self._motion_pacing = not live
        feed = MotionFeed(parts.motion_source_name, parts.motion_source, monitor)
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

    def _track(self, frame: Frame) -> Tracking | None:
        """The tracker's result for ``frame`` (an empty one without a tracker or when it
        raised); None when it failed too often in a row and the session is ending."""
        tracker = self.parts.tracker
        if tracker is None:
            return Tracking()
        try:
            tracking = tracker.track(frame)
            self._tracker_failures = 0
            return tracking
        except Exception as exc:
            self._tracker_failures += 1
            name = self.parts.tracker_name
            key = f"tracker:{name}"
            self.summary.plugin_errors[key] = self.summary.plugin_errors.get(key, 0) + 1
            log.error(
                "tracker %r raised on frame %d: %s: %s",
                name,
                frame.index,
                type(exc).__name__,
                exc,
            )
            if self._tracker_failures >= MAX_TRACKER_FAILURES:
                self._abort(
                    f"tracker '{name}' failed {self._tracker_failures} frames in a row: {exc}"
                )
                return None
            return Tracking()

    def _process_until_end(
        self,
        queue: FrameQueue,
        processor: Processor,
        runners: list[SinkRunner],
        intrinsics: Intrinsics | None,
        t0: float,
    ) -> None:
        s = self.config.session
        host = self.host
        frame_sinks = [r for r in runners if r.wants_frames]
        self._tracker_failures = 0
        debug = log.isEnabledFor(logging.DEBUG)  # one line per frame with --log-level debug
        next_status = time.monotonic() + s.status_interval_s
        while True:
            self.control.drain(self._apply, self.summary.processed)
            if self._hard_stop.is_set():
                return
            item = queue.get(timeout=0.2)
            if item is None:
                continue
            if item is END:
                return
            frame: Frame = item
            if frame.intrinsics is None and intrinsics is not None:
                frame.intrinsics = self._fit_intrinsics(intrinsics, frame)
            self._motion_before(frame)
            tracking = self._track(frame)
            if tracking is None:
                self.summary.dropped += 1  # this frame was not processed
                return
            self.summary.processed += 1
            if tracking.tracked:
                self.summary.tracked += 1
            host.fire("watchpose_frame_tracked", frame=frame, tracking=tracking)
            result = processor.process(frame, tracking)
            self.last_result = result
            if debug:
                log.debug("%s", _frame_words(frame, tracking, result))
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
                if any(r.can_take_frame() for r in frame_sinks):
                    result.overlay = processor.draw_overlay(frame, result)
                for runner in frame_sinks:
                    runner.offer_frame(frame, result)
            for runner in runners:
                self._fire_alerts(runner)
            now = time.monotonic()
            if now >= next_status:
                next_status = now + s.status_interval_s
                log.info("%s", self.status_line(now - t0))

    def _fit_intrinsics(self, intrinsics: Intrinsics, frame: Frame) -> Intrinsics:
        """The session's intrinsics (``--intrinsics FILE``, for a camera without its own)
        for ``frame``'s size: as they are, scaled to a frame of the same aspect ratio
        (logged once per size), or one :class:`ConfigError` (exit 2) for another aspect
        ratio — a pose from a camera matrix of another image shape would be wrong without
        a word."""
        h, w = frame.image.shape[:2]
        if (w, h) == intrinsics.size:
            return intrinsics
        fitted = self._fitted.get((w, h))
        if fitted is None:
            iw, ih = intrinsics.size
            if abs(w * ih - h * iw) > 0.01 * w * ih:
                raise ConfigError(
                    f"the intrinsics are for {iw}×{ih} images, camera "
                    f"'{self.parts.camera_name}' gives {w}×{h} (another aspect ratio): pass "
                    f"--intrinsics FILE calibrated at {w}×{h}"
                )
            fitted = self._fitted[(w, h)] = intrinsics.scaled(w, h)
            log.info("intrinsics of %d×%d scaled to the camera's %d×%d frames", iw, ih, w, h)
        return fitted

    def status_line(self, elapsed_s: float) -> str:
        """The periodic status line: frames (of the total, with an ETA, when
        ``max_frames`` / ``duration_s`` is set), counts, the disk the sinks have used
        and will use, the most common rejection and the processor's part."""
        m = self.summary
        s = self.config.session
        fps = m.processed / elapsed_s if elapsed_s > 0 else 0.0
        dropped = m.dropped + (self._queue.dropped if self._queue else 0)
        progress, eta = self._progress(elapsed_s, fps)
        total = self._frames_expected()
        counted = f"{m.processed}/{total}" if total else f"{m.processed}"
        timing = f"{fps:.1f} fps" + (f", ETA {_duration_words(eta)}" if eta is not None else "")
        line = f"frames {counted} ({timing}), tracked {m.tracked}"
        if self.processor.keeps_samples:
            line += f", kept {m.accepted}, dropped {dropped}"
        elif dropped:
            line += f", dropped {dropped}"
        if s.duration_s:
            line += f", {elapsed_s:.0f}/{s.duration_s:g} s"
        disk = self._disk_words(elapsed_s, progress)
        if disk:
            line += ", " + disk
        if m.rejected:
            reason, n = m.rejected.most_common(1)[0]
            line += f", most rejected: {reason} ({n})"
        with contextlib.suppress(Exception):  # a status line must never end a session
            extra = self.processor.status()
            if extra:
                line += ", " + extra
        return line

    def _progress(self, elapsed_s: float, fps: float) -> tuple[float | None, float | None]:
        """Share of the session done (0 … 1) and seconds left, by the nearer of
        ``max_frames`` and ``duration_s``; (None, None) when neither is set."""
        s = self.config.session
        ends: list[tuple[float, float]] = []  # (progress, seconds left)
        total = self._frames_expected()
        if total:
            done = min(1.0, self.summary.processed / total)
            left = (total - self.summary.processed) / fps if fps > 0 else float("inf")
            ends.append((done, max(0.0, left)))
        if s.duration_s:
            ends.append((min(1.0, elapsed_s / s.duration_s), max(0.0, s.duration_s - elapsed_s)))
        if not ends:
            return None, None
        done, left = min(ends, key=lambda e: e[1])
        return done, (left if left != float("inf") else None)

    def _frames_expected(self) -> int | None:
        """The frames this session will take: ``max_frames``, or the stream's own length
        when the camera knows it and it is shorter (None: unknown)."""
        limits = [self.config.session.max_frames] if self.config.session.max_frames else []
        camera = self.parts.camera
        if isinstance(camera, KnowsItsLength):
            with contextlib.suppress(Exception):  # a status line must never end a session
                n = camera.frame_count()
                if n:
                    limits.append(int(n))
        return min(limits) if limits else None

    def _disk_words(self, elapsed_s: float, progress: float | None) -> str:
        """What the sinks wrote so far (sinks that count it in ``bytes_written``) and the
        estimate for the whole session: by the end when its length is known, else per
        minute."""
        counts = [getattr(sink, "bytes_written", None) for sink in self.parts.sinks.values()]
        written = [int(n) for n in counts if isinstance(n, int | float)]
        if not written:
            return ""
        total = sum(written)
        text = f"disk {_megabytes(total)}"
        if progress is not None and progress > 0.01:
            text += f" (at this rate about {_megabytes(total / progress)} by the end)"
        elif progress is None and elapsed_s >= 1.0:
            text += f" ({_megabytes(total * 60.0 / elapsed_s)}/min)"
        return text


def _frame_words(frame: Frame, tracking: Tracking, result: FrameResult) -> str:
    """One frame's fate for the debug log: what was tracked and why it was (not) kept."""
    rp = tracking.rig_pose
    seen = (
        f"rig {rp.rig} from {'+'.join(rp.elements)}, {rp.reprojection_error:.2f} px"
        if rp is not None
        else f"{len(tracking.observations)} marker(s), no rig pose"
    )
    fate = "kept" if result.sample is not None else f"rejected: {result.rejected or '-'}"
    metrics = " ".join(f"{k}={v:.3g}" for k, v in result.metrics.items() if isinstance(v, float))
    return f"frame {frame.index}: {seen}; {fate}" + (f" ({metrics})" if metrics else "")


def _megabytes(n: float) -> str:
    """Bytes in words: ``"740 kB"``, ``"12 MB"``, ``"1.3 GB"`` (powers of 1000)."""
    if n < 1e6:
        return f"{n / 1e3:.0f} kB"
    if n < 1e9:
        return f"{n / 1e6:.0f} MB" if n >= 1e7 else f"{n / 1e6:.1f} MB"
    return f"{n / 1e9:.1f} GB"


def _duration_words(seconds: float) -> str:
    """A time left in words: ``"40 s"``, ``"4 min"``, ``"1 h 05 min"``."""
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes = round(seconds / 60)
    if minutes < 60:
        return f"{minutes} min"
    return f"{minutes // 60} h {minutes % 60:02d} min"


def _same_hint(a: NavigationHint, b: NavigationHint | None) -> bool:
    return (
        b is not None
        and a.shell_m == b.shell_m
        and bool(np.allclose(a.direction, b.direction, atol=1e-9))
    )
