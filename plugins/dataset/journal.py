"""The append-only sample journal (``samples.jsonl``).

Each :meth:`Journal.append` writes one complete JSON line with one ``write(2)`` call on a
file opened ``O_APPEND`` (no user-space buffer), so a process killed with ``SIGKILL``
leaves either the whole line in the page cache or none of it; the kernel still writes it
out. ``fsync`` makes it survive a power cut too: with ``fsync_every = N`` at most the
last ``N - 1`` appended lines are not yet on stable storage (all are synced at
:meth:`close`). A write that fails (``ENOSPC`` …) after writing part of the line is
undone by truncating the file back to its last complete line, so the journal never
keeps a torn line of a session that is still running.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger("watchpose.dataset")

WriteBytes = Callable[[int, bytes], None]


def write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to ``fd`` (``os.write`` may write fewer)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


class Journal:
    """JSON-lines file opened for appending.

    ``truncate_to`` (bytes) cuts the file back to that length first: a resuming writer
    passes the end of the last complete line, dropping a torn tail left by a kill.
    ``write_bytes(fd, data)`` is the seam every byte goes through (the writer passes its
    own so tests can inject ``ENOSPC``).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        fsync: bool = True,
        fsync_every: int = 1,
        truncate_to: int | None = None,
        write_bytes: WriteBytes = write_all,
    ) -> None:
        if fsync_every < 1:
            raise ValueError(f"fsync_every must be >= 1, got {fsync_every}")
        self.path = Path(path)
        self.fsync = fsync
        self.fsync_every = fsync_every
        self._write = write_bytes
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        size = os.fstat(self._fd).st_size
        if truncate_to is not None and truncate_to < size:
            log.warning(
                "%s: cutting a torn last line (%d bytes) left by an interrupted writer",
                self.path,
                size - truncate_to,
            )
            os.ftruncate(self._fd, truncate_to)
            size = truncate_to
            if fsync:
                os.fsync(self._fd)
        self.size = size  # bytes up to the end of the last complete line
        self.lines_written = 0
        self._unsynced = 0

    @staticmethod
    def encode(obj: dict[str, Any]) -> bytes:
        """One journal line: compact JSON (no NaN; null instead) and a newline."""
        return (json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n").encode()

    def append(self, obj: dict[str, Any]) -> None:
        """Append one record; durable (per ``fsync``/``fsync_every``) when this returns.

        On ``OSError`` the file is cut back to its previous length and the error re-raised.
        """
        if self._fd < 0:
            raise ValueError(f"{self.path}: journal is closed")
        line = self.encode(obj)
        try:
            self._write(self._fd, line)
            self._unsynced += 1
            if self.fsync and self._unsynced >= self.fsync_every:
                os.fsync(self._fd)
                self._unsynced = 0
        except OSError:
            self._undo()
            raise
        self.size += len(line)
        self.lines_written += 1

    def _undo(self) -> None:
        try:
            os.ftruncate(self._fd, self.size)
            if self.fsync:
                os.fsync(self._fd)
        except OSError as exc:  # truncating frees space, so this is very unlikely
            log.error("%s: could not cut back a failed append: %s", self.path, exc)

    def sync(self) -> None:
        if self._fd >= 0 and self._unsynced:
            os.fsync(self._fd)
            self._unsynced = 0

    def close(self) -> None:
        """Sync pending lines and close; safe to call twice."""
        if self._fd < 0:
            return
        try:
            if self.fsync:
                self.sync()
        finally:
            os.close(self._fd)
            self._fd = -1
