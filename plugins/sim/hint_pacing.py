"""Navigation hints reach the simulated operator with a fixed lag in frames.

The frame loop renders on its capture thread and tracks on its processing thread, up to a
queue's length apart; the hint the processor computes from frame ``j`` is published on the
processing thread. If the operator simply took "the latest hint" while rendering frame
``k``, which hint that is would depend on how far the capture thread had run ahead — on
thread timing and machine load — and a session on the simulator would not be
reproducible. :class:`HintPacer` instead hands the operator, while frame ``k`` is rendered,
the newest hint published from a frame ``≤ k − lag`` (a person's reaction time: 3 frames
are 0.3 s at the demo's 10 frames/s), waiting until processing has got that far.

It only waits while a session paces it (between ``watchpose_session_started`` and the
camera's close or ``watchpose_session_stopped``); a camera used on its own (``watchpose
sim render``, tests) gets the latest hint at once.
"""

from __future__ import annotations

import logging
import threading

from edge import NavigationHint

log = logging.getLogger("watchpose.sim")

# A render waits at most this long (s) for processing to catch up; then pacing is given up
# (logged), so a stalled processing thread never blocks the camera for good.
MAX_WAIT_S = 10.0


class HintPacer:
    """Hints stamped with the frame they were computed from, released ``lag`` frames on."""

    def __init__(self, lag_frames: int) -> None:
        self.lag = int(lag_frames)
        self._cond = threading.Condition()
        self._hints: list[tuple[int, NavigationHint]] = []  # (frame index, hint), in order
        self._processing = -1  # index of the frame the processing thread is on
        self._paced = False

    def start(self) -> None:
        """A session paces the camera from now on (unless ``lag`` is 0: the latest hint)."""
        with self._cond:
            self._paced = self.lag > 0
            self._hints.clear()
            self._processing = -1

    def stop(self) -> None:
        """The session ended (or the camera closed): release any waiting render."""
        with self._cond:
            self._paced = False
            self._cond.notify_all()

    def frame_tracked(self, index: int) -> None:
        """The processing thread has reached frame ``index`` (all earlier ones are done,
        their hints published)."""
        with self._cond:
            self._processing = max(self._processing, int(index))
            self._cond.notify_all()

    def publish(self, hint: NavigationHint | None) -> None:
        """A hint computed from the frame being processed now."""
        with self._cond:
            if hint is not None:
                self._hints.append((self._processing, hint))
                if len(self._hints) > 64:
                    del self._hints[:-32]
            self._cond.notify_all()

    def hint_for(self, rendering: int) -> NavigationHint | None:
        """The hint the operator acts on while frame ``rendering`` is drawn."""
        with self._cond:
            if not self._paced:
                return self._hints[-1][1] if self._hints else None
            ready = rendering - self.lag
            if ready >= 0 and not self._cond.wait_for(
                lambda: not self._paced or self._processing > ready, timeout=MAX_WAIT_S
            ):
                log.warning(
                    "sim camera: processing is %d frames behind for %g s; hints are no "
                    "longer paced by frames (this run is not reproducible)",
                    rendering - self._processing,
                    MAX_WAIT_S,
                )
                self._paced = False
            for stamp, hint in reversed(self._hints):
                if stamp <= ready or not self._paced:
                    return hint
            return None
