"""The IMU–camera clock offset, estimated from rotation and tracked over the session.

An IMU on its own clock (a gimbal's ms counter, a microcontroller's µs timer, a USB
latency the host stamps after the fact) is off the camera's by an offset that drifts with
the two oscillators (tens of ppm). Both sensors see the same rotation: the gyro measures
the camera's angular velocity, and consecutive tracked poses give it too. So, as
temporal calibration is done offline (Kalibr; Mair et al. 2011), the offset ``δ`` is the
shift that makes them agree:

* per pair of consecutive tracked frames ``k, k+1`` (camera clock): the mean body rate
  ``ω_k = log(R_kᵀ R_{k+1}) / Δt`` (camera frame; ``R = R_world←cam``);
* the gyro's mean over the same interval on the IMU clock, ``[t_k + δ, t_{k+1} + δ]``, from
  a running integral of the samples (trapezoids, linear between samples);
* ``J(δ) = Σ_k |ω_k − ω̄_gyro(δ)|²`` over a window of ``window_s`` of frames, minimised
  by a grid search over ``±search_s`` (1 ms steps) around the current estimate, then
  refined on a 0.05 ms grid and by a parabola through the three best points.

A window counts only when the camera turned enough (mean ``|ω|`` above
``min_rate_rad_s``) and ``J`` has a clear minimum. The window estimates (centre time,
``δ``) are fitted by a line, ``δ(t) = a + b (t − t₀)`` (``b`` is the drift), over the
last ``history_s``; with one window it is a constant. ``offset_ns(t)`` gives the current
model; :meth:`ClockSync.to_source` maps a camera time to the IMU clock. Measured on the
simulator (tests/test_clock_sync.py): a 40 ms offset with 100 ppm drift is recovered
within 1 ms.

When the two clocks have different epochs (an IMU counting from its power-on), the
first camera frame sets a prior: the newest IMU sample's time minus the frame's, if that
exceeds 60 s (the residual is then found by the search, as long as the reader's lag is
below ``search_s``).
"""

from __future__ import annotations

import itertools
import threading
from collections import deque

import numpy as np

from edge.geometry import axis_angle
from edge.types import ImuSample

# Clocks further apart than this count from other epochs (a device's time since its boot
# against the host's): the search then starts at the first gap seen. It is well above how
# far a paced source's IMU may run ahead of the frame being processed (a replay camera
# reads up to a queue of frames ahead: 8 s with one-second frames), so the same clock is
# never taken for another epoch.
EPOCH_GAP_NS = 60_000_000_000


class ClockSync:
    """Estimates ``offset(t) = t_imu − t_cam`` (ns) from gyro samples and camera rotations."""

    def __init__(
        self,
        window_s: float = 8.0,
        step_s: float = 2.0,
        search_s: float = 0.25,
        history_s: float = 120.0,
        min_rate_rad_s: float = 0.25,
        capacity: int = 60_000,
    ) -> None:
        self.window_ns = round(window_s * 1e9)
        self.step_ns = round(step_s * 1e9)
        self.search_ns = round(search_s * 1e9)
        self.history_ns = round(history_s * 1e9)
        self.min_rate = float(min_rate_rad_s)
        self._lock = threading.Lock()
        # IMU: times and the running integral of the gyro (rad), camera-frame axes
        self._t: deque[int] = deque(maxlen=capacity)
        self._cum: deque[tuple[float, float, float]] = deque(maxlen=capacity)
        self._last_w: np.ndarray | None = None
        # camera: (t_ns, R_world_cam)
        self._cam: deque[tuple[int, np.ndarray]] = deque()
        self._next_window_end: int | None = None
        self.estimates: list[tuple[int, float]] = []  # (window centre, camera ns; offset ns)
        self._a = 0.0
        self._b = 0.0
        self._t0 = 0
        self._prior = 0.0
        self._have_prior = False
        self.estimated = False

    # -- input -----------------------------------------------------------------------

    def push_imu(self, s: ImuSample) -> None:
        w = np.asarray(s.gyro, dtype=np.float64)
        t = int(s.t_ns)
        with self._lock:
            if self._t:
                dt = (t - self._t[-1]) * 1e-9
                if dt <= 0:
                    return
                assert self._last_w is not None
                c = self._cum[-1]
                inc = 0.5 * (w + self._last_w) * dt
                self._cum.append((c[0] + inc[0], c[1] + inc[1], c[2] + inc[2]))
            else:
                self._cum.append((0.0, 0.0, 0.0))
            self._t.append(t)
            self._last_w = w

    def push_camera(self, t_ns: int, R_world_cam: np.ndarray) -> None:
        """A tracked frame's orientation (mid-exposure time, camera clock)."""
        t = int(t_ns)
        with self._lock:
            if not self._have_prior and self._t:
                guess = float(self._t[-1] - t)
                # another epoch (seconds or more apart): start the search there
                self._prior = guess if abs(guess) > EPOCH_GAP_NS else 0.0
                self._a = self._prior
                self._have_prior = True
            if self._cam and t <= self._cam[-1][0]:
                return
            self._cam.append((t, np.asarray(R_world_cam, dtype=np.float64)))
            while self._cam and self._cam[0][0] < t - self.history_ns:
                self._cam.popleft()
            if self._next_window_end is None:
                self._next_window_end = self._cam[0][0] + self.window_ns
            if t < self._next_window_end:
                return
            self._next_window_end = t + self.step_ns
            window = [c for c in self._cam if c[0] >= t - self.window_ns]
            times = np.array(self._t, dtype=np.int64)
            cum = np.array(self._cum, dtype=np.float64)
        # only the IMU samples up to this frame's time: those the loop has waited for, so
        # the estimate does not depend on how far the IMU's thread happened to run ahead
        n = int(np.searchsorted(times, t, side="right"))
        times, cum = times[:n], cum[:n]
        est = self._estimate_window(window, times, cum)
        if est is not None:
            with self._lock:
                self.estimates.append(est)
                self._fit()

    # -- estimation --------------------------------------------------------------------

    def _model(self, t: float) -> float:
        return self._a + self._b * (t - self._t0)

    def _estimate_window(
        self, window: list[tuple[int, np.ndarray]], times: np.ndarray, cum: np.ndarray
    ) -> tuple[int, float] | None:
        if len(window) < 5 or len(times) < 10:
            return None
        t = np.array([c[0] for c in window], dtype=np.float64)
        dt = np.diff(t) * 1e-9
        w_cam = (
            np.array([axis_angle(a[1].T @ b[1]) for a, b in itertools.pairwise(window)])
            / dt[:, None]
        )
        if np.mean(np.linalg.norm(w_cam, axis=1)) < self.min_rate:
            return None
        centre = 0.5 * (t[0] + t[-1])
        guess = self._model(centre) if self.estimated else self._prior
        tf = times.astype(np.float64)

        def cost(deltas: np.ndarray) -> np.ndarray:
            lo = t[:-1][None, :] + deltas[:, None]
            hi = t[1:][None, :] + deltas[:, None]
            inside = (lo >= tf[0]) & (hi <= tf[-1])
            mean = np.empty((len(deltas), len(dt), 3))
            for ax in range(3):
                c_hi = np.interp(hi, tf, cum[:, ax])
                c_lo = np.interp(lo, tf, cum[:, ax])
                mean[..., ax] = (c_hi - c_lo) / dt[None, :]
            r = np.sum((mean - w_cam[None, :, :]) ** 2, axis=2)
            r = np.where(inside, r, np.nan)
            n = np.sum(inside, axis=1)
            out = np.nansum(r, axis=1) / np.maximum(n, 1)
            return np.where(n >= 0.8 * len(dt), out, np.inf)

        coarse = guess + np.arange(-self.search_ns, self.search_ns + 1, 1_000_000, dtype=np.float64)
        j = cost(coarse)
        if not np.isfinite(j).any():
            return None
        best = coarse[int(np.argmin(j))]
        fine = best + np.arange(-2_000_000, 2_000_001, 50_000, dtype=np.float64)
        jf = cost(fine)
        k = int(np.argmin(jf))
        if k == 0 or k == len(fine) - 1 or not np.isfinite(jf[k - 1 : k + 2]).all():
            return None
        y0, y1, y2 = jf[k - 1], jf[k], jf[k + 1]
        curv = y0 - 2 * y1 + y2
        if curv <= 0:
            return None
        shift = 0.5 * (y0 - y2) / curv  # parabola vertex, in steps
        # a clear minimum: the cost 2 ms away is well above the minimum
        if jf[max(0, k - 40)] < 1.05 * y1 and jf[min(len(jf) - 1, k + 40)] < 1.05 * y1:
            return None
        return int(centre), float(fine[k] + shift * 50_000)

    def _fit(self) -> None:
        est = self.estimates
        last_t = est[-1][0]
        use = [(t, d) for t, d in est if t >= last_t - self.history_ns]
        tt = np.array([u[0] for u in use], dtype=np.float64)
        dd = np.array([u[1] for u in use], dtype=np.float64)
        self._t0 = int(tt[-1])
        if len(use) >= 3 and tt[-1] - tt[0] > 1e9:
            b, a = np.polyfit(tt - self._t0, dd, 1)
            self._a, self._b = float(a), float(b)
        else:
            self._a, self._b = float(np.median(dd)), 0.0
        self.estimated = True

    # -- output ------------------------------------------------------------------------

    def offset_ns(self, t_cam_ns: int) -> int:
        """The current estimate of ``t_imu − t_cam`` at camera time ``t_cam_ns`` (the prior
        until a window has been estimated)."""
        with self._lock:
            return round(self._model(float(t_cam_ns)))

    def to_source(self, t_cam_ns: int) -> int:
        """Camera time → IMU time."""
        return int(t_cam_ns) + self.offset_ns(t_cam_ns)

    @property
    def drift_ppm(self) -> float:
        return self._b * 1e6

    def summary(self) -> dict[str, float]:
        """For the session summary: the offset now (ms), the drift (ppm), windows used."""
        with self._lock:
            t = self.estimates[-1][0] if self.estimates else 0
            return {
                "clock_offset_ms": self._model(float(t)) * 1e-6,
                "clock_drift_ppm": self._b * 1e6,
                "clock_windows": float(len(self.estimates)),
            }
