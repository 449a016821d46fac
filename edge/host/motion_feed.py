"""The motion feed: reads a motion source (IMU, gimbal) on its own thread into the
processor's motion monitor."""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

from edge.host.interfaces import MotionSink, MotionSource

log = logging.getLogger("watchpose.loop")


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
        take_alerts = getattr(self.source, "take_alerts", None)  # connection lost / back
        note = getattr(monitor, "note", None)
        try:
            while not self._stop.is_set():
                sample = self.source.read(0.1)
                if callable(take_alerts) and callable(note):
                    for alert in take_alerts():
                        note(alert)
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
