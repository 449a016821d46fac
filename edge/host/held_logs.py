"""Holding back a step's INFO log records until the step has succeeded.

A session opens its camera, processor and sinks before the first frame; each may log
what it did ("dataset X: created", "resume: re-seeded the balls") and the last may still
refuse (a dataset folder that is taken). A refusal must be the only line a person sees
(one line, exit 2), so the session holds the INFO records of its opening and lets them
out only once every part has opened; a failed opening drops them. Warnings and errors
always pass at once, and nothing is held when DEBUG is on (who asks for every line gets
them as they happen).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator


class _Hold(logging.Filter):
    """A handler filter that keeps INFO records (each once, whichever handler sees it
    first) instead of letting them through."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []
        self._seen: set[int] = set()
        self._lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno != logging.INFO:
            return True
        with self._lock:
            if id(record) not in self._seen:
                self._seen.add(id(record))
                self.records.append(record)
        return False


@contextlib.contextmanager
def info_held_until_success() -> Iterator[None]:
    """Hold the root handlers' INFO records while the block runs; emit them, in order,
    when it returns and drop them when it raises."""
    root = logging.getLogger()
    handlers = list(root.handlers)
    if root.getEffectiveLevel() <= logging.DEBUG or not handlers:
        yield
        return
    hold = _Hold()
    for handler in handlers:
        handler.addFilter(hold)
    try:
        yield
    finally:
        for handler in handlers:
            handler.removeFilter(hold)
    for record in hold.records:  # only reached when the block succeeded
        for handler in handlers:
            if record.levelno >= handler.level:
                handler.handle(record)
