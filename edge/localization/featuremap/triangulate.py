"""Points triangulated with the known poses: multi-view DLT, then three checks.

Per track, the linear (DLT) solution over all its observations in normalised
coordinates (``x ≃ [R | t] X`` with ``T_cam←world`` per view; batched SVD of the
2L×4 systems), then per observation: **cheirality** (in front of the camera) and
**reprojection** (≤ ``max_error_px``, the focal length turning normalised errors into
pixels). A track whose observations all pass is kept if its **triangulation angle** (the
widest angle between two of its viewing rays) is ≥ ``min_angle_deg``; one with failing
observations is re-solved once from the passing ones (at least two).
"""

from __future__ import annotations

import numpy as np


def dlt(P: np.ndarray, xn: np.ndarray) -> np.ndarray:
    """Batched DLT: ``P`` B×L×3×4 projection matrices, ``xn`` B×L×2 normalised points →
    B×3 world points (float64)."""
    A1 = xn[..., 0:1] * P[..., 2, :] - P[..., 0, :]
    A2 = xn[..., 1:2] * P[..., 2, :] - P[..., 1, :]
    A = np.concatenate([A1, A2], axis=1)  # B×2L×4
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    w = X[:, 3:4]
    w = np.where(np.abs(w) < 1e-12, 1e-12, w)
    return np.asarray(X[:, :3] / w)


def triangulate_tracks(
    tracks: list[np.ndarray],
    xn: list[np.ndarray],
    R_cw: np.ndarray,
    t_cw: np.ndarray,
    focal_px: np.ndarray,
    max_error_px: float = 4.0,
    min_angle_deg: float = 1.5,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """``(points N×3 world m, kept tracks)``: each kept track lists only the observations
    that passed (``(view, keypoint)`` rows).

    ``xn[v]``: undistorted normalised keypoints of view v (N_v×2); ``R_cw``/``t_cw``:
    V×3×3 / V×3 world→camera; ``focal_px``: V focal lengths (px) for the reprojection
    threshold.
    """
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in xn])]).astype(np.int64)
    XN = np.concatenate(xn) if xn else np.zeros((0, 2))
    P_all = np.concatenate([R_cw, t_cw[:, :, None]], axis=2)  # V×3×4
    centres = -np.einsum("vji,vj->vi", R_cw, t_cw)
    cos_min = np.cos(np.radians(min_angle_deg))
    points: list[np.ndarray] = []
    kept: list[np.ndarray] = []
    queue = list(tracks)
    for attempt in range(2):
        retry: list[np.ndarray] = []
        by_len: dict[int, list[np.ndarray]] = {}
        for tr in queue:
            by_len.setdefault(len(tr), []).append(tr)
        for group in by_len.values():
            tr = np.stack(group)  # B×L×2
            views, kps = tr[..., 0], tr[..., 1]
            obs = XN[offsets[views] + kps]
            X = dlt(P_all[views], obs)
            Xc = np.einsum("blij,bj->bli", R_cw[views], X) + t_cw[views]
            z = Xc[..., 2]
            proj = Xc[..., :2] / np.where(np.abs(z) < 1e-12, 1e-12, z)[..., None]
            err = np.linalg.norm(proj - obs, axis=-1) * focal_px[views]
            good = (z > 1e-3) & (err <= max_error_px)
            rays = X[:, None, :] - centres[views]
            rays /= np.maximum(np.linalg.norm(rays, axis=-1, keepdims=True), 1e-12)
            cos = np.einsum("bli,bmi->blm", rays, rays).min(axis=(1, 2))
            accept = good.all(axis=1) & (cos <= cos_min)
            points.extend(X[accept])
            kept.extend(tr[accept])
            if attempt == 0:
                partial = ~good.all(axis=1) & (good.sum(axis=1) >= 2)
                retry.extend(tr[b][good[b]] for b in np.flatnonzero(partial))
        queue = retry
    if not points:
        return np.zeros((0, 3)), []
    return np.asarray(points, dtype=np.float64).reshape(-1, 3), kept
