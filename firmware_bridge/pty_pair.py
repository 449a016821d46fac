"""Test doubles for the serial path: a pseudo-terminal pair and a device that writes to it.

These stand in for the *device*, never for the code under test: the reader on the other
side opens ``PtyPair.port`` (``/dev/pts/N``) with pyserial exactly as it opens a
USB-serial adapter.

* :class:`PtyPair` opens a real pseudo-terminal pair (``os.openpty``) in raw mode: bytes
  written to it come out of ``port`` unchanged; :meth:`PtyPair.read` gets what the host
  wrote (a command to the device); :meth:`PtyPair.unplug` closes the device side, which a
  reader sees as a read error, like a pulled cable.
* :class:`StreamWriter` writes samples through a device encoder on its own thread, paced
  at the samples' rate (or as fast as the reader takes them); :class:`Wt901StreamWriter`
  is the WT901 one.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterable

import numpy as np

from edge import ConfigError, ImuSample
from firmware_bridge.transport.serial_port import BITS_PER_BYTE
from firmware_bridge.wt901 import Wt901Encoder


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

    def read(self, timeout_s: float = 0.1, max_bytes: int = 4096) -> bytes:
        """What the host wrote to the port (the device side reads it), ``b""`` after
        ``timeout_s`` with nothing."""
        if self._closed:
            return b""
        ready, _, _ = select.select([self.master_fd], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        try:
            return os.read(self.master_fd, max_bytes)
        except (BlockingIOError, OSError):
            return b""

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


class StreamWriter:
    """Writes samples as a device's byte stream to ``pty`` on a thread.

    ``encode(sample) -> bytes`` is the device's encoder, ``bytes_per_sample`` its output per
    sample (to check the baud rate). ``rate_hz`` is the samples' rate; with ``realtime`` the
    bytes of sample ``k`` are written at ``start + (t_k − t_0) / speed`` on the wall clock,
    otherwise as fast as the pty accepts them. Refuses (``ConfigError``) a rate the baud
    rate could not carry on a real wire.
    """

    def __init__(
        self,
        pty: PtyPair,
        samples: Iterable[ImuSample],
        rate_hz: float,
        encode: Callable[[ImuSample], bytes],
        bytes_per_sample: int,
        baudrate: int = 230400,
        realtime: bool = True,
        speed: float = 1.0,
        device: str = "device",
    ) -> None:
        self.pty = pty
        self.encode = encode
        need = bytes_per_sample * rate_hz * BITS_PER_BYTE
        if need > baudrate:
            raise ConfigError(
                f"{device} at {rate_hz:g} Hz with {bytes_per_sample} bytes per cycle needs "
                f"{need:.0f} baud; {baudrate} is too slow"
            )
        self._samples = iter(samples)
        self.rate_hz = rate_hz
        self.realtime = realtime
        self.speed = speed
        self.bytes_written = 0
        self.samples_written = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{device}-writer", daemon=True)

    def start(self) -> StreamWriter:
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
                data = self.encode(s)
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


class Wt901StreamWriter(StreamWriter):
    """A simulated WT901: samples as WT901 cycles (:class:`Wt901Encoder`). ``attitude(t_ns)``
    (optional) gives ``R_world←cam`` for the 0x53 angle packet."""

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
        self.encoder = encoder or Wt901Encoder()
        self.attitude = attitude
        per_cycle = 11 * (2 + int(attitude is not None) + int(self.encoder.with_time))

        def encode(s: ImuSample) -> bytes:
            R = attitude(s.t_ns) if attitude is not None else None
            return self.encoder.encode(s, R)

        super().__init__(
            pty, samples, rate_hz, encode, per_cycle, baudrate, realtime, speed, device="WT901"
        )
