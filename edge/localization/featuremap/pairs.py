"""View pairs chosen by their known poses: near each other and looking the same way.

A pair ``(i, j)`` is kept when the optical axes are within ``max_axis_angle_deg`` and the
camera centres at most ``max_distance_ratio`` × the mean distance of the two cameras to
the point they look at apart; of those, each view keeps its ``k`` nearest (by a
distance that adds the axis angle as a length at the viewing distance). Baselines are
not bounded below here: the triangulation's angle check drops points of too short a
baseline, and short-baseline matches still chain into longer tracks.
"""

from __future__ import annotations

import numpy as np


def view_axes(R_cw: np.ndarray) -> np.ndarray:
    """Optical axes (world frame, unit) of views given as N×3×3 ``R_cam←world``."""
    return np.asarray(R_cw, dtype=np.float64)[:, 2, :]


def select_pairs(
    centres_m: np.ndarray,
    R_cw: np.ndarray,
    depth_m: np.ndarray,
    k: int = 8,
    max_axis_angle_deg: float = 45.0,
    max_distance_ratio: float = 0.8,
) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j`` (M×2 int) of views by their known poses.

    ``centres_m``: N×3 camera centres (world, m); ``R_cw``: N×3×3 world→camera rotations;
    ``depth_m``: N typical scene depths (m; e.g. the distance to the world origin).
    """
    c = np.asarray(centres_m, dtype=np.float64)
    n = len(c)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    axes = view_axes(R_cw)
    cos_axis = np.clip(axes @ axes.T, -1.0, 1.0)
    angle = np.arccos(cos_axis)
    dist = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    depth = 0.5 * (np.asarray(depth_m)[:, None] + np.asarray(depth_m)[None, :])
    ok = (angle <= np.radians(max_axis_angle_deg)) & (dist <= max_distance_ratio * depth)
    np.fill_diagonal(ok, False)
    score = np.where(ok, dist + angle * depth, np.inf)
    pairs: set[tuple[int, int]] = set()
    kk = min(k, n - 1)
    nearest = np.argsort(score, axis=1)[:, :kk]
    for i in range(n):
        for j in nearest[i]:
            if np.isfinite(score[i, j]):
                pairs.add((min(i, int(j)), max(i, int(j))))
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
