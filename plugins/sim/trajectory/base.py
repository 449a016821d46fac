"""Handheld camera trajectories of the simulator (issue 3): traditional, random, guided, scripted.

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
import json
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from edge import ConfigError, NavigationHint, geometry

TRAJECTORY_KINDS = ("traditional", "random", "guided", "scripted")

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
    ``(min_corner, max_corner)``; ``shells_m`` are the distance shells (ball radii).
    """

    target_world: np.ndarray
    T_world_mcs: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    obstacles: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    shells_m: tuple[float, ...] = (0.5, 1.0, 2.0)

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

    def mcs_to_world(self, x_mcs: np.ndarray) -> np.ndarray:
        """A point in MCS coordinates (m) to world coordinates (m)."""
        return (
            self.T_world_mcs[:3, :3] @ np.asarray(x_mcs, dtype=np.float64).reshape(3)
            + (self.T_world_mcs[:3, 3])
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
        return self.amp * np.sin(self.freq * t + self.phase).sum(axis=1)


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


def _sph_to_cart(center: np.ndarray, sph: np.ndarray) -> np.ndarray:
    az, el, r = sph
    ce = math.cos(el)
    return center + r * np.array([ce * math.cos(az), ce * math.sin(az), math.sin(el)])


def _cart_to_sph(center: np.ndarray, p: np.ndarray) -> np.ndarray:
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
        return self.a + (self.b - self.a) * s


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
                if self._free(_sph_to_cart(c, cand)):
                    return cand
        return None

    def _move_ok(self, a: np.ndarray, b: np.ndarray, n: int = 32) -> bool:
        assert self.layout is not None
        c = self.layout.target_world
        return all(self._free(_sph_to_cart(c, a + (b - a) * s)) for s in np.linspace(0, 1, n))

    def _move_duration(self, a: np.ndarray, b: np.ndarray) -> float:
        assert self.layout is not None
        c = self.layout.target_world
        pts = [_sph_to_cart(c, a + (b - a) * s) for s in np.linspace(0, 1, 17)]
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


class _MoveChain(HandheldTrajectory):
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
        return _sph_to_cart(c, self._sph_at(t)), c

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


class TraditionalCapture(_MoveChain):
    """The paper's baseline: a video walked around the object, one loop per distance shell
    (0.5, 1.0, 2.0 m by default), camera on the object, hand-held height variation,
    subsampled at ``fps`` = 2 Hz (section 4.1).

    ``elevation_deg``: mean camera elevation above the target's horizontal plane;
    ``height_variation_deg``: random ± variation per waypoint; loops are walked in chunks
    of 40–70° of azimuth (the operator keeps filming, slowing at chunk ends) with pauses.
    Where a shell does not fit the room (cramped scenes) the operator raises the camera or
    stays closer, as a person would; unreachable stretches are skipped.
    """

    MAX_RAISE = 0.3  # rad: how much higher than planned the operator may hold the camera
    GRID = 36  # waypoints per loop (10° apart)

    def _shell_arc(
        self, r: float, el0: float, dvar: float, min_r: float, rng: np.random.Generator
    ) -> tuple[list[np.ndarray], bool]:
        """Waypoints of one shell 10° apart (hand-held elevation variation, each made
        reachable) along the longest stretch where consecutive ones are joined by a free
        move. Returns ``(waypoints in increasing azimuth, is_full_loop)``."""
        n = self.GRID
        pts: list[np.ndarray | None] = []
        for k in range(n):
            el = el0 + float(rng.uniform(-dvar, dvar))
            sph = np.array([k * 2 * np.pi / n, el, r])
            pts.append(self._feasible_sph(sph, max(min_r, 0.85 * r), self.MAX_RAISE))
        link = []
        for k in range(n):
            a, b = pts[k], pts[(k + 1) % n]
            if a is None or b is None:
                link.append(False)
                continue
            b = b.copy()
            if k == n - 1:
                b[0] += 2 * np.pi
            link.append(self._move_ok(a, b, n=8))
        if all(link):
            out = [p for p in pts if p is not None]
            return [*out, out[0] + np.array([2 * np.pi, 0.0, 0.0])], True
        if not any(link):
            return [], False
        first_bad = link.index(False)
        best_start, best_len, run, run_start = 0, 0, 0, 0
        for j in range(1, n + 1):
            k = first_bad + j
            if link[k % n]:
                if run == 0:
                    run_start = k
                run += 1
                if run > best_len:
                    best_start, best_len = run_start, run
            else:
                run = 0
        out = []
        for k in range(best_start, best_start + best_len + 1):
            p = pts[k % n]
            assert p is not None
            out.append(p + np.array([2 * np.pi * (k // n), 0.0, 0.0]))
        return out, False

    def __init__(
        self,
        layout: SceneLayout,
        motion: HumanMotion,
        seed: int = 0,
        margin_m: float = 0.05,
        fps: float = 2.0,
        elevation_deg: float = 20.0,
        height_variation_deg: float = 8.0,
        shells_m: Sequence[float] | None = None,
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        if fps <= 0:
            raise ConfigError(f"traditional trajectory: fps must be > 0, got {fps}")
        self.fps = float(fps)
        rng = np.random.default_rng([self.seed, 1])
        shells = sorted(float(s) for s in (shells_m or layout.shells_m))
        min_r = 0.6 * min(shells)
        az = float(rng.uniform(0, 2 * np.pi))
        direction = 1.0 if rng.uniform() < 0.5 else -1.0
        el0 = math.radians(elevation_deg)
        dvar = math.radians(height_variation_deg)
        for r in shells:
            wps, full = self._shell_arc(r, el0, dvar, min_r, rng)
            if not wps:
                continue  # no free stretch on this shell
            if full:  # a whole loop, from the waypoint nearest to where we stand
                k0 = round((az % (2 * np.pi)) / (2 * np.pi / self.GRID)) % self.GRID
                loop = wps[:-1]
                turn = np.array([2 * np.pi, 0.0, 0.0])
                wps = [*loop[k0:], *(w + turn for w in loop[: k0 + 1])]
                if direction < 0:
                    wps = wps[::-1]
                direction = -direction
            # walk it from the end nearer to the current azimuth
            d_first = abs((az - wps[0][0] + np.pi) % (2 * np.pi) - np.pi)
            d_last = abs((az - wps[-1][0] + np.pi) % (2 * np.pi) - np.pi)
            if d_last < d_first:
                wps = wps[::-1]
            if not self._moves:
                self._append(wps[0], 1.0)  # the operator frames the object before walking
            else:
                if not self._step_out(wps[0], min_r):
                    continue  # this shell cannot be reached from where the operator stands
                # re-base the waypoints' azimuths on the unwrapped azimuth reached
                shift = self._moves[-1].b[0] - wps[0][0]
                wps = [w + np.array([shift, 0.0, 0.0]) for w in wps]
            i = 0
            while i < len(wps) - 1:
                chunk = int(rng.integers(4, 8))  # 40–70° per stretch
                j = min(len(wps) - 1, i + chunk)
                cur = self._moves[-1].b
                if not self._move_ok(cur, wps[j]):
                    j = i + 1  # follow the 10° waypoints, which are known to be joined
                self._append(wps[j], self._move_duration(cur, wps[j]))
                self._maybe_pause(rng)
                i = j
            az = float(self._moves[-1].b[0])
        if not self._moves:
            raise ConfigError("traditional trajectory: no shell of the scene is reachable")
        self.duration_s = self._end_time()


# the guided operator keeps the marker within this angle of the view's centre (rad; the
# paper's webcam: 32.5° half the horizontal field, ~25° half the vertical one)
MARKER_AIM_CONE_RAD = math.radians(15.0)
_SMOOTH_MAX_WIDTH = 0.05  # of the smooth maximum in GuidedOperator.aim_point


class GuidedOperator(_MoveChain):
    """An operator who walks towards what the live view asks for.

    At the end of each move it polls ``hint_source()`` (or the hint last given to
    :meth:`set_hint`): an :class:`edge.types.NavigationHint` in MCS coordinates, turned into
    world coordinates with ``layout.T_world_mcs``. It then walks around the object towards
    ``hint.position_m`` at ``speed_mps``, at most ``max_step_deg`` of arc per move, looking at
    the target (``aim_marker`` of the way towards the marker, so that the marker stays in
    view; close up further, see :meth:`aim_point`). With no hint (or a hint it cannot
    reach) it wanders around the object on the nearest shell. ``pose(t)`` must be called
    with (nearly) non-decreasing ``t``: moves are planned lazily, the past stays available
    for derivatives and motion blur.
    """

    def __init__(
        self,
        layout: SceneLayout,
        motion: HumanMotion,
        seed: int = 0,
        margin_m: float = 0.05,
        hint_source: Callable[[], NavigationHint | None] | None = None,
        fps: float = 30.0,
        max_step_deg: float = 45.0,
        start_shell_m: float | None = None,
        aim_marker: float = 0.5,
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        if not 0.0 <= aim_marker <= 1.0:
            raise ConfigError(f"guided trajectory: aim_marker must be in [0, 1], got {aim_marker}")
        self.aim_marker = float(aim_marker)
        self.fps = float(fps)
        self.hint_source = hint_source
        self._pushed: NavigationHint | None = None
        self._rng = np.random.default_rng([self.seed, 3])
        self.max_step = math.radians(max_step_deg)
        self.hints_followed = 0
        self._stuck: tuple[tuple[float, ...], int] = ((), 0)
        shell = float(start_shell_m or sorted(layout.shells_m)[len(layout.shells_m) // 2])
        for _ in range(200):
            cand = np.array([self._rng.uniform(0, 2 * np.pi), math.radians(20), shell])
            start = self._feasible_sph(cand, 0.6 * min(layout.shells_m))
            if start is not None:
                self._append(start, 1.0)
                break
        else:
            raise ConfigError("guided trajectory: no free start position around the target")

    def set_hint(self, hint: NavigationHint | None) -> None:
        """Give the operator the latest hint (used when no ``hint_source`` is set)."""
        self._pushed = hint

    def _hint(self) -> NavigationHint | None:
        return self.hint_source() if self.hint_source is not None else self._pushed

    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        p, c = super()._base(t)
        return p, self.aim_point(p, c)

    def aim_point(self, position: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Where the operator at ``position`` looks (world, m): a point on the segment from
        the object's reference point ``target`` to the marker, keeping the marker in view as
        the live view's virtual box asks.

        At least ``aim_marker`` of the way (0 = at the object, 1 = at the marker), and
        close up as far towards the marker as keeps it within :data:`MARKER_AIM_CONE_RAD`
        of the view's centre: looking at ``target + f·(marker − target)`` puts the marker
        ≈ ``(1 − f)·s/r`` rad off the axis (``s`` the object–marker separation, ``r`` the
        camera–marker distance), so ``f ≥ 1 − α·r/s``. The two are joined by a smooth
        maximum, which keeps the motion C². In a 1500-frame guided session (pump-room,
        640×480) a marker element was wholly in view on 40 % of the frames near the 0.5 m
        shell with a fixed ``f`` = 0.5, and on 99 % with this aim."""
        assert self.layout is not None
        marker = self.layout.T_world_mcs[:3, 3]
        sep = float(np.linalg.norm(marker - target))
        f = self.aim_marker
        if sep > 1e-6:
            need = 1.0 - MARKER_AIM_CONE_RAD * float(np.linalg.norm(position - marker)) / sep
            f = min(1.0, 0.5 * (f + need + math.hypot(f - need, _SMOOTH_MAX_WIDTH)))
        return target + f * (marker - target)

    def _sph_at(self, t: float) -> np.ndarray:
        while self._end_time() <= t + 0.05:
            self._plan_next()
        return super()._sph_at(t)

    def _plan_next(self) -> None:
        assert self.layout is not None
        cur = self._moves[-1].b
        hint = self._hint()
        if hint is not None and self._toward(cur, hint):
            self.hints_followed += 1
        else:
            self._wander(cur)
        self._maybe_pause(self._rng)

    def _toward(self, cur: np.ndarray, hint: NavigationHint) -> bool:
        lay = self.layout
        assert lay is not None
        goal_world = lay.mcs_to_world(hint.position_m)
        goal = _cart_to_sph(lay.target_world, goal_world)
        goal = self._feasible_sph(goal, 0.6 * min(lay.shells_m))
        if goal is None:
            return False
        key = tuple(np.round(np.asarray(hint.position_m, dtype=float), 3))
        same, count = self._stuck
        d_az = (goal[0] - cur[0] + np.pi) % (2 * np.pi) - np.pi
        if (
            abs(d_az) < math.radians(2)
            and abs(goal[1] - cur[1]) < math.radians(2)
            and abs(goal[2] - cur[2]) < 0.02
        ):
            count = count + 1 if key == same else 1
            self._stuck = (key, count)
            if count > 3:
                return False  # the live view keeps asking for where we are: give up on it
            self._append(cur, 0.3)  # hold still so the view can be captured
            return True
        self._stuck = (key, 0)
        for sign in (0.0, 1.0):  # the short way round first, then the long way
            daz = d_az - math.copysign(2 * np.pi, d_az) * sign
            full = np.array([cur[0] + daz, goal[1], goal[2]])
            arc = math.hypot(daz * math.cos(cur[1]), goal[1] - cur[1])
            frac = min(1.0, self.max_step / arc) if arc > 1e-9 else 1.0
            b = cur + (full - cur) * frac
            if self._free(_sph_to_cart(lay.target_world, b)) and self._move_ok(cur, b):
                self._append(b, self._move_duration(cur, b))
                return True
        return False

    def _wander(self, cur: np.ndarray) -> None:
        lay = self.layout
        assert lay is not None
        shells = np.array(lay.shells_m)
        r = float(shells[np.argmin(np.abs(shells - cur[2]))])
        for _ in range(12):
            daz = float(self._rng.uniform(math.radians(20), math.radians(45))) * (
                1.0 if self._rng.uniform() < 0.7 else -1.0
            )
            el = float(
                np.clip(
                    cur[1] + self._rng.normal(0, math.radians(8)), math.radians(5), math.radians(70)
                )
            )
            goal = self._feasible_sph(np.array([cur[0] + daz, el, r]), 0.6 * float(shells.min()))
            if goal is not None and self._move_ok(cur, goal):
                self._append(goal, self._move_duration(cur, goal))
                return
        self._append(cur, 0.5)  # nowhere to go: stand still a moment


class RandomViews:
    """The paper's test set: ``n_views`` random positions ``distance_m`` (min, max) from the
    target (default 0.5–2.0 m), looking at it with small aim (``aim_jitter_deg``) and roll
    (``roll_jitter_deg``) jitter. One discrete view per frame at ``fps``: the camera is static
    during each view (``static_views`` = True; no motion blur, IMU at rest); view ``k``
    covers ``[k/fps, (k+1)/fps)``. Elevations from ``elevation_deg`` (min, max), uniform on
    the sphere; positions that are not free are redrawn.
    """

    static_views = True

    def __init__(
        self,
        layout: SceneLayout,
        seed: int = 0,
        n_views: int = 200,
        fps: float = 1.0,
        distance_m: tuple[float, float] | None = None,
        elevation_deg: tuple[float, float] = (5.0, 70.0),
        aim_jitter_deg: float = 3.0,
        roll_jitter_deg: float = 10.0,
        margin_m: float = 0.05,
    ) -> None:
        if n_views < 1 or fps <= 0:
            raise ConfigError(
                f"random trajectory: n_views must be ≥ 1 and fps > 0 (got {n_views}, {fps})"
            )
        self.layout = layout
        self.fps = float(fps)
        self.n_views = int(n_views)
        self.duration_s = self.n_views / self.fps
        d_lo, d_hi = distance_m or (min(layout.shells_m), max(layout.shells_m))
        rng = np.random.default_rng([int(seed), 2])
        s_lo, s_hi = (math.sin(math.radians(e)) for e in elevation_deg)
        views: list[tuple[np.ndarray, np.ndarray]] = []
        c = layout.target_world
        for _ in range(self.n_views):
            for _attempt in range(2000):
                r = rng.uniform(d_lo, d_hi)
                sph = np.array([rng.uniform(0, 2 * np.pi), math.asin(rng.uniform(s_lo, s_hi)), r])
                p = _sph_to_cart(c, sph)
                if layout.is_free(p, margin_m):
                    break
            else:
                raise ConfigError(
                    f"random trajectory: no free camera position {d_lo}–{d_hi} m from the target"
                )
            jit = np.radians(
                [
                    rng.normal(0, aim_jitter_deg / 2),
                    rng.normal(0, aim_jitter_deg / 2),
                    rng.uniform(-roll_jitter_deg, roll_jitter_deg),
                ]
            )
            views.append((geometry.look_at(p, c) @ geometry.rodrigues(jit), p))
        self.views = views

    def view_index(self, t_s: float) -> int:
        return int(min(self.n_views - 1, max(0, math.floor(t_s * self.fps + 1e-9))))

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        R, p = self.views[self.view_index(t_s)]
        return R.copy(), p.copy()

    def kinematics(self, t_s: float, lever_arm_cam: np.ndarray | None = None) -> Kinematics:
        """At rest: zero velocity, acceleration and angular velocity."""
        R, p = self.pose(t_s)
        if lever_arm_cam is not None:
            p = p + R @ np.asarray(lever_arm_cam, dtype=np.float64).reshape(3)
        z = np.zeros(3)
        return Kinematics(float(t_s), R, p, z, z.copy(), z.copy())

    def frame_times(self, n: int | None = None) -> np.ndarray:
        """Mid-view times (s): frame ``k`` at ``(k + 0.5) / fps``."""
        n = self.n_views if n is None else min(int(n), self.n_views)
        return (np.arange(n, dtype=np.float64) + 0.5) / self.fps


@dataclass(frozen=True)
class Waypoint:
    """A scripted waypoint: time ``t`` (s), camera ``position`` and ``look_at`` point (m)."""

    t: float
    position: np.ndarray
    look_at: np.ndarray


def load_waypoints(path: str | Path) -> tuple[list[Waypoint], str]:
    """Read waypoints from TOML (``[[waypoint]]`` tables) or JSON (``{"waypoints": [...]}``);
    each has ``t``, ``position`` and ``look_at``. An optional top-level ``frame`` is
    ``"world"`` (default) or ``"mcs"``. Returns ``(waypoints, frame)``."""
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read scripted trajectory: {exc}") from exc
    items = data.get("waypoint", data.get("waypoints"))
    if not isinstance(items, list):
        raise ConfigError(f"{path}: expected a list of waypoints under 'waypoint' or 'waypoints'")
    return parse_waypoints(items, where=str(path)), str(data.get("frame", "world"))


def parse_waypoints(items: Sequence[Any], where: str = "waypoints") -> list[Waypoint]:
    """Waypoints from dicts ``{t, position, look_at}`` or :class:`Waypoint`; checked."""
    out = []
    for i, it in enumerate(items):
        if isinstance(it, Waypoint):
            out.append(it)
            continue
        try:
            pos = np.asarray(it["position"], dtype=np.float64).reshape(3)
            look = np.asarray(it["look_at"], dtype=np.float64).reshape(3)
            out.append(Waypoint(float(it["t"]), pos, look))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"{where}[{i}]: a waypoint needs t (s), position [x, y, z] and look_at [x, y, z] "
                f"(metres): {exc}"
            ) from exc
    if len(out) < 2:
        raise ConfigError(f"{where}: a scripted path needs at least 2 waypoints, got {len(out)}")
    for i in range(1, len(out)):
        if out[i].t <= out[i - 1].t:
            raise ConfigError(
                f"{where}[{i}]: waypoint times must increase ({out[i - 1].t} → {out[i].t})"
            )
    for i, w in enumerate(out):
        if np.linalg.norm(w.look_at - w.position) < 1e-6:
            raise ConfigError(f"{where}[{i}]: look_at equals position")
    return out


class ScriptedPath(HandheldTrajectory):
    """A free path through waypoints (world frame, or MCS with ``frame="mcs"``).

    ``interp="minjerk"`` (default) moves between consecutive waypoints with a minimum-jerk
    profile, stopping at each (two waypoints at the same place make a pause);
    ``interp="spline"`` passes through them with a C² cubic spline, at rest at the first
    and last one. Tremor, jitter and swings as :class:`HumanMotion` (pass
    ``tremor_m=0`` … to switch them off). With a layout the path is checked against the
    room and a path that leaves it is refused with the time where it does.
    """

    def __init__(
        self,
        waypoints: Sequence[Any],
        layout: SceneLayout | None,
        motion: HumanMotion,
        seed: int = 0,
        margin_m: float = 0.05,
        interp: str = "minjerk",
        fps: float = 30.0,
        frame: str = "world",
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        wps = parse_waypoints(waypoints)
        if frame not in ("world", "mcs"):
            raise ConfigError(f"scripted trajectory: frame must be 'world' or 'mcs', got {frame!r}")
        if frame == "mcs":
            if layout is None:
                raise ConfigError("scripted trajectory: frame='mcs' needs a scene layout")
            wps = [
                replace(
                    w,
                    position=layout.mcs_to_world(w.position),
                    look_at=layout.mcs_to_world(w.look_at),
                )
                for w in wps
            ]
        if interp not in ("minjerk", "spline"):
            raise ConfigError(
                f"scripted trajectory: interp must be 'minjerk' or 'spline', got {interp!r}"
            )
        self.interp = interp
        self.fps = float(fps)
        self.waypoints = wps
        self._t = np.array([w.t for w in wps])
        self._p = np.stack([w.position for w in wps])
        self._look = np.stack([w.look_at for w in wps])
        self.t_offset = float(self._t[0])
        self.duration_s = float(self._t[-1])
        if interp == "spline":
            from scipy.interpolate import CubicSpline

            self._sp = CubicSpline(self._t, self._p, bc_type="clamped")
            self._sl = CubicSpline(self._t, self._look, bc_type="clamped")
        if layout is not None:
            for tt in np.arange(self._t[0], self._t[-1], 0.02):
                p, _ = self._base(float(tt))
                if not layout.is_free(p, margin_m):
                    raise ConfigError(
                        f"scripted trajectory leaves the free space of the scene at t = {tt:.2f} s "
                        f"(position {np.round(p, 3).tolist()} m)"
                    )

    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        t = min(max(t, float(self._t[0])), float(self._t[-1]))
        if self.interp == "spline":
            return np.asarray(self._sp(t)), np.asarray(self._sl(t))
        i = int(np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2))
        s = minimum_jerk((t - self._t[i]) / (self._t[i + 1] - self._t[i]))
        return (
            self._p[i] + (self._p[i + 1] - self._p[i]) * s,
            self._look[i] + (self._look[i + 1] - self._look[i]) * s,
        )


_MOTION_KEYS = {f.name for f in fields(HumanMotion)}


def make_trajectory(
    kind: str,
    layout: SceneLayout | None,
    *,
    seed: int = 0,
    speed_mps: float | None = None,
    hint_source: Callable[[], NavigationHint | None] | None = None,
    **kw: Any,
) -> Any:
    """Build a trajectory of ``kind`` (one of :data:`TRAJECTORY_KINDS`) for ``layout``.

    ``speed_mps`` sets the mean move speed; other keywords are :class:`HumanMotion` fields
    (``tremor_m``, ``swing_rate_hz`` …), ``margin_m``, and the kind's own options:
    traditional ``fps`` (2), ``elevation_deg``, ``height_variation_deg``, ``shells_m``;
    random ``n_views`` (200), ``fps`` (1), ``distance_m``, ``elevation_deg``,
    ``aim_jitter_deg``, ``roll_jitter_deg``; guided ``fps``, ``max_step_deg``,
    ``start_shell_m`` (and ``hint_source``); scripted ``waypoints`` (list) or ``path``
    (TOML/JSON file), ``interp``, ``frame``, ``fps``. ``layout`` may be None only for
    scripted paths. An unknown kind or keyword raises :class:`ConfigError`.
    """
    if kind not in TRAJECTORY_KINDS:
        raise ConfigError(f"unknown trajectory kind {kind!r}; valid: {', '.join(TRAJECTORY_KINDS)}")
    motion_kw = {k: kw.pop(k) for k in list(kw) if k in _MOTION_KEYS}
    if speed_mps is not None:
        motion_kw["speed_mps"] = speed_mps
    for k in ("tremor_band_hz", "pause_s"):
        if k in motion_kw:
            motion_kw[k] = tuple(motion_kw[k])
    motion = HumanMotion(**motion_kw)
    if layout is None and kind != "scripted":
        raise ConfigError(f"trajectory {kind!r} needs a scene layout")
    allowed = {
        "traditional": {"fps", "elevation_deg", "height_variation_deg", "shells_m", "margin_m"},
        "random": {
            "n_views",
            "fps",
            "distance_m",
            "elevation_deg",
            "aim_jitter_deg",
            "roll_jitter_deg",
            "margin_m",
        },
        "guided": {"fps", "max_step_deg", "start_shell_m", "margin_m"},
        "scripted": {"waypoints", "path", "interp", "frame", "fps", "margin_m"},
    }[kind]
    bad = sorted(set(kw) - allowed)
    if bad:
        raise ConfigError(
            f"unknown option(s) {', '.join(bad)} for trajectory {kind!r}; valid: "
            + ", ".join(sorted(allowed | _MOTION_KEYS | {"seed", "speed_mps"}))
        )
    if kind == "traditional":
        assert layout is not None
        return TraditionalCapture(layout, motion, seed=seed, **kw)
    if kind == "random":
        assert layout is not None
        for k in ("distance_m", "elevation_deg"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return RandomViews(layout, seed=seed, **kw)
    if kind == "guided":
        assert layout is not None
        return GuidedOperator(layout, motion, seed=seed, hint_source=hint_source, **kw)
    path = kw.pop("path", None)
    waypoints = kw.pop("waypoints", None)
    if (path is None) == (waypoints is None):
        raise ConfigError("scripted trajectory: give exactly one of 'waypoints' or 'path'")
    if path is not None:
        waypoints, frame = load_waypoints(path)
        kw.setdefault("frame", frame)
    return ScriptedPath(waypoints, layout, motion, seed=seed, **kw)
