"""The ``random`` trajectory: the paper's test set of static random views around the target."""

from __future__ import annotations

import math

import numpy as np

from edge import ConfigError, geometry
from plugins.sim.trajectory.base import Kinematics, SceneLayout, sph_to_cart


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
                p = sph_to_cart(c, sph)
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
