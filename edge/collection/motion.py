"""The motion monitor: IMU samples → speed figures, predicted motion blur and warnings.

Samples (:class:`edge.types.ImuSample`, camera frame: x right, y down, z forward; gyro
rad/s, specific force m/s²) are pushed from a reader thread with :meth:`MotionMonitor.push`;
the collection gates ask :meth:`MotionMonitor.state_at` per frame. Both take a lock; the
lookup is O(1) (a ring buffer and an index guess from the mean sample interval).

Figures at a frame time ``t`` (the middle of its exposure, ns on the IMU's clock):

* ``angular_speed_rad_s`` — ``|ω|`` low-passed by a first-order filter
  (``lowpass_hz``, default 15 Hz), at the last sample at or before ``t``.
* ``accel_excess_mps2`` — ``| |f| − g |``, low-passed likewise: the linear acceleration
  the accelerometer sees beyond gravity (a lower bound of ``|a|``; rotation-independent).
* ``blur_rot_px`` — predicted rotational blur at the image centre:
  ``focal_px · ∫ |ω_⊥| dt`` over the exposure ``[t − e/2, t + e/2]``, with
  ``ω_⊥ = (ω_x, ω_y)`` the rotation about the axes perpendicular to the optical axis. For
  a rate that is constant over the exposure this is ``|ω_⊥| · exposure_s · focal_px``.
  The integral comes from a running trapezoid sum of ``|ω_⊥|`` per sample, interpolated
  at the window ends and extrapolated with the last rate past the newest sample.
* ``blur_trans_px`` — translational blur ``|v_⊥| · exposure_s · focal_px / depth_m`` when a
  velocity estimate (camera frame, m/s; e.g. from successive marker poses) has been given
  with :meth:`MotionMonitor.set_velocity` and a depth (the marker distance) is passed to
  :meth:`state_at`; else 0.
* ``blur_px`` — the blur the gates use. Without a velocity estimate it is ``blur_rot_px``.
  With one it is the net displacement of the image centre (a point at ``depth_m``) over the
  exposure, rotation and translation combined with their signs:
  ``u̇ = f(−ω_y − v_x/d)``, ``v̇ = f(ω_x − v_y/d)`` (from ``Ẋ = −ω × X − v`` at
  ``X = (0, 0, d)``), integrated with the running sums of ``ω_x``, ``ω_y``. An operator
  who orbits the object while keeping it centred has a large ``blur_rot_px`` (the
  background smears) but a small ``blur_px`` (the object, at ``depth_m``, stays sharp).
* ``stale`` — no sample within ``stale_after_s`` before ``t`` (or none at all).

Warnings (:class:`edge.types.Alert`): ``too-fast-rotation`` (``angular_speed`` above
``max_angular_speed_rad_s``, or ``blur_px`` above ``max_motion_blur_px`` with
``blur_rot_px ≥ blur_trans_px``), ``too-fast-motion`` (``accel_excess`` above
``max_accel_excess_mps2``, or ``blur_px`` above ``max_motion_blur_px`` with translation the larger
term), ``imu-stale`` (then no other warning: nothing is known).
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass

import numpy as np

from edge.collection.clock_sync import ClockSync
from edge.errors import ConfigError
from edge.geometry import centre_shift_px
from edge.types import Alert, ImuSample

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class MotionLimits:
    """What "too fast" means — the one definition, shared by the monitor's warnings, the
    collection's motion gate and the ``[collect]`` config keys of the same names.

    ``max_angular_speed_rad_s`` (rad/s), ``max_accel_excess_mps2`` (m/s² beyond gravity),
    ``max_motion_blur_px`` (predicted blur length in pixels at the resolution the focal
    length refers to), ``stale_after_s`` (an IMU sample older than this is stale).
    """

    max_angular_speed_rad_s: float = 1.5
    max_accel_excess_mps2: float = 4.0
    max_motion_blur_px: float = 3.0
    stale_after_s: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "max_angular_speed_rad_s",
            "max_accel_excess_mps2",
            "max_motion_blur_px",
            "stale_after_s",
        ):
            if not getattr(self, name) > 0:
                raise ConfigError(f"motion limit {name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class MotionState:
    """The monitor's figures at ``t_ns`` (see the module docstring for definitions)."""

    t_ns: int
    angular_speed_rad_s: float
    blur_px: float
    accel_excess_mps2: float
    stale: bool
    blur_rot_px: float = 0.0
    blur_trans_px: float = 0.0
    age_s: float = math.inf

    def as_dict(self) -> dict[str, float]:
        """Figures for a dataset sample's ``motion`` field."""
        return {
            "angular_speed_rad_s": self.angular_speed_rad_s,
            "blur_px": self.blur_px,
            "blur_rot_px": self.blur_rot_px,
            "blur_trans_px": self.blur_trans_px,
            "accel_excess_mps2": self.accel_excess_mps2,
            "imu_age_s": self.age_s,
        }


class MotionMonitor:
    """Ring buffer of the last ``capacity`` samples and the figures derived from them.

    ``focal_px`` is the focal length in pixels at the resolution the blur figures refer to,
    ``exposure_s`` the exposure time of a frame, ``lowpass_hz`` the cut-off of the speed
    filters. Samples must be pushed in time order; out-of-order ones are counted and
    ignored.
    """

    def __init__(
        self,
        focal_px: float,
        exposure_s: float,
        limits: MotionLimits | None = None,
        lowpass_hz: float = 15.0,
        capacity: int = 4096,
        gravity_mps2: float = GRAVITY_MPS2,
        clock_sync: ClockSync | None = None,
    ) -> None:
        if not focal_px > 0 or not exposure_s >= 0:
            raise ConfigError(
                f"motion monitor: focal_px must be > 0 and exposure_s ≥ 0 "
                f"(got {focal_px}, {exposure_s})"
            )
        if capacity < 2 or not lowpass_hz > 0:
            raise ConfigError("motion monitor: capacity must be ≥ 2 and lowpass_hz > 0")
        self.focal_px = float(focal_px)
        self.exposure_s = float(exposure_s)
        self.limits = limits or MotionLimits()
        self.lowpass_hz = float(lowpass_hz)
        self.gravity = float(gravity_mps2)
        self.capacity = int(capacity)
        # plain lists: scalar access is several times cheaper than on numpy arrays
        self._t = [0] * self.capacity
        self._speed = [0.0] * self.capacity  # low-passed |ω|
        self._acc = [0.0] * self.capacity  # low-passed ||f| − g|
        self._perp = [0.0] * self.capacity  # raw |ω_⊥|
        self._cum = [0.0] * self.capacity  # ∫|ω_⊥| dt (rad) since the first sample
        self._cx = [0.0] * self.capacity  # ∫ω_x dt (rad)
        self._cy = [0.0] * self.capacity  # ∫ω_y dt (rad)
        self._wx = [0.0] * self.capacity
        self._wy = [0.0] * self.capacity
        self._n = 0  # samples pushed (index of the next one)
        self.out_of_order = 0
        self._vel: tuple[int, np.ndarray] | None = None
        self._lock = threading.Lock()
        self.clock_sync = clock_sync
        self._notes: collections.deque[Alert] = collections.deque(maxlen=64)
        self._offset_announced = False

    # -- input --------------------------------------------------------------------------

    def push(self, sample: ImuSample) -> None:
        """Add one sample (thread-safe; cheap). ``sample.t_ns`` is on the IMU's clock."""
        if self.clock_sync is not None:
            self.clock_sync.push_imu(sample)
        g = sample.gyro
        a = sample.accel
        wx, wy, wz = float(g[0]), float(g[1]), float(g[2])
        speed = math.sqrt(wx * wx + wy * wy + wz * wz)
        perp = math.sqrt(wx * wx + wy * wy)
        excess = abs(
            math.sqrt(float(a[0]) ** 2 + float(a[1]) ** 2 + float(a[2]) ** 2) - self.gravity
        )
        t = int(sample.t_ns)
        with self._lock:
            n = self._n
            cap = self.capacity
            if n == 0:
                i = 0
                self._speed[i], self._acc[i], self._cum[i] = speed, excess, 0.0
                self._cx[i] = self._cy[i] = 0.0
            else:
                j = (n - 1) % cap
                dt = (t - (self._t[j])) * 1e-9
                if dt <= 0:
                    self.out_of_order += 1
                    return
                alpha = 1.0 - math.exp(-2.0 * math.pi * self.lowpass_hz * dt)
                i = n % cap
                self._speed[i] = self._speed[j] + alpha * (speed - self._speed[j])
                self._acc[i] = self._acc[j] + alpha * (excess - self._acc[j])
                self._cum[i] = self._cum[j] + 0.5 * (perp + self._perp[j]) * dt
                self._cx[i] = self._cx[j] + 0.5 * (wx + self._wx[j]) * dt
                self._cy[i] = self._cy[j] + 0.5 * (wy + self._wy[j]) * dt
            self._t[i] = t
            self._perp[i] = perp
            self._wx[i] = wx
            self._wy[i] = wy
            self._n = n + 1

    def observe_camera(self, t_ns: int, R_world_cam: np.ndarray) -> None:
        """A tracked frame's orientation (camera clock): what the clock offset between the
        IMU and the camera is estimated from (:mod:`edge.collection.clock_sync`). The first
        estimate is announced once as an ``imu-clock-offset`` info alert."""
        cs = self.clock_sync
        if cs is None:
            return
        cs.push_camera(t_ns, R_world_cam)
        if cs.estimated and not self._offset_announced:
            self._offset_announced = True
            off = cs.offset_ns(t_ns) * 1e-6
            self.note(
                Alert(
                    "imu-clock-offset",
                    f"IMU clock {abs(off):.1f} ms {'ahead of' if off >= 0 else 'behind'} the "
                    "camera's; samples aligned to the frames",
                    int(t_ns),
                    "info",
                )
            )

    def note(self, alert: Alert) -> None:
        """Queue an alert about the source itself (connection lost / back, clock offset)
        for the session to raise (thread-safe)."""
        self._notes.append(alert)

    def take_notes(self) -> list[Alert]:
        """The queued source alerts since the last call."""
        out = []
        while self._notes:
            out.append(self._notes.popleft())
        return out

    def set_velocity(self, t_ns: int, velocity_cam_mps: np.ndarray) -> None:
        """A translational velocity estimate (camera frame, m/s) valid at ``t_ns``."""
        with self._lock:
            self._vel = (int(t_ns), np.asarray(velocity_cam_mps, dtype=np.float64).reshape(3))

    # -- lookups ------------------------------------------------------------------------

    def _index_at(self, t: int) -> int | None:
        """Logical index of the last sample at or before ``t`` (None if before all)."""
        n = self._n
        cap = self.capacity
        first = max(0, n - cap)
        last = n - 1
        t_last = self._t[last % cap]
        if t >= t_last:
            return last
        t_first = self._t[first % cap]
        if t < t_first:
            return None
        # guess from the mean interval, then walk (a step or two for a regular stream)
        span = last - first
        k = first + int((t - t_first) * span / max(1, t_last - t_first))
        k = min(max(k, first), last)
        while k < last and (self._t[(k + 1) % cap]) <= t:
            k += 1
        while k > first and (self._t[k % cap]) > t:
            k -= 1
        return k

    def _cum_at(self, t: int, k: int | None) -> tuple[float, float, float]:
        """``(∫|ω_⊥|, ∫ω_x, ∫ω_y)`` dt from the first sample to ``t`` (linear between
        samples, the last rate past the newest sample, the oldest value before it)."""
        cap = self.capacity
        if k is None:
            i = max(0, self._n - cap) % cap
            return float(self._cum[i]), float(self._cx[i]), float(self._cy[i])
        i = k % cap
        tk = self._t[i]
        if k == self._n - 1:
            dt = (t - tk) * 1e-9
            return (
                float(self._cum[i] + self._perp[i] * dt),
                float(self._cx[i] + self._wx[i] * dt),
                float(self._cy[i] + self._wy[i] * dt),
            )
        j = (k + 1) % cap
        f = (t - tk) / ((self._t[j]) - tk)
        return (
            float(self._cum[i] + f * (self._cum[j] - self._cum[i])),
            float(self._cx[i] + f * (self._cx[j] - self._cx[i])),
            float(self._cy[i] + f * (self._cy[j] - self._cy[i])),
        )

    def state_at(self, t_ns: int, depth_m: float | None = None) -> MotionState:
        """The figures for a frame whose exposure is centred at ``t_ns`` (thread-safe, O(1)).

        ``depth_m`` (e.g. the tracked marker distance) enables the translational blur term.
        ``t_ns`` is on the camera's clock; with a clock sync it is mapped onto the IMU's
        (``t_imu = t + offset(t)``) before the lookup, and the state keeps ``t_ns``.
        """
        t = int(t_ns)
        tq = self.clock_sync.to_source(t) if self.clock_sync is not None else t
        th = self.limits
        with self._lock:
            if self._n == 0:
                return MotionState(t, 0.0, 0.0, 0.0, True)
            k = self._index_at(tq)
            if k is None:
                return MotionState(t, 0.0, 0.0, 0.0, True)
            i = k % self.capacity
            age = (tq - (self._t[i])) * 1e-9
            half = round(self.exposure_s * 0.5e9)
            lo = tq - half
            hi = tq + half
            a_hi = self._cum_at(hi, self._index_at(hi))
            a_lo = self._cum_at(lo, self._index_at(lo))
            speed = float(self._speed[i])
            acc = float(self._acc[i])
            vel = self._vel
        f = self.focal_px
        blur_rot = f * max(0.0, a_hi[0] - a_lo[0])
        blur_trans = 0.0
        blur = blur_rot
        fresh = vel is not None and abs(t - vel[0]) * 1e-9 <= th.stale_after_s
        if fresh and depth_m is not None and depth_m > 0:
            assert vel is not None
            vx, vy = float(vel[1][0]), float(vel[1][1])
            e = self.exposure_s
            blur_trans = math.hypot(vx, vy) * e * f / depth_m
            # net motion of the centre pixel: u̇ = f(−ω_y − v_x/d), v̇ = f(ω_x − v_y/d)
            blur = centre_shift_px(a_hi[1] - a_lo[1], a_hi[2] - a_lo[2], vx * e, vy * e, depth_m, f)
        return MotionState(
            t_ns=t,
            angular_speed_rad_s=speed,
            blur_px=blur,
            accel_excess_mps2=acc,
            stale=age > th.stale_after_s,
            blur_rot_px=blur_rot,
            blur_trans_px=blur_trans,
            age_s=age,
        )

    # -- warnings -----------------------------------------------------------------------

    def alerts(self, t_ns: int | None = None, state: MotionState | None = None) -> list[Alert]:
        """Warnings at ``t_ns`` (or for an already computed ``state``)."""
        if state is None:
            if t_ns is None:
                raise ValueError("alerts() needs t_ns or state")
            state = self.state_at(t_ns)
        th = self.limits
        out: list[Alert] = []
        t = state.t_ns
        if state.stale:
            msg = (
                "no IMU data yet"
                if not math.isfinite(state.age_s)
                else f"no IMU sample for {state.age_s:.2f} s (limit {th.stale_after_s:g} s)"
            )
            out.append(Alert("imu-stale", msg, t))
            return out
        blurred = state.blur_px > th.max_motion_blur_px
        rot_blur = blurred and state.blur_rot_px >= state.blur_trans_px
        if state.angular_speed_rad_s > th.max_angular_speed_rad_s or rot_blur:
            out.append(
                Alert(
                    "too-fast-rotation",
                    f"turning too fast: {state.angular_speed_rad_s:.2f} rad/s, predicted blur "
                    f"{state.blur_px:.1f} px (limits {th.max_angular_speed_rad_s:g} rad/s, "
                    f"{th.max_motion_blur_px:g} px)",
                    t,
                )
            )
        if state.accel_excess_mps2 > th.max_accel_excess_mps2 or (blurred and not rot_blur):
            out.append(
                Alert(
                    "too-fast-motion",
                    f"moving too fast: {state.accel_excess_mps2:.1f} m/s² beyond gravity, "
                    f"predicted blur {state.blur_px:.1f} px (limits "
                    f"{th.max_accel_excess_mps2:g} m/s², {th.max_motion_blur_px:g} px)",
                    t,
                )
            )
        return out

    def gate(self, t_ns: int, depth_m: float | None = None) -> tuple[bool, str | None, MotionState]:
        """For the collection gates: ``(ok, reason code or None, state)``. A stale IMU does
        not reject (no information is not bad motion) but is reported by :meth:`alerts`."""
        st = self.state_at(t_ns, depth_m)
        if st.stale:
            return True, None, st
        for a in self.alerts(state=st):
            return False, a.code, st
        return True, None, st

    def __len__(self) -> int:
        return min(self._n, self.capacity)
