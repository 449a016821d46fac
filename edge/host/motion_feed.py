"""The motion feed: reads a motion source (IMU, gimbal) on its own thread into the
processor's motion monitor; :class:`MotionTap` also hands the samples to sinks that take
them (``on_imu``, e.g. a recorder)."""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from edge.host.interfaces import (
    FollowsFrames,
    MotionSink,
    MotionSource,
    NotesAlerts,
    ReportsConnection,
)

if TYPE_CHECKING:
    from edge.types import Alert, ImuSample

log = logging.getLogger("watchpose.loop")

# A listener (a sink's on_imu) that raises this many samples in a row is dropped.
MAX_TAP_FAILURES = 3


class MotionTap:
    """A motion source that also hands every sample it delivers to listeners.

    :func:`edge.host.parts.build_parts` wraps the session's motion source in one when a
    sink has ``on_imu(sample)``: the sink then sees every IMU sample the processor's
    monitor gets, in order, on the motion feed's thread (keep it cheap and thread-safe).
    A listener that raises is logged and, after :data:`MAX_TAP_FAILURES` in a row,
    dropped; the feed goes on. The source's optional capabilities pass through: ``follow``
    and ``take_alerts`` (no-ops when the source has none) and every other attribute
    (``stats`` …), so the loop treats the tap as the source itself.
    """

    def __init__(
        self, source: MotionSource, listeners: list[tuple[str, Callable[[ImuSample], Any]]]
    ) -> None:
        self.source = source
        self.listeners = list(listeners)
        self._failures = dict.fromkeys((n for n, _ in self.listeners), 0)

    def open(self) -> None:
        self.source.open()

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        sample = self.source.read(timeout_s)
        if sample is not None:
            for name, listener in list(self.listeners):
                try:
                    listener(sample)
                    self._failures[name] = 0
                except Exception as exc:
                    self._failures[name] += 1
                    log.exception("sink %r raised in on_imu: %s", name, exc)
                    if self._failures[name] >= MAX_TAP_FAILURES:
                        log.error("sink %r: on_imu failed %d times in a row; no more IMU "
                                  "samples for it", name, self._failures[name])  # fmt: skip
                        self.listeners = [(n, f) for n, f in self.listeners if n != name]
        return sample

    def close(self) -> None:
        self.source.close()

    def follow(self, clock: Callable[[], int | None]) -> None:
        if isinstance(self.source, FollowsFrames):
            self.source.follow(clock)

    def take_alerts(self) -> list[Alert]:
        return self.source.take_alerts() if isinstance(self.source, ReportsConnection) else []

    def __getattr__(self, name: str) -> Any:
        if name == "source":  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.source, name)


class MotionFeed:
    """Reads a motion source on its own thread and pushes its samples into ``monitor``.

    :meth:`start` opens the source; a failure to open or to read
    (:class:`edge.errors.MotionSourceError` from an unplugged IMU, or anything a backend
    raises) is logged once, kept in :attr:`error`
    and ends the feed: the monitor receives no more samples and goes stale, and the
    session carries on. :attr:`samples` counts the samples pushed; :attr:`latest_t_ns` is
    the newest one's time (ns, the source's clock).
    """

    def __init__(self, name: str, source: MotionSource, monitor: MotionSink) -> None:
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
        source = self.source
        # connection lost / back: from a source that reports it to a sink that shows it
        reports = source if isinstance(source, ReportsConnection) else None
        shows = monitor if isinstance(monitor, NotesAlerts) else None
        try:
            while not self._stop.is_set():
                sample = source.read(0.1)
                if reports is not None and shows is not None:
                    for alert in reports.take_alerts():
                        shows.note(alert)
                if sample is None:
                    continue
                monitor.push(sample)
                with self._cond:
                    self.samples += 1
                    self.latest_t_ns = int(sample.t_ns)
                    self._cond.notify_all()
        except Exception as exc:  # MotionSourceError (unplugged) and anything a backend raises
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
