"""The reader thread every motion source of the bridge runs: transport → codec → samples.

:class:`ImuReader` opens a transport (:mod:`firmware_bridge.transport`), feeds what it
reads to a codec (:mod:`firmware_bridge.codec`), turns frames into
:class:`edge.ImuSample` with an *assembler* (``push(frame, host_t_ns) -> ImuSample | None``)
and queues them for :meth:`ImuReader.read` (bounded: the oldest is dropped and counted
when the consumer falls behind).

**Reconnect.** When the device fails mid-stream (a USB-serial adapter pulled, a
controller switched off) and ``reconnect_s > 0``, the reader closes the transport and
tries to open it again with back-off (0.1 s doubling to 2 s) for up to ``reconnect_s``
seconds; ``on_open(transport)`` (e.g. the command that starts a gimbal's data stream)
runs again after each open. Meanwhile :meth:`read` returns ``None`` (the session's motion
monitor goes stale and the gates fall back to pose-derived motion). The loss and the
return are queued as :class:`edge.Alert` (``motion-source-lost``, ``motion-source-back``)
for :meth:`ImuReader.take_alerts`. When the device does not come back in time, or
``reconnect_s == 0``, :meth:`read` raises one :class:`edge.MotionSourceError` naming it.

**Host timestamps.** A chunk read at host time ``T`` (``clock()``, default
``time.monotonic_ns``) whose last byte is the ``k``-th after a frame's last byte stamps
that frame ``T − k · s_per_byte`` (the wire time of the bytes that followed; 10 bit times
per byte on a serial line), never earlier than the frame before it, so stamps are
monotonic even on a pty, which has no wire rate.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from edge import Alert, ConfigError, ImuSample, InputError, MotionSourceError

log = logging.getLogger("watchpose.firmware_bridge")

RETRY_FIRST_S = 0.1
RETRY_MAX_S = 2.0


class ImuReader:
    """Reads ``transport`` on a thread and decodes it with ``codec`` + ``assembler``."""

    def __init__(
        self,
        transport: Any,
        codec: Any,
        assembler: Any,
        *,
        queue_size: int = 2048,
        reconnect_s: float = 0.0,
        on_open: Callable[[Any], None] | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if queue_size < 1:
            raise ConfigError(f"{transport.label}: queue_size must be ≥ 1, got {queue_size}")
        if reconnect_s < 0:
            raise ConfigError(f"{transport.label}: reconnect_s must be ≥ 0, got {reconnect_s}")
        self.transport = transport
        self.codec = codec
        self.assembler = assembler
        self.reconnect_s = float(reconnect_s)
        self.on_open = on_open
        self.clock = clock
        self._q: queue.Queue[ImuSample] = queue.Queue(maxsize=queue_size)
        self._alerts: collections.deque[Alert] = collections.deque(maxlen=64)
        self.dropped = 0
        self.samples_read = 0
        self.disconnects = 0
        self.reconnects = 0
        self.state = "closed"  # closed | streaming | reconnecting | failed
        self._error: Exception | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_t = -(2**62)

    @property
    def label(self) -> str:
        return str(self.transport.label)

    # -- opening ------------------------------------------------------------------------

    def _open_transport(self) -> None:
        self.transport.open()
        if self.on_open is not None:
            try:
                self.on_open(self.transport)
            except MotionSourceError:
                self.transport.close()
                raise

    def open(self) -> None:
        """Open the device and start the reader thread (:class:`MotionSourceError` if it
        cannot be opened)."""
        self._open_transport()
        self.state = "streaming"
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"reader {self.label}", daemon=True)
        self._thread.start()

    # -- the thread ---------------------------------------------------------------------

    def _put(self, s: ImuSample) -> None:
        while True:
            try:
                self._q.put_nowait(s)
                return
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._q.get_nowait()
                    self.dropped += 1

    def _decode(self, data: bytes) -> None:
        t_host = self.clock()
        end = self.codec.bytes_in + len(data)
        frames = self.codec.feed(data)
        per_byte = float(getattr(self.transport, "s_per_byte", 0.0))
        for frame, frame_end in zip(frames, self.codec.frame_ends):
            lag = max(0, end - frame_end)
            t_est = max(t_host - round(lag * per_byte * 1e9), self._last_t)
            self._last_t = t_est
            s = self.assembler.push(frame, t_est)
            if s is not None:
                self.samples_read += 1
                self._put(s)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    data = self.transport.read(0.05)
                except MotionSourceError as exc:
                    if self._stop.is_set():
                        return
                    if not self._reconnect(exc):
                        return
                    continue
                if data:
                    self._decode(data)
        except InputError as exc:  # strict decoding found a malformed stream
            self._error = exc
            self.state = "failed"
        except Exception as exc:  # anything else a backend raises: one line, never a hang
            if not self._stop.is_set():
                self._error = MotionSourceError(f"{self.label}: {type(exc).__name__}: {exc}")
                self.state = "failed"

    def _reconnect(self, exc: MotionSourceError) -> bool:
        """After a read failure: retry opening for ``reconnect_s``; False when given up."""
        self.disconnects += 1
        self.transport.close()
        if self.reconnect_s <= 0:
            self._error = exc
            self.state = "failed"
            return False
        self.state = "reconnecting"
        t_ns = self.clock()
        log.warning("%s; reconnecting for up to %g s", exc, self.reconnect_s)
        self._alerts.append(
            Alert(
                "motion-source-lost", f"{exc}; reconnecting for up to {self.reconnect_s:g} s", t_ns
            )
        )
        deadline = time.monotonic() + self.reconnect_s
        wait = RETRY_FIRST_S
        last: Exception = exc
        while not self._stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            if self._stop.wait(min(wait, left)):
                return False
            wait = min(RETRY_MAX_S, wait * 2)
            try:
                self._open_transport()
            except MotionSourceError as again:
                last = again
                continue
            self.reconnects += 1
            self.state = "streaming"
            log.warning("%s: reconnected", self.label)
            self._alerts.append(
                Alert("motion-source-back", f"{self.label}: reconnected", self.clock())
            )
            return True
        if self._stop.is_set():
            return False
        self._error = MotionSourceError(
            f"{self.label}: gone for {self.reconnect_s:g} s, gave up ({last})"
        )
        self.state = "failed"
        self._alerts.append(Alert("motion-source-failed", str(self._error), self.clock(), "error"))
        return False

    # -- consumer side ------------------------------------------------------------------

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """Next sample, or None if none arrived within ``timeout_s``. Raises the reader's
        :class:`MotionSourceError` (or strict-mode :class:`InputError`) once the queue is
        drained after the device failed for good."""
        try:
            return (
                self._q.get(timeout=max(0.0, timeout_s)) if timeout_s > 0 else self._q.get_nowait()
            )
        except queue.Empty:
            if self._error is not None:
                raise self._error from None
            if self._thread is None:
                raise MotionSourceError(f"{self.label}: read() before open()") from None
            return None

    def iter_samples(self, timeout_s: float = 0.5) -> Iterator[ImuSample]:
        """Samples until none arrives for ``timeout_s``."""
        while (s := self.read(timeout_s)) is not None:
            yield s

    def take_alerts(self) -> list[Alert]:
        """The connection alerts (lost / back / failed) since the last call."""
        out = []
        while self._alerts:
            out.append(self._alerts.popleft())
        return out

    @property
    def failed(self) -> bool:
        return self._error is not None

    def stats(self) -> dict[str, Any]:
        """Codec counters plus samples read and dropped, disconnects and reconnects."""
        return {
            **self.codec.stats(),
            "samples": self.samples_read,
            "dropped": self.dropped,
            "disconnects": self.disconnects,
            "reconnects": self.reconnects,
            "state": self.state,
        }

    def close(self) -> None:
        """Stop the thread and release the device; safe to call twice."""
        self._stop.set()
        cancel = getattr(self.transport, "cancel", None)
        if callable(cancel):
            cancel()
        if self._thread is not None:
            self._thread.join(2.0)
        self.transport.close()
        if self.state != "failed":
            self.state = "closed"
