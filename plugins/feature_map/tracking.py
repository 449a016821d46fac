"""Frame-to-frame tracking of a solved frame's 2D–3D inliers (``cv2.calcOpticalFlowPyrLK``).

The inliers' image points are followed into the next frame (pyramidal Lucas–Kanade, with
a backward check: a point must flow back to within ``max_fb_px`` of where it started),
and the pose is re-solved from the same map points (PnP-RANSAC seeded with the last
pose + LM). Map points keep their 3D coordinates, so tracking does not drift in 3D; it
ends when too few points survive and the estimator relocalizes against the map.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge import Intrinsics
from plugins.feature_map.localizer import Solution, solve_pnp


@dataclass
class TrackState:
    """What is followed: the last grey frame, its points (N×2 px) and their map point ids,
    the last pose ``(rvec, tvec)`` (``T_cam←world``) and the frame index it came from."""

    gray: np.ndarray
    xy: np.ndarray
    point_ids: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    index: int
    size: tuple[int, int]


def track(
    state: TrackState,
    gray: np.ndarray,
    points: np.ndarray,
    intr: Intrinsics,
    ransac_px: float = 3.0,
    max_fb_px: float = 1.0,
) -> Solution | None:
    """Follow ``state`` into ``gray``; ``points``: the map's N×3 points (world, m)."""
    if len(state.xy) < 6 or gray.shape[:2] != state.gray.shape[:2]:
        return None
    p0 = state.xy.astype(np.float32).reshape(-1, 1, 2)
    lk = dict(winSize=(21, 21), maxLevel=3,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))  # fmt: skip
    p1, st, _ = cv2.calcOpticalFlowPyrLK(state.gray, gray, p0, None, **lk)  # type: ignore[call-overload]
    if p1 is None:
        return None
    p0b, st_b, _ = cv2.calcOpticalFlowPyrLK(gray, state.gray, p1, None, **lk)  # type: ignore[call-overload]
    fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
    ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb <= max_fb_px)
    if ok.sum() < 6:
        return None
    xy = p1.reshape(-1, 2)[ok].astype(np.float64)
    ids = state.point_ids[ok]
    return solve_pnp(points[ids], xy, ids, intr, ransac_px, 50, guess=(state.rvec, state.tvec))
