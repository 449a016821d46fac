"""What every simulated trajectory shares: the scene layout, the ``Trajectory`` protocol, the
human-like motion model and the base of the continuous kinds (issue 3).

The kinds live in their own modules of :mod:`plugins.sim.trajectory` (traditional, guided,
random views, scripted); :func:`plugins.sim.trajectory.make_trajectory` builds one by name.

Frames and units
----------------
* World frame: z up, floor at z = 0, metres. ``SceneLayout.T_world_mcs`` places the primary
  rig's MCS (the marker lies face up on the floor) in it.
* :meth:`Trajectory.pose` returns ``(R_world←cam, position_world)`` for an OpenCV camera
  (x right, y down, z forward). Time ``t_s`` is seconds on the simulator's clock; frames and
  IMU samples are stamped ``t_ns = t_ns_of(t_s)`` on the same clock.
* :meth:`Trajectory.kinematics` gives velocity and acceleration (world frame, m/s, m/s²)
  and the angular velocity in the camera (body) frame (rad/s), by central differences of
  :meth:`pose` on a fine step (exact to O(h²); the motion is C² by construction).

Human-like motion (:class:`HumanMotion`, every continuous kind)
----------------------------------------------------------------
The base path is a chain of *moves* in spherical coordinates ``(azimuth, elevation,
radius)`` around the target (so a walk goes *around* the object, not through it), each
with a minimum-jerk time profile ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (zero velocity and
acceleration at both ends: the operator starts and stops smoothly), separated by random
pauses. On top: hand tremor (a sum of sinusoids in the 8–12 Hz band, position and
rotation), slow aim and roll jitter (0.05–0.5 Hz) and occasional fast swings (the aim
pans away and back with a minimum-jerk bump; they exercise the motion warnings). All
randomness comes from ``numpy.random.default_rng`` seeded by ``seed``.

Every base path is checked against ``SceneLayout``: cameras stay above the floor, inside
``bounds_min``/``bounds_max`` and out of the obstacle boxes, each with ``margin_m``
clearance (tremor is < 1 mm, far inside the margin).
"""

from __future__ import annotations

import abc
import bisect
import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Protocol, cast, runtime_checkable

import numpy as np

from edge import ConfigError, geometry

# Default finite-difference half steps (seconds) for derivatives of the pose.
ROT_STEP_S = 2e-4
POS_STEP_S = 1e-3


def t_ns_of(t_s: float) -> int:
    """Timestamp in integer nanoseconds of simulator time ``t_s`` (seconds), rounded.

    Rounding (rather than truncating) keeps ``k / rate`` sample times exact: a plain
    ``int(0.005 * 1e9)`` gives 4 999 999.
    """
    return round(t_s * 1e9)


@dataclass
class SceneLayout:
    """What trajectories need to know about a scene (world frame: z up, floor z = 0, m).

    ``target_world`` is the object reference point (the virtual balls' centre);
    ``T_world_mcs`` the 4×4 pose of the primary rig's MCS; the camera must stay inside the
    axis-aligned box ``bounds_min``–``bounds_max`` and out of every ``obstacles`` box
    ``(min_corner, max_corner)``; ``shells_m`` are the distance shells (ball radii);
    ``markers`` the primary rig's outermost squares as ``(centre, face normal, side)``
    (world, m) — an operator keeps one of them in view; empty = one 100 mm square at the
    MCS origin facing MCS +z.
    """

    target_world: np.ndarray
    T_world_mcs: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    obstacles: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    shells_m: tuple[float, ...] = (0.5, 1.0, 2.0)
    markers: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.target_world = np.asarray(self.target_world, dtype=np.float64).reshape(3)
        self.T_world_mcs = np.asarray(self.T_world_mcs, dtype=np.float64).reshape(4, 4)
        self.bounds_min = np.asarray(self.bounds_min, dtype=np.float64).reshape(3)
        self.bounds_max = np.asarray(self.bounds_max, dtype=np.float64).reshape(3)
        self.obstacles = [
            (
                np.asarray(lo, dtype=np.float64).reshape(3),
                np.asarray(hi, dtype=np.float64).reshape(3),
            )
            for lo, hi in self.obstacles
        ]
        self.shells_m = tuple(float(s) for s in self.shells_m)
        if not self.markers:
            self.markers = [(self.T_world_mcs[:3, 3].copy(), self.T_world_mcs[:3, 2].copy(), 0.1)]
        self.markers = [
            (np.asarray(c, np.float64).reshape(3), np.asarray(n, np.float64).reshape(3), float(s))
            for c, n, s in self.markers
        ]
        if np.any(self.bounds_max <= self.bounds_min):
            raise ConfigError(
                f"scene layout: bounds_max {self.bounds_max.tolist()} must exceed "
                f"bounds_min {self.bounds_min.tolist()} on every axis"
            )
        if not self.shells_m or min(self.shells_m) <= 0:
            raise ConfigError(f"scene layout: shells_m must be positive radii, got {self.shells_m}")

    def is_free(self, p: np.ndarray, margin_m: float = 0.05) -> bool:
        """True if position ``p`` (world, m) is above the floor, inside the bounds and out of
        every obstacle, each with ``margin_m`` clearance."""
        p = np.asarray(p, dtype=np.float64)
        if p[2] < margin_m:
            return False
        if np.any(p < self.bounds_min + margin_m) or np.any(p > self.bounds_max - margin_m):
            return False
        return all(
            not (np.all(p > lo - margin_m) and np.all(p < hi + margin_m))
            for lo, hi in self.obstacles
        )

    def occluded(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the segment from ``a`` to ``b`` (world, m) passes through an obstacle box
        (slab test; the boxes are the parts' bounding boxes, so this errs towards hidden)."""
        a = np.asarray(a, np.float64)
        d = np.asarray(b, np.float64) - a
        for lo, hi in self.obstacles:
            t0, t1 = 0.0, 1.0
            for i in range(3):
                if abs(d[i]) < 1e-12:
                    if a[i] < lo[i] or a[i] > hi[i]:
                        break
                    continue
                u, v = (lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]
                t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
                if t0 > t1:
                    break
            else:
                return True
        return False

    def mcs_to_world(self, x_mcs: np.ndarray) -> np.ndarray:
        """A point in MCS coordinates (m) to world coordinates (m)."""
        return cast(
            "np.ndarray",
            self.T_world_mcs[:3, :3] @ np.asarray(x_mcs, dtype=np.float64).reshape(3)
            + (self.T_world_mcs[:3, 3]),
        )


@dataclass(frozen=True)
class Kinematics:
    """True motion of the camera at one instant.

    ``R_world_cam`` (3×3) and ``position`` (world, m) as :meth:`Trajectory.pose`;
    ``velocity`` (m/s) and ``accel`` (m/s²) in the world frame of the point
    ``position + R_world_cam @ lever_arm`` (the camera centre unless a lever arm was
    asked for); ``omega_cam`` the angular velocity in the camera frame (rad/s).
    """

    t_s: float
    R_world_cam: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    omega_cam: np.ndarray


@runtime_checkable
class Trajectory(Protocol):
    """A camera path. ``duration_s`` is ``math.inf`` for open-ended (guided) paths."""

    duration_s: float
    fps: float
    static_views: bool

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R_world←cam, position_world)`` at time ``t_s`` (s)."""

    def kinematics(self, t_s: float, lever_arm_cam: np.ndarray | None = None) -> Kinematics:
        """Velocity, acceleration and angular velocity at ``t_s``."""

    def frame_times(self, n: int | None = None) -> np.ndarray:
        """Suggested frame times (s) at ``fps``; ``n`` frames (required if open-ended)."""


@dataclass(frozen=True)
class HumanMotion:
    """Parameters of the human-like motion (all continuous kinds).

    ``speed_mps``: mean speed of a move (the minimum-jerk peak is 1.875× that).
    ``turn_rate_rad_s``: mean rate at which the view direction from the target may turn
    during a move; close to the object this, not the walking speed, sets the pace.
    ``tremor_m`` / ``tremor_rad``: RMS of the hand tremor per axis (position m, rotation
    rad) in the band ``tremor_band_hz``. ``aim_jitter_rad`` / ``roll_jitter_rad``: RMS of the
    slow aim and roll wobble (0.05–0.5 Hz). ``pause_prob``: chance of a pause after a move,
    lasting ``pause_s`` (min, max) seconds. ``swing_rate_hz``: mean number of fast swings
    per second; each pans the aim by ``swing_amplitude_rad`` and back in
    ``swing_duration_s`` (peak angular speed ≈ 3.75·amplitude/duration).
    """

    speed_mps: float = 0.35
    turn_rate_rad_s: float = 0.5
    tremor_m: float = 5e-5
    tremor_rad: float = 5e-4
    tremor_band_hz: tuple[float, float] = (8.0, 12.0)
    aim_jitter_rad: float = 0.02
    roll_jitter_rad: float = 0.03
    pause_prob: float = 0.25
    pause_s: tuple[float, float] = (0.4, 1.5)
    swing_rate_hz: float = 1.0 / 12.0
    swing_amplitude_rad: float = 0.5
    swing_duration_s: float = 0.45

    def __post_init__(self) -> None:
        if self.speed_mps <= 0:
            raise ConfigError(f"trajectory speed_mps must be > 0, got {self.speed_mps}")
        if self.turn_rate_rad_s <= 0:
            raise ConfigError(f"turn_rate_rad_s must be > 0, got {self.turn_rate_rad_s}")
        if self.swing_duration_s <= 0:
            raise ConfigError(f"swing_duration_s must be > 0, got {self.swing_duration_s}")
        lo, hi = self.tremor_band_hz
        if not 0 < lo <= hi:
            raise ConfigError(f"tremor_band_hz must be (low, high) with 0 < low <= high: {lo, hi}")


def minimum_jerk(tau: float) -> float:
    """Minimum-jerk profile ``s(τ)`` on [0, 1]: s(0)=0, s(1)=1, s' = s'' = 0 at both ends."""
    tau = min(1.0, max(0.0, tau))
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


class _BandNoise:
    """Smooth band-limited noise: per dimension a sum of sinusoids with random frequencies
    in ``band_hz`` and random phases, scaled to the requested RMS."""

    def __init__(
        self,
        rng: np.random.Generator,
        dims: int,
        band_hz: tuple[float, float],
        rms: float,
        n: int = 6,
    ) -> None:
        self.freq = 2.0 * np.pi * rng.uniform(band_hz[0], band_hz[1], size=(dims, n))
        self.phase = rng.uniform(0.0, 2.0 * np.pi, size=(dims, n))
        self.amp = rms / math.sqrt(n / 2.0) if n else 0.0

    def __call__(self, t: float) -> np.ndarray:
        if self.amp == 0.0:
            return np.zeros(self.freq.shape[0])
        return cast("np.ndarray", self.amp * np.sin(self.freq * t + self.phase).sum(axis=1))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def look_at_fast(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """:func:`edge.geometry.look_at` with world up = +z (same convention, ~5× faster: no
    ``np.cross``); falls back to it when looking straight up or down."""
    z = np.asarray(target, dtype=np.float64) - eye
    z = z / math.sqrt(z @ z)
    x = np.array([z[1], -z[0], 0.0])  # z × (0, 0, 1)
    n = math.sqrt(x @ x)
    if n < 1e-9:
        return geometry.look_at(eye, target)
    x /= n
    return np.stack([x, _cross(z, x), z], axis=1)


def sph_to_cart(center: np.ndarray, sph: np.ndarray) -> np.ndarray:
    az, el, r = sph
    ce = math.cos(el)
    return cast(
        "np.ndarray", center + r * np.array([ce * math.cos(az), ce * math.sin(az), math.sin(el)])
    )


def cart_to_sph(center: np.ndarray, p: np.ndarray) -> np.ndarray:
    d = np.asarray(p, dtype=np.float64) - center
    r = float(np.linalg.norm(d))
    if r < 1e-9:
        return np.array([0.0, 0.0, 0.0])
    return np.array([math.atan2(d[1], d[0]), math.asin(max(-1.0, min(1.0, d[2] / r))), r])


@dataclass(frozen=True)
class _Move:
    """From ``a`` to ``b`` (azimuth, elevation, radius) between ``t0`` and ``t1`` (s).

    A pause is a move with ``a == b``."""

    t0: float
    t1: float
    a: np.ndarray
    b: np.ndarray

    def at(self, t: float) -> np.ndarray:
        s = minimum_jerk((t - self.t0) / (self.t1 - self.t0))
        return cast("np.ndarray", self.a + (self.b - self.a) * s)


class HandheldTrajectory(abc.ABC):
    """Base of the continuous kinds: base path + tremor + aim jitter + swings."""

    fps: float = 30.0
    static_views: bool = False
    duration_s: float = math.inf

    def __init__(
        self, layout: SceneLayout | None, motion: HumanMotion, seed: int, margin_m: float = 0.05
    ) -> None:
        self.layout = layout
        self.motion = motion
        self.seed = int(seed)
        self.margin_m = float(margin_m)
        rng = np.random.default_rng([self.seed, 7])
        self._tremor_pos = _BandNoise(rng, 3, motion.tremor_band_hz, motion.tremor_m)
        self._tremor_rot = _BandNoise(rng, 3, motion.tremor_band_hz, motion.tremor_rad)
        self._aim = _BandNoise(rng, 2, (0.05, 0.5), motion.aim_jitter_rad, n=4)
        self._roll = _BandNoise(rng, 1, (0.05, 0.3), motion.roll_jitter_rad, n=3)
        self._swing_cache: dict[int, list[tuple[float, np.ndarray]]] = {}

    # -- to be provided by the kinds ----------------------------------------------------

    @abc.abstractmethod
    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Base path: (camera position, look-at point), world frame, metres."""

    # -- swings -------------------------------------------------------------------------

    _SWING_BIN_S = 10.0

    def _swings_in_bin(self, k: int) -> list[tuple[float, np.ndarray]]:
        cached = self._swing_cache.get(k)
        if cached is not None:
            return cached
        m = self.motion
        out: list[tuple[float, np.ndarray]] = []
        if m.swing_rate_hz > 0 and m.swing_amplitude_rad > 0 and k >= 0:
            rng = np.random.default_rng([self.seed, 11, k])
            n = rng.poisson(m.swing_rate_hz * self._SWING_BIN_S)
            starts = np.sort(rng.uniform(0.0, self._SWING_BIN_S - m.swing_duration_s, size=n))
            last = -math.inf
            for s in starts:
                t0 = k * self._SWING_BIN_S + float(s)
                if t0 < last + 2.0 * m.swing_duration_s or t0 < 1.0:
                    continue  # keep swings apart, and none in the first second
                ang = rng.uniform(0.0, 2.0 * np.pi)
                # mostly pans (about camera y), sometimes tilts (about camera x)
                axis = np.array([0.35 * math.sin(ang), math.cos(ang), 0.0])
                axis /= np.linalg.norm(axis)
                amp = m.swing_amplitude_rad * rng.uniform(0.7, 1.0)
                out.append((t0, axis * amp))
                last = t0
        self._swing_cache[k] = out
        return out

    def swing_times(self, t_end: float) -> list[tuple[float, float]]:
        """``(start, end)`` seconds of every fast swing that starts before ``t_end``."""
        out = []
        for k in range(int(t_end // self._SWING_BIN_S) + 1):
            for t0, _ in self._swings_in_bin(k):
                if t0 < t_end:
                    out.append((t0, t0 + self.motion.swing_duration_s))
        return out

    def _swing(self, t: float) -> np.ndarray:
        d = self.motion.swing_duration_s
        rot = np.zeros(3)
        k = int(t // self._SWING_BIN_S)
        for kk in (k - 1, k):
            for t0, vec in self._swings_in_bin(kk):
                tau = (t - t0) / d
                if 0.0 < tau < 1.0:
                    bump = minimum_jerk(2 * tau) if tau < 0.5 else minimum_jerk(2 - 2 * tau)
                    rot += vec * bump
        return rot

    # -- the public surface -------------------------------------------------------------

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R_world←cam, position_world)`` at ``t_s`` seconds (OpenCV camera axes)."""
        t = float(t_s)
        p, look = self._base(t)
        p = p + self._tremor_pos(t)
        R = look_at_fast(p, look)
        aim = self._aim(t)
        rvec = np.array([aim[0], aim[1], self._roll(t)[0]]) + self._tremor_rot(t) + self._swing(t)
        return R @ geometry.rodrigues(rvec), p

    def kinematics(self, t_s: float, lever_arm_cam: np.ndarray | None = None) -> Kinematics:
        """True motion at ``t_s`` by central differences (see module docstring)."""
        return kinematics_by_differences(self, t_s, lever_arm_cam)

    def frame_times(self, n: int | None = None) -> np.ndarray:
        """Frame times (s) at ``fps`` from 0; ``n`` frames, or every frame in the duration."""
        if n is None:
            if not math.isfinite(self.duration_s):
                raise ConfigError("an open-ended (guided) trajectory needs a frame count")
            n = math.floor(self.duration_s * self.fps + 1e-9)
        return np.arange(int(n), dtype=np.float64) / self.fps

    # -- path planning helpers (shared by traditional and guided) ----------------------

    def _free(self, p: np.ndarray) -> bool:
        return self.layout is None or self.layout.is_free(p, self.margin_m)

    def _feasible_sph(
        self, sph: np.ndarray, min_radius: float, max_raise: float = 0.6
    ) -> np.ndarray | None:
        """The nearest reachable variant of a spherical position: same radius at a higher
        elevation first, then shorter radii (a person who cannot step further back)."""
        assert self.layout is not None
        c = self.layout.target_world
        az, el, r = (float(v) for v in sph)
        # the same radius, a little further out (around a big object), then closer
        radii = [r, 1.15 * r, 1.3 * r, *np.linspace(r, min_radius, 8)[1:]]
        for rr in radii:
            for del_ in (0.0, 0.15, 0.3, 0.45, 0.6, -0.1):
                if del_ > max_raise + 1e-9:
                    continue
                e = min(math.radians(75.0), max(math.radians(2.0), el + del_))
                cand = np.array([az, e, rr])
                if self._free(sph_to_cart(c, cand)):
                    return cand
        return None

    def _move_ok(self, a: np.ndarray, b: np.ndarray, n: int = 32) -> bool:
        assert self.layout is not None
        c = self.layout.target_world
        return all(self._free(sph_to_cart(c, a + (b - a) * s)) for s in np.linspace(0, 1, n))

    def _move_duration(self, a: np.ndarray, b: np.ndarray) -> float:
        assert self.layout is not None
        c = self.layout.target_world
        pts = [sph_to_cart(c, a + (b - a) * s) for s in np.linspace(0, 1, 17)]
        length = sum(float(np.linalg.norm(q - p)) for p, q in itertools.pairwise(pts))
        da, db = pts[0] - c, pts[-1] - c
        cosang = float(da @ db) / max(1e-12, float(np.linalg.norm(da) * np.linalg.norm(db)))
        turn = math.acos(max(-1.0, min(1.0, cosang)))
        m = self.motion
        return max(0.5, length / m.speed_mps, turn / m.turn_rate_rad_s)


def kinematics_by_differences(
    traj: Any,
    t_s: float,
    lever_arm_cam: np.ndarray | None = None,
    rot_step_s: float = ROT_STEP_S,
    pos_step_s: float = POS_STEP_S,
) -> Kinematics:
    """Velocity, acceleration (world) and body angular velocity of ``traj`` at ``t_s`` by
    central differences of ``traj.pose``: ``ω = log(R(t−h)ᵀ R(t+h)) / 2h`` and
    ``a = (p(t+h) − 2p(t) + p(t−h)) / h²`` of the point ``p + R·lever_arm``."""
    t = float(t_s)
    arm = None if lever_arm_cam is None else np.asarray(lever_arm_cam, dtype=np.float64).reshape(3)

    def point(tt: float) -> tuple[np.ndarray, np.ndarray]:
        R, p = traj.pose(tt)
        return R, (p if arm is None else p + R @ arm)

    R0, p0 = point(t)
    Rm, _ = traj.pose(t - rot_step_s)
    Rp, _ = traj.pose(t + rot_step_s)
    omega = geometry.axis_angle(Rm.T @ Rp) / (2.0 * rot_step_s)
    _, pm = point(t - pos_step_s)
    _, pp = point(t + pos_step_s)
    v = (pp - pm) / (2.0 * pos_step_s)
    a = (pp - 2.0 * p0 + pm) / (pos_step_s * pos_step_s)
    return Kinematics(t, R0, p0, v, a, omega)


class MoveChain(HandheldTrajectory):
    """A continuous trajectory made of :class:`_Move` segments around the target."""

    def __init__(
        self, layout: SceneLayout, motion: HumanMotion, seed: int, margin_m: float
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        self._moves: list[_Move] = []
        self._starts: list[float] = []

    def _append(self, b: np.ndarray, duration: float) -> None:
        a = self._moves[-1].b if self._moves else b
        t0 = self._moves[-1].t1 if self._moves else 0.0
        self._moves.append(_Move(t0, t0 + duration, np.array(a, float), np.array(b, float)))
        self._starts.append(t0)

    def _end_time(self) -> float:
        return self._moves[-1].t1 if self._moves else 0.0

    def _sph_at(self, t: float) -> np.ndarray:
        i = bisect.bisect_right(self._starts, t) - 1
        i = max(0, min(i, len(self._moves) - 1))
        return self._moves[i].at(t)

    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        assert self.layout is not None
        c = self.layout.target_world
        return sph_to_cart(c, self._sph_at(t)), c

    def _maybe_pause(self, rng: np.random.Generator) -> None:
        m = self.motion
        if self._moves and rng.uniform() < m.pause_prob:
            self._append(self._moves[-1].b, float(rng.uniform(*m.pause_s)))

    def _step_out(self, goal: np.ndarray, min_radius: float) -> bool:
        """Go from the current position to ``goal`` (azimuth, elevation, radius): walk along
        the current shell in 20° steps (both ways, azimuth taken modulo 2π) until a direct
        move to ``goal`` is free, then take it. False (nothing appended) if none is."""
        assert self.layout is not None
        cur = self._moves[-1].b
        step = math.radians(20.0)
        paths: dict[float, list[np.ndarray]] = {1.0: [cur], -1.0: [cur]}
        for k in range(19):
            for sign, path in paths.items():
                here = path[-1]
                if k:
                    nxt = self._feasible_sph(
                        np.array([here[0] + sign * step, here[1], here[2]]),
                        max(min_radius, 0.85 * here[2]),
                    )
                    if nxt is None or not self._move_ok(here, nxt, n=8):
                        continue
                    path.append(nxt)
                    here = nxt
                end = goal.copy()
                end[0] = here[0] + ((goal[0] - here[0] + np.pi) % (2 * np.pi) - np.pi)
                if self._move_ok(here, end):
                    for a, b in itertools.pairwise(path):
                        self._append(b, self._move_duration(a, b))
                    self._append(end, self._move_duration(here, end))
                    return True
        return False

    def moves(self) -> list[tuple[float, float, bool]]:
        """``(start, end, is_pause)`` of every base-path segment planned so far."""
        return [(mv.t0, mv.t1, bool(np.allclose(mv.a, mv.b))) for mv in self._moves]
