"""The bounded frame queue between the capture thread and processing."""

from __future__ import annotations

import collections
import threading
from typing import Any

# Marks the end of the stream in a FrameQueue (never dropped).
END = object()


class FrameQueue:
    """Bounded FIFO between the capture thread and processing, with an explicit policy.

    ``drop_oldest=True``: ``put`` never blocks; a full queue loses its oldest frame
    (counted in :attr:`dropped`). ``drop_oldest=False``: ``put`` waits for room.
    """

    def __init__(self, maxsize: int, drop_oldest: bool) -> None:
        self.maxsize = max(1, maxsize)
        self.drop_oldest = drop_oldest
        self._items: collections.deque[Any] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.dropped = 0

    def __len__(self) -> int:
        """Frames waiting now (a status figure; the soak bench samples it)."""
        return len(self._items)

    def put(self, item: Any) -> bool:
        """Queue ``item``; False if the queue was closed (the consumer is gone)."""
        with self._cond:
            while not self.drop_oldest and len(self._items) >= self.maxsize and not self._closed:
                self._cond.wait(0.1)
            if self._closed:
                return False
            if len(self._items) >= self.maxsize:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify_all()
            return True

    def put_end(self) -> None:
        """Mark the end of the stream (never dropped, never blocks)."""
        with self._cond:
            self._items.append(END)
            self._cond.notify_all()

    def get(self, timeout: float) -> Any:
        """Next item, or None after ``timeout`` seconds."""
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            if not self._items:
                return None
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def close(self) -> list[Any]:
        """Stop accepting; return what was still queued (without the end marker)."""
        with self._cond:
            self._closed = True
            rest = [i for i in self._items if i is not END]
            self._items.clear()
            self._cond.notify_all()
            return rest
