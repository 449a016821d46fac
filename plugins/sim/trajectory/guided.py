"""The ``guided`` trajectory: an operator who walks where the live view's navigation hint
asks, keeping the marker in view."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from edge import ConfigError, NavigationHint
from plugins.sim.trajectory.base import (
    HumanMotion,
    MoveChain,
    SceneLayout,
    cart_to_sph,
    sph_to_cart,
)

# the guided operator keeps the marker within this angle of the view's centre (rad; the
# paper's webcam: 32.5° half the horizontal field, ~25° half the vertical one)
MARKER_AIM_CONE_RAD = math.radians(15.0)
_SMOOTH_MAX_WIDTH = 0.05  # of the smooth maximum in GuidedOperator.aim_point


class GuidedOperator(MoveChain):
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
        goal = cart_to_sph(lay.target_world, goal_world)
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
