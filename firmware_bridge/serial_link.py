"""WT901 over a serial port: a simulated device on a pseudo-terminal, and a pyserial reader.

* :class:`PtyPair` opens a real pseudo-terminal pair (``os.openpty``): bytes written to the
  master come out of the slave device ``port`` (``/dev/pts/N``) exactly as from a USB-serial
  adapter. Closing the master is how a test *unplugs* the device.
* :class:`Wt901StreamWriter` writes IMU samples as WT901 packets to a file descriptor on
  its own thread, paced at the samples' own rate (or as fast as the reader takes them).
* :class:`SerialImuReader` opens a port with **pyserial**, decodes on a reader thread into
  a bounded queue (oldest dropped and counted when the consumer falls behind) and hands
  out :class:`edge.types.ImuSample` via :meth:`SerialImuReader.read`. A port that cannot be
  opened or that fails while reading (device unplugged) gives one
  :class:`edge.errors.MotionSourceError` naming the port; nothing blocks longer than the
  timeout asked for.

Host timestamps: a chunk read at host time ``T`` (``time.monotonic_ns``) whose last byte
is the ``k``-th after a sample's last byte stamps that sample ``T − k · 10 / baudrate``
seconds (10 bit times per byte on the wire: start, 8 data, stop), never earlier than the
sample before it (so stamps are monotonic even on a pty, which has no wire rate).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import queue
import select
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterable, Iterator

import numpy as np
import serial

from edge import ConfigError, ImuSample, InputError, MotionSourceError
from firmware_bridge.wt901 import Wt901Assembler, Wt901Decoder, Wt901Encoder

BITS_PER_BYTE = 10  # 8N1 framing


class PtyPair:
    """A pseudo-terminal pair in raw mode. ``port`` is the device path a reader opens;
    :meth:`write` sends bytes as the device would; :meth:`unplug` closes the device side."""

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)  # no echo, no CR/LF translation: bytes pass untouched
        self.port = os.ttyname(self._slave_fd)
        os.set_blocking(self.master_fd, False)
        self._closed = False

    def write(self, data: bytes, timeout_s: float = 1.0) -> int:
        """Write all of ``data`` to the master (waits up to ``timeout_s`` while the pty
        buffer is full); returns the bytes written."""
        view = memoryview(data)
        done = 0
        deadline = time.monotonic() + timeout_s
        while done < len(view):
            try:
                done += os.write(self.master_fd, view[done:])
            except BlockingIOError:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                select.select([], [self.master_fd], [], min(left, 0.05))
        return done

    def pending(self) -> int:
        """Bytes written but not yet read on the device side (``TIOCINQ`` on the slave);
        0 once this object's slave handle is released."""
        if self._slave_fd < 0:
            return 0
        buf = fcntl.ioctl(self._slave_fd, termios.TIOCINQ, b"\0\0\0\0")
        return int(struct.unpack("I", buf)[0])

    def drain(self, timeout_s: float = 1.0, settle_s: float = 0.05) -> bool:
        """Wait until a reader has taken every byte written (True) or ``timeout_s``
        passed (False). Closing the master drops unread bytes, as a pulled cable does.

        The kernel moves bytes from the master to the device side's input queue
        asynchronously (the tty flip buffer), so an empty queue right after a write does
        not prove that nothing is in flight: the queue must stay empty for ``settle_s``."""
        deadline = time.monotonic() + timeout_s
        empty_since: float | None = None
        while True:
            now = time.monotonic()
            if self.pending() > 0:
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= settle_s:
                return True
            if now >= deadline:
                return False
            time.sleep(0.005)

    def release_slave(self) -> None:
        """Close this object's own handle on the device side (a reader keeps its own)."""
        if self._slave_fd >= 0:
            os.close(self._slave_fd)
            self._slave_fd = -1

    def unplug(self) -> None:
        """Close the device side of the link: a reader sees a read error (EIO)."""
        if not self._closed:
            self._closed = True
            os.close(self.master_fd)

    def close(self) -> None:
        self.unplug()
        self.release_slave()

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Wt901StreamWriter:
    """Writes samples as a WT901 byte stream to ``pty`` on a thread.

    ``rate_hz`` is the samples' rate; with ``realtime`` the cycle of sample ``k`` is written
    at ``start + (t_k − t_0) / speed`` on the wall clock, otherwise as fast as the pty
    accepts it. ``attitude(t_ns)`` (optional) gives ``R_world←cam`` for the 0x53 angle
    packet. Refuses (``ConfigError``) a rate the baud rate could not carry on a real wire.
    """

    def __init__(
        self,
        pty: PtyPair,
        samples: Iterable[ImuSample],
        rate_hz: float,
        encoder: Wt901Encoder | None = None,
        attitude: Callable[[int], np.ndarray] | None = None,
        baudrate: int = 230400,
        realtime: bool = True,
        speed: float = 1.0,
    ) -> None:
        self.pty = pty
        self.encoder = encoder or Wt901Encoder()
        self.attitude = attitude
        per_cycle = 11 * (2 + int(attitude is not None) + int(self.encoder.with_time))
        need = per_cycle * rate_hz * BITS_PER_BYTE
        if need > baudrate:
            raise ConfigError(
                f"WT901 at {rate_hz:g} Hz with {per_cycle} bytes per cycle needs "
                f"{need:.0f} baud; {baudrate} is too slow (WT901 rates: 9600 … 921600)"
            )
        self._samples = iter(samples)
        self.rate_hz = rate_hz
        self.realtime = realtime
        self.speed = speed
        self.bytes_written = 0
        self.samples_written = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wt901-writer", daemon=True)

    def start(self) -> Wt901StreamWriter:
        self._thread.start()
        return self

    def _run(self) -> None:
        t0_wall = time.monotonic()
        t0_sample: int | None = None
        try:
            for s in self._samples:
                if self._stop.is_set():
                    return
                if t0_sample is None:
                    t0_sample = s.t_ns
                if self.realtime:
                    due = t0_wall + (s.t_ns - t0_sample) * 1e-9 / self.speed
                    wait = due - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        return
                R = self.attitude(s.t_ns) if self.attitude is not None else None
                data = self.encoder.encode(s, R)
                while not self._stop.is_set():
                    n = self.pty.write(data, timeout_s=0.1)
                    self.bytes_written += n
                    data = data[n:]
                    if not data:
                        break
                self.samples_written += 1
        except OSError as exc:  # the pty was closed under us (unplugged)
            if exc.errno not in (errno.EBADF, errno.EIO):
                self.error = exc
        except Exception as exc:  # reported to whoever joins the writer
            self.error = exc

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the stream to end; True if it has."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()


class SerialImuReader:
    """Reads a WT901 on ``port`` with pyserial; an :class:`edge.host.interfaces.MotionSource`.

    ``R_cam_dev`` maps device axes to the camera frame (see :mod:`firmware_bridge.wt901`);
    ``timestamps`` is ``"host"`` (receive time, corrected for wire time) or ``"device"``
    (0x50 time packets). ``queue_size`` bounds the samples waiting for :meth:`read`;
    ``dropped`` counts the oldest ones discarded when it overflowed.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        R_cam_dev: np.ndarray | None = None,
        timestamps: str = "host",
        strict: bool = False,
        queue_size: int = 2048,
        clock: Callable[[], int] = time.monotonic_ns,
        source: str = "wt901",
    ) -> None:
        if queue_size < 1:
            raise ConfigError(f"WT901 queue_size must be ≥ 1, got {queue_size}")
        self.port = port
        self.baudrate = int(baudrate)
        self.decoder = Wt901Decoder(strict=strict)
        self.assembler = Wt901Assembler(R_cam_dev, timestamps=timestamps, source=source)
        self.clock = clock
        self._q: queue.Queue[ImuSample] = queue.Queue(maxsize=queue_size)
        self.dropped = 0
        self.samples_read = 0
        self._error: Exception | None = None
        self._stop = threading.Event()
        self._ser: serial.Serial | None = None
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        try:
            self._ser = serial.Serial(self.port, self.baudrate, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise MotionSourceError(
                f"WT901 on {self.port}: cannot open the serial port: {exc}"
            ) from None
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name=f"wt901-reader {self.port}", daemon=True
        )
        self._thread.start()

    def _put(self, s: ImuSample) -> None:
        while True:
            try:
                self._q.put_nowait(s)
                return
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._q.get_nowait()
                    self.dropped += 1

    def _run(self) -> None:
        ser = self._ser
        assert ser is not None
        byte_s = BITS_PER_BYTE / self.baudrate
        last_t = -(2**62)
        try:
            while not self._stop.is_set():
                n = ser.in_waiting
                data = ser.read(max(1, min(n, 4096)))
                if not data:
                    continue
                t_host = self.clock()
                start = self.decoder.bytes_in
                end = start + len(data)
                for pkt in self.decoder.feed(data):
                    lag = end - (pkt.offset + 11)
                    # wire-time correction, never before what was already stamped (a pty
                    # delivers faster than any wire)
                    t_est = max(t_host - round(max(0, lag) * byte_s * 1e9), last_t)
                    s = self.assembler.push(pkt, t_est)
                    last_t = t_est
                    if s is not None:
                        self.samples_read += 1
                        self._put(s)
        except InputError as exc:  # strict decoding found a malformed stream
            self._error = exc
        except (serial.SerialException, OSError, TypeError) as exc:
            if not self._stop.is_set():
                self._error = MotionSourceError(
                    f"WT901 on {self.port}: read failed, device unplugged? ({exc})"
                )

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """Next sample, or None if none arrived within ``timeout_s``. Raises the reader's
        :class:`MotionSourceError` (or strict-mode :class:`InputError`) once the queue is drained
        after the device failed."""
        try:
            return (
                self._q.get(timeout=max(0.0, timeout_s)) if timeout_s > 0 else self._q.get_nowait()
            )
        except queue.Empty:
            if self._error is not None:
                raise self._error from None
            if self._thread is None:
                raise MotionSourceError(f"WT901 on {self.port}: read() before open()") from None
            return None

    def iter_samples(self, timeout_s: float = 0.5) -> Iterator[ImuSample]:
        """Samples until none arrives for ``timeout_s``."""
        while (s := self.read(timeout_s)) is not None:
            yield s

    @property
    def failed(self) -> bool:
        return self._error is not None

    def close(self) -> None:
        """Stop the thread and release the port; safe to call twice."""
        self._stop.set()
        ser = self._ser
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.cancel_read()
        if self._thread is not None:
            self._thread.join(2.0)
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()
        self._ser = None
