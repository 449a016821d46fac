"""The streaming-codec interface every protocol decoder of the bridge follows.

A device sends frames on a byte stream (serial) or one report per read (HID). A decoder
must survive anything the wire delivers: line noise, a reader that starts in the middle of
a frame, a cable that is pulled mid-frame. So every decoder here

* takes chunks of any size (:meth:`StreamCodec.feed`) and returns the whole frames they
  complete, keeping an incomplete tail for the next call;
* resynchronises after garbage: a candidate frame start that fails its check (header
  checksum, length, CRC, unknown version or type) is rejected and the search goes on
  from the *next byte*, so a real frame hidden behind a false start byte is still found;
* never raises on bad bytes (unless built with ``strict=True``, which raises one
  :class:`edge.InputError` naming the byte offset): it counts them.

Counters (:meth:`StreamCodec.stats`): ``bytes_in``, ``frames``, ``frame_bytes`` (bytes
inside accepted frames), ``bad_bytes`` (bytes outside any accepted frame),
``checksum_errors``, ``unknown`` (frames that were well formed but of a type or version
this decoder does not know; their bytes count as bad bytes) and the last ``max_problems``
:class:`Problem` entries. ``bad_bytes + frame_bytes + pending == bytes_in`` always holds
(``pending`` = the tail kept for the next call); the fuzz tests check it.

Subclasses describe one frame format with :attr:`StreamCodec.sync` (the bytes that can
start a frame) and :meth:`StreamCodec.parse_at`.
"""

from __future__ import annotations

import collections
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from edge import ConfigError, InputError

DEFAULT_MOUNT = "z,-x,-y"


@dataclass(frozen=True)
class Problem:
    """Something wrong in a stream: byte ``offset``, ``kind`` (garbage | checksum |
    length | unknown) and a one-line ``message``."""

    offset: int
    kind: str
    message: str


class Reject(Exception):
    """Raised by :meth:`StreamCodec.parse_at`: the candidate at this offset is no frame.

    ``kind`` is ``"checksum"`` (counted in ``checksum_errors``), ``"unknown"`` (counted in
    ``unknown``) or anything else (e.g. ``"length"``)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message


class StreamCodec(ABC):
    """Base of the byte-stream decoders (see the module docstring).

    A subclass sets ``name`` and ``sync`` and implements :meth:`parse_at`.
    """

    name: ClassVar[str] = "stream"
    sync: ClassVar[bytes] = b""

    def __init__(self, strict: bool = False, max_problems: int = 100) -> None:
        if not self.sync:
            raise TypeError(f"{type(self).__name__} must define its sync bytes")
        self.strict = strict
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._sync_re = re.compile(
            b"[" + b"".join(re.escape(bytes((b,))) for b in self.sync) + b"]"
        )
        self.frames = 0
        self.frame_bytes = 0
        self.bad_bytes = 0
        self.checksum_errors = 0
        self.unknown = 0
        self.frame_ends: list[int] = []  # stream offsets just past each frame of the last feed
        self.problems: collections.deque[Problem] = collections.deque(maxlen=max_problems)

    # -- what a subclass provides -------------------------------------------------------

    @abstractmethod
    def parse_at(self, buf: bytearray, i: int) -> tuple[int, Any]:
        """Try a frame starting at ``buf[i]`` (which is one of the sync bytes).

        Return ``(0, None)`` when more bytes are needed to decide, ``(n, frame)`` for a
        valid frame of ``n`` bytes, or raise :class:`Reject`."""

    # -- the shared machinery -----------------------------------------------------------

    @property
    def bytes_in(self) -> int:
        return self._base + len(self._buf)

    @property
    def pending(self) -> int:
        """Bytes kept for the next :meth:`feed` (an incomplete frame)."""
        return len(self._buf)

    def _problem(self, offset: int, kind: str, message: str) -> None:
        if self.strict:
            raise InputError(f"{self.name} stream, byte {offset}: {message}")
        self.problems.append(Problem(offset, kind, message))

    def feed(self, data: bytes | bytearray | memoryview) -> list[Any]:
        """Decode what ``data`` completes; keep an incomplete tail for the next call."""
        buf = self._buf
        buf += data
        out: list[Any] = []
        ends: list[int] = []
        i = 0
        n = len(buf)
        find = self._sync_re.search
        while i < n:
            if buf[i] not in self.sync:
                m = find(buf, i)
                j = n if m is None else m.start()
                self.bad_bytes += j - i
                self._problem(self._base + i, "garbage", f"{j - i} byte(s) outside any frame")
                i = j
                continue
            try:
                size, frame = self.parse_at(buf, i)
            except Reject as rej:
                if rej.kind == "checksum":
                    self.checksum_errors += 1
                elif rej.kind == "unknown":
                    self.unknown += 1
                self.bad_bytes += 1
                self._problem(self._base + i, rej.kind, rej.message)
                i += 1
                continue
            if size == 0:
                break
            out.append(frame)
            self.frames += 1
            self.frame_bytes += size
            i += size
            ends.append(self._base + i)
        del buf[:i]
        self._base += i
        self.frame_ends = ends
        return out

    def stats(self) -> dict[str, int]:
        """The counters as a dict (for a session summary's ``source_stats``)."""
        return {
            "bytes_in": self.bytes_in,
            "frames": self.frames,
            "frame_bytes": self.frame_bytes,
            "bad_bytes": self.bad_bytes,
            "checksum_errors": self.checksum_errors,
            "unknown": self.unknown,
        }


class ReportCodec(ABC):
    """Base of the decoders for discrete reports (HID): one :meth:`feed` call is one report.

    A report of the wrong id, length or CRC is rejected whole and its bytes count as bad
    bytes; nothing raises. The counters match :class:`StreamCodec`'s.
    """

    name: str = "report"  # a class default: a decoder may name its device (DualSense)

    def __init__(self, max_problems: int = 100) -> None:
        self.bytes_in = 0
        self.frames = 0
        self.frame_bytes = 0
        self.bad_bytes = 0
        self.checksum_errors = 0
        self.unknown = 0
        self.pending = 0
        self.frame_ends: list[int] = []
        self.problems: collections.deque[Problem] = collections.deque(maxlen=max_problems)

    @abstractmethod
    def parse(self, report: bytes) -> Any:
        """One frame from one report, or raise :class:`Reject`."""

    def feed(self, report: bytes | bytearray | list[int]) -> list[Any]:
        data = bytes(report)
        offset = self.bytes_in
        self.bytes_in += len(data)
        self.frame_ends = []
        if not data:
            return []
        try:
            frame = self.parse(data)
        except Reject as rej:
            if rej.kind == "checksum":
                self.checksum_errors += 1
            elif rej.kind == "unknown":
                self.unknown += 1
            self.bad_bytes += len(data)
            self.problems.append(Problem(offset, rej.kind, rej.message))
            return []
        self.frames += 1
        self.frame_bytes += len(data)
        self.frame_ends = [self.bytes_in]
        return [frame]

    stats = StreamCodec.stats


def parse_mount(spec: str, device: str = "device") -> np.ndarray:
    """``R_cam_dev`` from a mount string: for device x, y, z (in that order) the camera axis
    it points along, e.g. ``"z,-x,-y"`` (device x forward, y left, z up). The columns of
    the result are the device axes in camera coordinates: ``v_cam = R_cam_dev @ v_dev``.
    Must be a proper rotation (no repeated or mirrored axis)."""
    parts = [p.strip().lower() for p in str(spec).split(",")]
    axes = {"x": 0, "y": 1, "z": 2}
    R = np.zeros((3, 3))
    try:
        if len(parts) != 3:
            raise ValueError
        for col, p in enumerate(parts):
            sign = -1.0 if p.startswith("-") else 1.0
            R[axes[p.lstrip("+-")], col] = sign
    except (KeyError, ValueError):
        raise ConfigError(
            f"{device} mount {spec!r}: expected three signed camera axes for device x, y, z, "
            "like 'z,-x,-y'"
        ) from None
    if not np.allclose(R @ R.T, np.eye(3)) or np.linalg.det(R) < 0.5:
        raise ConfigError(
            f"{device} mount {spec!r} is not a proper rotation (axes repeated or mirrored)"
        )
    return R


class TimeUnwrapper:
    """Device counters that wrap (a 16-bit ms counter, a 32-bit µs counter) → one
    monotonic count: each step is taken modulo the counter's range, so a wrap adds the
    range instead of jumping back."""

    def __init__(self, bits: int) -> None:
        self.range = 1 << bits
        self._last: int | None = None
        self.total = 0

    def __call__(self, raw: int) -> int:
        if self._last is None:
            self.total = raw
        else:
            self.total += (raw - self._last) % self.range
        self._last = raw
        return self.total
