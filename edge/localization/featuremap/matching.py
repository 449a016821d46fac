"""Descriptor matching of a view pair, verified against the known epipolar geometry.

With both poses known (``T_cam←world`` of each view) the essential matrix of the pair is
``E = [t_ji]× R_ji`` (``R_ji = R_j R_iᵀ``, ``t_ji = t_j − R_ji t_i``); matches are kept
when their Sampson distance to it, in normalised image coordinates and scaled by the
focal length to pixels, is below ``max_sampson_px``. Nothing is estimated from the
matches themselves (no RANSAC on F), so a pair of views with few correct matches cannot
invent a wrong geometry.
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.geometry import skew


def essential(R_i: np.ndarray, t_i: np.ndarray, R_j: np.ndarray, t_j: np.ndarray) -> np.ndarray:
    """``E`` with ``x_jᵀ E x_i = 0`` for normalised points of views i and j (``T_cam←world``)."""
    R_ji = R_j @ R_i.T
    t_ji = t_j - R_ji @ t_i
    return np.asarray(skew(t_ji) @ R_ji)


def sampson_distance(E: np.ndarray, x_i: np.ndarray, x_j: np.ndarray) -> np.ndarray:
    """First-order geometric error (normalised units) of N×2 normalised point pairs."""
    hi = np.hstack([x_i, np.ones((len(x_i), 1))])
    hj = np.hstack([x_j, np.ones((len(x_j), 1))])
    Ex = hi @ E.T  # E x_i
    Etx = hj @ E  # Eᵀ x_j
    num = np.einsum("ij,ij->i", hj, Ex) ** 2
    den = Ex[:, 0] ** 2 + Ex[:, 1] ** 2 + Etx[:, 0] ** 2 + Etx[:, 1] ** 2
    return np.asarray(np.sqrt(num / np.maximum(den, 1e-30)))


def match_descriptors(
    desc_i: np.ndarray, desc_j: np.ndarray, norm: int, ratio: float = 0.85, mutual: bool = False
) -> np.ndarray:
    """Nearest neighbours passing Lowe's ratio test (``mutual``: also nearest the other
    way): M×2 indices ``(i, j)``. Not mutual by default: the reverse search doubled the
    map's matching time (45 ms a pair of 3000-keypoint views here) and the known
    epipolar geometry, checked next, rejects what it would."""
    if len(desc_i) < 2 or len(desc_j) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    bf = cv2.BFMatcher(norm)
    a = desc_i if norm == cv2.NORM_HAMMING else desc_i.astype(np.float32)
    b = desc_j if norm == cv2.NORM_HAMMING else desc_j.astype(np.float32)
    knn = bf.knnMatch(a, b, k=2)
    pairs = [m for m in knn if len(m) == 2]
    fwd = np.full(len(a), -1, dtype=np.int64)
    dist = np.full(len(a), np.inf)
    if pairs:
        q = np.fromiter((m[0].queryIdx for m in pairs), np.int64, len(pairs))
        t = np.fromiter((m[0].trainIdx for m in pairs), np.int64, len(pairs))
        d0 = np.fromiter((m[0].distance for m in pairs), np.float64, len(pairs))
        d1 = np.fromiter((m[1].distance for m in pairs), np.float64, len(pairs))
        ok = d0 < ratio * d1
        fwd[q[ok]] = t[ok]
        dist[q[ok]] = d0[ok]
    qi = np.flatnonzero(fwd >= 0)
    if mutual:
        back = bf.match(b, a)
        bwd = np.full(len(b), -1, dtype=np.int64)
        if back:
            bq = np.fromiter((m.queryIdx for m in back), np.int64, len(back))
            bwd[bq] = np.fromiter((m.trainIdx for m in back), np.int64, len(back))
        qi = qi[bwd[fwd[qi]] == qi]
    else:  # one keypoint of j per match: the closest of those that chose it
        qi = qi[np.argsort(dist[qi], kind="stable")]
        _, first = np.unique(fwd[qi], return_index=True)
        qi = np.sort(qi[first])
    return np.stack([qi, fwd[qi]], axis=1)


def verified_matches(
    desc_i: np.ndarray,
    desc_j: np.ndarray,
    xn_i: np.ndarray,
    xn_j: np.ndarray,
    E: np.ndarray,
    focal_px: float,
    norm: int,
    max_sampson_px: float = 3.0,
    ratio: float = 0.85,
) -> np.ndarray:
    """Matches (M×2 keypoint indices) of views i, j that agree with their known ``E``.

    ``xn_*``: undistorted normalised coordinates of the keypoints (N×2);
    ``focal_px``: the focal length that turns normalised distances into pixels.
    """
    m = match_descriptors(desc_i, desc_j, norm, ratio)
    if len(m) == 0:
        return m
    d = sampson_distance(E, xn_i[m[:, 0]], xn_j[m[:, 1]]) * focal_px
    return m[d <= max_sampson_px]
