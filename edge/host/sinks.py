"""Sinks on their own threads: a bounded queue per sink, frames dropped oldest-first,
kept samples never dropped, alerts handed back to the processing thread.

Two optional sink attributes change how frames reach it:

* ``drop_frames = False`` — the sink must see every frame (a lossless recorder): when its
  queue is full the loop waits instead of dropping the oldest frame (back-pressure; a
  live camera then drops frames at capture, which the sink sees as a gap in
  ``frame.index``).
* ``wants_overlay = False`` — the sink does not use ``result.overlay``: it never makes the
  loop draw the AR overlay (skippable work) for a frame.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable
from typing import Any

from edge.errors import SessionAbort
from edge.host.interfaces import Sink
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import Alert, Frame, Sample

log = logging.getLogger("watchpose.loop")

# A sink that fails this many calls in a row is disabled for the rest of the session.
MAX_SINK_FAILURES = 3


class SinkRunner:
    """Runs one sink on its own thread behind a bounded queue.

    Alerts the sink returns from ``on_frame`` / ``on_sample`` are collected here;
    :meth:`take_alerts` hands them to the processing thread, which fires them.
    """

    def __init__(
        self, name: str, sink: Sink, maxsize: int, on_abort: Callable[[str], None]
    ) -> None:
        self.name = name
        self.sink = sink
        self.wants_frames = bool(getattr(sink, "wants_frames", False))
        self.drop_frames = bool(getattr(sink, "drop_frames", True))
        self.wants_overlay = bool(getattr(sink, "wants_overlay", True))
        self.maxsize = max(1, maxsize)
        self._items: collections.deque[tuple[Any, ...]] = collections.deque()
        self._cond = threading.Condition()
        self._alerts: collections.deque[Alert] = collections.deque()
        self._on_abort = on_abort
        self.frames_dropped = 0
        # kept samples this sink handled without an error, and those it did not (it
        # raised, stopped the session, or was disabled with samples still queued): the
        # summary's "kept" must say what a storing sink stored, not what passed the gates
        self.samples_taken = 0
        self.samples_lost = 0
        self.errors = 0
        self._consecutive = 0
        self.disabled = False
        self._thread = threading.Thread(target=self._run, name=f"sink-{name}", daemon=True)

    @property
    def depth(self) -> int:
        """Items waiting for the sink's thread now (frames and samples)."""
        return len(self._items)

    def start(self, info: SessionInfo) -> None:
        self.sink.open(info)
        self._thread.start()

    def can_take_frame(self) -> bool:
        """True when the sink uses the overlay and a frame offered now would not push out
        an older one (the loop draws the overlay only then)."""
        return (
            self.wants_frames
            and self.wants_overlay
            and not self.disabled
            and len(self._items) < self.maxsize
        )

    def offer_frame(self, frame: Frame, result: FrameResult) -> None:
        if not self.wants_frames or self.disabled:
            return
        with self._cond:
            if not self.drop_frames:
                while len(self._items) >= self.maxsize and not self.disabled:
                    self._cond.wait(0.1)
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

    def put_sample(self, sample: Sample, frame: Frame) -> None:
        """Queue a kept sample; waits while the queue is full of samples (never drops)."""
        if self.disabled:
            self.samples_lost += 1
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
                if item[0] == "sample":
                    self.samples_lost += 1
                continue
            try:
                if item[0] == "frame":
                    alerts = self.sink.on_frame(item[1], item[2])
                else:
                    alerts = self.sink.on_sample(item[1], item[2])
                if alerts:
                    self._alerts.extend(alerts)  # deque.extend is thread-safe
                self._consecutive = 0
                if item[0] == "sample":
                    self.samples_taken += 1
            except SessionAbort as exc:
                self.samples_lost += item[0] == "sample"
                log.error("sink %r stopped the session: %s", self.name, exc)
                self._on_abort(f"sink '{self.name}': {exc}")
                self.disabled = True
            except Exception as exc:
                self.samples_lost += item[0] == "sample"
                self.errors += 1
                self._consecutive += 1
                log.exception("sink %r raised %s: %s", self.name, type(exc).__name__, exc)
                if self._consecutive >= MAX_SINK_FAILURES:
                    log.error(
                        "sink %r failed %d times in a row; disabled", self.name, self._consecutive
                    )
                    self.disabled = True

    def take_alerts(self) -> list[Alert]:
        """The alerts the sink returned since the last call (processing thread)."""
        out = []
        while self._alerts:
            out.append(self._alerts.popleft())
        return out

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
