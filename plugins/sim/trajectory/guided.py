"""The ``guided`` trajectory: an operator who walks where the live view's navigation hint
asks, keeping the marker in view."""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from typing import cast

import numpy as np

from edge import ConfigError, NavigationHint
from plugins.sim.trajectory.base import (
    HumanMotion,
    MoveChain,
    SceneLayout,
    cart_to_sph,
    minimum_jerk,
    sph_to_cart,
)

# the guided operator keeps a marker within this angle of the view's centre (rad; the
# paper's webcam: 32.5° half the horizontal field, ~25° half the vertical one, and a 100 mm
# marker 0.4 m away spans ±10°)
MARKER_AIM_CONE_RAD = math.radians(14.0)
# a marker whose face is turned further than this from the operator is not one to keep in
# view (seen that obliquely a square marker is barely tracked)
MARKER_MAX_TILT_RAD = math.radians(70.0)
_SMOOTH_MAX_WIDTH = 0.05  # of the smooth maximum in GuidedOperator.aim_point


class GuidedOperator(MoveChain):
    """An operator who walks towards what the live view asks for.

    At the end of each move it polls ``hint_source()`` (or the hint last given to
    :meth:`set_hint`): an :class:`edge.types.NavigationHint` in MCS coordinates, turned into
    world coordinates with ``layout.T_world_mcs``. It then walks around the object towards
    ``hint.position_m`` at ``speed_mps``, at most ``max_step_deg`` of arc per move, looking at
    the object and keeping a marker in view (:meth:`aim_point`; at least ``aim_marker`` of
    the way towards it). Which marker: for every move, the one it will see best from where
    the move ends (:meth:`marker_for`); the aim glides from the previous one with the
    move. With no hint (or a hint it cannot reach) it wanders around the object on the
    nearest shell. ``pose(t)`` must be called with (nearly) non-decreasing ``t``: moves are
    planned lazily, the past stays available for derivatives and motion blur.

    ``rush_prob`` > 0 makes an operator who sometimes hurries: each move is, with that
    probability, made ``rush_factor`` times faster than the walking speed and turn rate
    allow, and the camera jerks as the hand stops: a pan of ``rush_jerk_rad`` away and
    back in ``rush_jerk_s`` centred on the move's end (peak ≈ 3.75·amplitude/duration,
    2.25 rad/s by default: ~15 px of smear in a 1/120 s exposure at f = 804 px). Frames
    10 Hz apart straddle such a jerk, so poses of consecutive frames hardly see it — what
    the blur gate is for when no IMU is attached. Seeded like the rest; the jerks are
    listed by :meth:`swing_times`.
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
        aim_marker: float = 0.0,
        rush_prob: float = 0.0,
        rush_factor: float = 4.0,
        rush_jerk_rad: float = 0.15,
        rush_jerk_s: float = 0.25,
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        if not 0.0 <= aim_marker <= 1.0:
            raise ConfigError(f"guided trajectory: aim_marker must be in [0, 1], got {aim_marker}")
        if not 0.0 <= rush_prob <= 1.0:
            raise ConfigError(f"guided trajectory: rush_prob must be in [0, 1], got {rush_prob}")
        if not rush_factor >= 1.0:
            raise ConfigError(f"guided trajectory: rush_factor must be ≥ 1, got {rush_factor}")
        if rush_jerk_rad < 0 or not rush_jerk_s > 0:
            raise ConfigError(
                "guided trajectory: rush_jerk_rad must be ≥ 0 and rush_jerk_s > 0, got "
                f"{rush_jerk_rad}, {rush_jerk_s}"
            )
        self.rush_jerk_rad = float(rush_jerk_rad)
        self.rush_jerk_s = float(rush_jerk_s)
        self._jerks: list[tuple[float, np.ndarray]] = []  # (start s, rotation vector rad)
        self.aim_marker = float(aim_marker)
        self.rush_prob = float(rush_prob)
        self.rush_factor = float(rush_factor)
        self._rush_rng = np.random.default_rng([self.seed, 5])
        self.rushed_moves = 0
        self._aims: list[np.ndarray] = []  # the marker kept in view at the end of each move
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

    def _append(self, b: np.ndarray, duration: float) -> None:
        moving = bool(self._moves) and not np.allclose(self._moves[-1].b, b)
        if moving and self.rush_prob > 0 and self._rush_rng.uniform() < self.rush_prob:
            duration /= self.rush_factor
            self.rushed_moves += 1
            if self.rush_jerk_rad > 0:
                ang = self._rush_rng.uniform(0.0, 2.0 * np.pi)
                axis = np.array([0.35 * math.sin(ang), math.cos(ang), 0.0])  # mostly a pan
                t_end = self._end_time() + duration
                self._jerks.append(
                    (
                        t_end - 0.5 * self.rush_jerk_s,
                        axis / np.linalg.norm(axis) * self.rush_jerk_rad,
                    )
                )
        super()._append(b, duration)
        assert self.layout is not None
        self._aims.append(self.marker_for(sph_to_cart(self.layout.target_world, b)))

    def _swing(self, t: float) -> np.ndarray:
        rot = super()._swing(t)
        d = self.rush_jerk_s
        for t0, vec in reversed(self._jerks):
            if t0 + d <= t - 5.0:
                break  # planned in time order: the rest are long past
            tau = (t - t0) / d
            if 0.0 < tau < 1.0:
                rot = rot + vec * (
                    minimum_jerk(2 * tau) if tau < 0.5 else minimum_jerk(2 - 2 * tau)
                )
        return rot

    def swing_times(self, t_end: float) -> list[tuple[float, float]]:
        """The fast swings (:class:`HandheldTrajectory`) and the hurried operator's jerks,
        ``(start, end)`` seconds, of those starting before ``t_end`` — jerks only of the
        moves planned so far (moves are planned as ``pose`` reaches them: this does not
        plan ahead, which would follow today's hint instead of the one then)."""
        jerks = [(t0, t0 + self.rush_jerk_s) for t0, _ in self._jerks if t0 < t_end]
        return sorted(super().swing_times(t_end) + jerks)

    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        p, c = super()._base(t)  # plans the moves up to t
        return p, self.aim_point(p, c, self._marker_at(t))

    def look_point(self, t: float) -> np.ndarray:
        """The point the operator looks at at time ``t`` (world, m), before hand tremor, aim
        jitter and swings."""
        return self._base(float(t))[1]

    def _marker_at(self, t: float) -> np.ndarray:
        """The marker kept in view at ``t``: during a move it glides from the previous
        move's to this move's with the move's own minimum-jerk profile (C², like the path)."""
        i = max(0, min(bisect.bisect_right(self._starts, t) - 1, len(self._moves) - 1))
        mv = self._moves[i]
        a, b = self._aims[max(0, i - 1)], self._aims[i]
        if mv.t1 <= mv.t0 or np.array_equal(a, b):
            return b
        return cast("np.ndarray", a + (b - a) * minimum_jerk((t - mv.t0) / (mv.t1 - mv.t0)))

    def marker_for(self, position: np.ndarray) -> np.ndarray:
        """The centre (world, m) of the marker the operator at ``position`` keeps in view:
        among the markers it can see there (face turned towards it by at most
        :data:`MARKER_MAX_TILT_RAD`, no obstacle box in between) the one that needs the
        least turn away from the object (:meth:`aim_point`); if it sees none, the one
        facing it most."""
        assert self.layout is not None
        lay = self.layout
        c = lay.target_world
        best: np.ndarray | None = None
        best_key: tuple[bool, float, float] | None = None
        for centre, normal, _side in lay.markers:
            v = position - centre
            dist = float(np.linalg.norm(v))
            facing = float(v @ normal) / max(dist, 1e-9)
            seen = facing >= math.cos(MARKER_MAX_TILT_RAD) and not lay.occluded(
                position, centre + 0.01 * normal
            )
            sep = float(np.linalg.norm(centre - c))
            need = 1.0 - MARKER_AIM_CONE_RAD * dist / sep if sep > 1e-6 else 0.0
            key = (seen, -max(0.0, need), facing)
            if best_key is None or key > best_key:
                best, best_key = centre, key
        assert best is not None
        return best

    def aim_point(
        self, position: np.ndarray, target: np.ndarray, marker: np.ndarray | None = None
    ) -> np.ndarray:
        """Where the operator at ``position`` looks (world, m): a point on the segment from
        the object's reference point ``target`` to ``marker`` (default: the primary rig's
        MCS origin), keeping the marker in view as the live view's virtual box asks.

        At least ``aim_marker`` of the way (0 = at the object, the default, 1 = at the
        marker), and close up as far towards the marker as keeps it within
        :data:`MARKER_AIM_CONE_RAD` of the view's centre: looking at
        ``target + f·(marker − target)`` puts the marker ≈ ``(1 − f)·s/r`` rad off the
        axis (``s`` the object–marker separation, ``r`` the camera–marker distance), so
        ``f ≥ 1 − α·r/s``. The two are joined by a smooth maximum, which keeps the motion
        C². With the marker next to the object (pump-room: 0.18 m) the operator looks at
        the object from the 1 and 2 m shells and turns about halfway to the marker on the
        0.5 m shell."""
        assert self.layout is not None
        if marker is None:
            marker = self.layout.T_world_mcs[:3, 3]
        sep = float(np.linalg.norm(marker - target))
        f = self.aim_marker
        if sep > 1e-6:
            need = 1.0 - MARKER_AIM_CONE_RAD * float(np.linalg.norm(position - marker)) / sep
            f = min(1.0, 0.5 * (f + need + math.hypot(f - need, _SMOOTH_MAX_WIDTH)))
        return cast("np.ndarray", target + f * (marker - target))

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
        wanted = cart_to_sph(lay.target_world, goal_world)
        goal = self._feasible_sph(wanted, 0.6 * min(lay.shells_m))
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
            if self._free(sph_to_cart(lay.target_world, b)) and self._move_ok(cur, b):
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
