"""Failed access tokens, counted per client address: after ``limit`` failures within
``window_s`` the address gets 429 for ``block_s`` (every request, the right token too).

Time comes from an injected ``clock`` (``time.monotonic`` by default) so that a test can
step it; memory is bounded (at most ``max_addresses`` addresses are remembered, the
stalest forgotten first).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable

FAILURES = 10  # wrong tokens from one address …
WINDOW_S = 60.0  # … within a minute …
BLOCK_S = 60.0  # … and it gets 429 for a minute
MAX_ADDRESSES = 4096


class FailureLimiter:
    """Thread-safe counter of failed tokens per address (see the module doc)."""

    def __init__(
        self,
        limit: int = FAILURES,
        window_s: float = WINDOW_S,
        block_s: float = BLOCK_S,
        clock: Callable[[], float] = time.monotonic,
        max_addresses: int = MAX_ADDRESSES,
    ) -> None:
        self.limit = limit
        self.window_s = window_s
        self.block_s = block_s
        self.clock = clock
        self.max_addresses = max_addresses
        self._failures: collections.OrderedDict[str, collections.deque[float]] = (
            collections.OrderedDict()
        )
        self._blocked_until: dict[str, float] = {}
        self._lock = threading.Lock()

    def retry_after(self, address: str) -> float:
        """Seconds until ``address`` may try again; 0 when it is not blocked."""
        with self._lock:
            until = self._blocked_until.get(address)
            if until is None:
                return 0.0
            left = until - self.clock()
            if left <= 0:
                del self._blocked_until[address]
                return 0.0
            return left

    def failed(self, address: str) -> bool:
        """Count one wrong token from ``address``; True when that blocks it."""
        now = self.clock()
        with self._lock:
            times = self._failures.pop(address, None) or collections.deque()
            times.append(now)
            while times and times[0] <= now - self.window_s:
                times.popleft()
            self._failures[address] = times  # most recent last
            while len(self._failures) > self.max_addresses:
                self._failures.popitem(last=False)
            if len(times) >= self.limit:
                self._blocked_until[address] = now + self.block_s
                times.clear()
                if len(self._blocked_until) > self.max_addresses:
                    oldest = min(self._blocked_until, key=self._blocked_until.__getitem__)
                    del self._blocked_until[oldest]
                return True
            return False
