"""``replay-imu``: the IMU samples of the MCAP recording the ``replay`` camera plays.

It pairs with the session's camera (the loop puts it on ``ctx.camera`` before building
the motion source), which reads the recording and hands over the IMU samples it meets.
Paced like the simulated IMU: with a camera that is not live, the loop calls
:meth:`ReplayImu.follow` and a sample is released once it is at most ``lead_s`` ahead of
the newest captured frame (so the IMU never runs far ahead of the frames, as in the
session that was recorded); with ``realtime`` playback a sample is released when its
time comes on the wall clock, on the camera's schedule.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from edge import ConfigError, ImuSample, MotionSourceError, PluginContext
from plugins.replay.camera import ReplayCamera
from plugins.replay.mcap_source import ImuBuffer


class ReplayImu:
    """See the module docstring."""

    def __init__(self, ctx: PluginContext) -> None:
        camera = ctx.camera
        if not isinstance(camera, ReplayCamera) or not camera.is_recording:
            raise ConfigError(
                "motion source replay-imu plays the IMU of an MCAP recording: use it with "
                "--camera replay --set camera.replay.path=FILE.mcap"
            )
        self.camera = camera
        self._buffer: ImuBuffer | None = None
        self._clock: Callable[[], int | None] | None = None
        self._lead_ns = 0
        self.samples = 0

    def open(self) -> None:
        self._buffer = self.camera.imu_buffer()
        if self._buffer is None:
            raise MotionSourceError("replay-imu: the replay camera is not open")

    def follow(self, clock: Callable[[], int | None], lead_s: float = 0.05) -> None:
        """Release a sample only once ``sample.t_ns <= clock() + lead_s``."""
        self._clock = clock
        self._lead_ns = round(lead_s * 1e9)

    def _due(self, sample: ImuSample) -> bool:
        if self._clock is not None:
            now = self._clock()
            return now is not None and sample.t_ns <= now + self._lead_ns
        if self.camera.live:
            t0 = self.camera.t_start()
            return t0 is not None and time.monotonic() >= t0 + sample.t_ns / 1e9
        return True

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """The next sample once it is due (see :meth:`follow`), else None after
        ``timeout_s``; None for good at the end of the recording."""
        buf = self._buffer
        if buf is None:
            raise MotionSourceError("replay-imu: read() before open()")
        deadline = time.monotonic() + timeout_s
        while True:
            sample = buf.peek(max(0.0, deadline - time.monotonic()))
            if sample is None:
                return None
            if self._due(sample):
                buf.pop()
                self.samples += 1
                return sample
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.002)

    def close(self) -> None:
        self._buffer = None

    def stats(self) -> dict[str, int]:
        return {"imu_samples": self.samples}
