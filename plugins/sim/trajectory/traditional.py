"""The ``traditional`` trajectory: the paper's baseline video walked around the object,
one loop per distance shell (section 4.1)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from edge import ConfigError
from plugins.sim.trajectory.base import HumanMotion, MoveChain, SceneLayout


class TraditionalCapture(MoveChain):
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
