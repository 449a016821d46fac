"""One frame against the feature map: candidate points → matching → PnP-RANSAC + LM.

* **With a prior pose** (the last good pose, or a regressor's): the ``views`` mapping
  views nearest to it (camera centre distance + axis angle × viewing distance) give the
  candidate observations; their points are projected with the prior and the frame's
  own intrinsics, and each is matched to the frame's keypoints within
  ``radius_px`` (descriptor distance, ratio test among the keypoints in reach).
* **Without one**: the frame's descriptors against every map point's representative
  descriptor through an approximate nearest-neighbour index (``cv2.FlannBasedMatcher``:
  LSH for ORB, k-d trees for SIFT; ratio test), the mapping views' vote, PnP-RANSAC on
  those, then one guided pass from that pose.
* Each solve: ``cv2.solvePnPRansac`` (EPnP hypotheses, ``ransac_px`` threshold), then
  ``cv2.solvePnPRefineLM`` on the inliers, then a second guided pass from the refined pose
  with a small radius (more, and more exact, inliers) and a final refinement.

Poses here are ``T_cam←world`` ``(rvec, tvec)`` as OpenCV gives them; world = the map's
frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from edge import CameraPose, Intrinsics
from edge.localization import FeatureMap

# a projected map point is compared with at most this many keypoints around it (the
# nearest in the image; a 40 px circle holds ~16 of 3000 keypoints at 1280×720; 24 gave
# 167 instead of 164 confident of 200 held-out views)
REACH_K = 16

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.int32)


def descriptor_distance(a: np.ndarray, b: np.ndarray, binary: bool) -> np.ndarray:
    """Row-wise distances of two equally long descriptor arrays (Hamming bits or L2)."""
    if binary:
        return np.asarray(_POPCOUNT[np.bitwise_xor(a, b)].sum(axis=1))
    d = a.astype(np.float32) - b.astype(np.float32)
    return np.asarray(np.sqrt(np.einsum("ij,ij->i", d, d)))


@dataclass
class Solution:
    """A solved pose: ``rvec``/``tvec`` (``T_cam←world``), the inliers' frame points
    (N×2 px) and map point ids, and their RMS reprojection error (px)."""

    rvec: np.ndarray
    tvec: np.ndarray
    xy: np.ndarray
    point_ids: np.ndarray
    rms_px: float
    matches: int

    @property
    def inliers(self) -> int:
        return len(self.point_ids)

    def position_std_m(self, points: np.ndarray, intr: Intrinsics) -> float:
        """The camera centre's standard deviation (m, largest axis) predicted from the
        inliers' geometry at their RMS error (Gauss–Newton, ``cv2.projectPoints``'s
        Jacobian): large when the inliers are degenerate (on a line, in a small patch)."""
        X = points[self.point_ids].reshape(-1, 1, 3)
        _, J = cv2.projectPoints(X, self.rvec, self.tvec, intr.K, intr.dist)
        J6 = J[:, :6]
        try:
            cov = np.linalg.inv(J6.T @ J6) * max(self.rms_px, 0.5) ** 2
        except np.linalg.LinAlgError:
            return float("inf")
        Jc = np.zeros((3, 6))
        p0 = np.concatenate([self.rvec, self.tvec])
        for k in range(6):
            h = np.zeros(6)
            h[k] = 1e-6
            Jc[:, k] = (_centre(p0 + h) - _centre(p0 - h)) / 2e-6
        return float(np.sqrt(max(np.linalg.eigvalsh(Jc @ cov @ Jc.T).max(), 0.0)))

    def halves_disagreement_m(self, points: np.ndarray, intr: Intrinsics) -> float:
        """How far (m) the camera centre moves when the pose is refined (LM) on one half
        of the inliers only — the left, right, top and bottom halves of the image, split
        at the inliers' median — the largest of the four.

        A right pose is held by all its inliers alike; a wrong one that many inliers
        agree with (matches slid along a repeated hazard stripe, a patch of the map
        whose points are off) is held by some of them and moves when they are left out.
        On new-object's 333-view map and 200 held-out views at 1280×720 the four poses
        30–90 mm off moved by 40–96 mm, 95 % of those within 20 mm by ≤ 30 mm."""
        X = points[self.point_ids].reshape(-1, 1, 3)
        x = self.xy.reshape(-1, 1, 2)
        centre = _centre(np.concatenate([self.rvec, self.tvec]))
        worst = 0.0
        for axis in (0, 1):
            median = np.median(self.xy[:, axis])
            for half in (self.xy[:, axis] <= median, self.xy[:, axis] > median):
                if half.sum() < 6:
                    return float("inf")
                rv, tv = cv2.solvePnPRefineLM(
                    X[half], x[half], intr.K, intr.dist,
                    self.rvec.copy().reshape(3, 1), self.tvec.copy().reshape(3, 1),
                )  # fmt: skip
                moved = _centre(np.concatenate([rv.reshape(3), tv.reshape(3)])) - centre
                worst = max(worst, float(np.linalg.norm(moved)))
        return worst

    def pose(self) -> CameraPose:
        R, _ = cv2.Rodrigues(self.rvec)
        return CameraPose.from_cam_marker(R, self.tvec.reshape(3))


def _centre(p: np.ndarray) -> np.ndarray:
    R, _ = cv2.Rodrigues(p[:3])
    return np.asarray(-R.T @ p[3:])


def solve_pnp(
    X: np.ndarray,
    xy: np.ndarray,
    ids: np.ndarray,
    intr: Intrinsics,
    ransac_px: float,
    iterations: int,
    guess: tuple[np.ndarray, np.ndarray] | None = None,
) -> Solution | None:
    """PnP-RANSAC + LM refinement of N 3D–2D pairs; ``None`` below 6 inliers."""
    if len(X) < 6:
        return None
    X = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, 1, 3)
    x = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 1, 2)
    try:
        if guess is not None:
            rv, tv = guess[0].copy().reshape(3, 1), guess[1].copy().reshape(3, 1)
            ok, rv, tv, inl = cv2.solvePnPRansac(
                X, x, intr.K, intr.dist, rv, tv, useExtrinsicGuess=True,
                iterationsCount=iterations, reprojectionError=ransac_px, confidence=0.999,
                flags=cv2.SOLVEPNP_ITERATIVE,
            )  # fmt: skip
        else:
            ok, rv, tv, inl = cv2.solvePnPRansac(
                X, x, intr.K, intr.dist, iterationsCount=iterations,
                reprojectionError=ransac_px, confidence=0.999, flags=cv2.SOLVEPNP_EPNP,
            )  # fmt: skip
    except cv2.error:
        return None
    if not ok or inl is None or len(inl) < 6:
        return None
    inl = inl.ravel()
    rv, tv = cv2.solvePnPRefineLM(X[inl], x[inl], intr.K, intr.dist, rv, tv)
    proj, _ = cv2.projectPoints(X[inl], rv, tv, intr.K, intr.dist)
    err = np.linalg.norm(proj.reshape(-1, 2) - x[inl].reshape(-1, 2), axis=1)
    keep = err <= ransac_px
    inl = inl[keep]
    if len(inl) < 6:
        return None
    rms = float(np.sqrt(np.mean(err[keep] ** 2)))
    return Solution(rv.reshape(3), tv.reshape(3), xy[inl], ids[inl], rms, len(X))


# up to this many map points a relocalization compares every descriptor (exact, ~20 ms
# for 2000 queries); above, an LSH index answers (approximate: on a 4700-point map it
# found a confident pose for 6 of 20 held-out views where brute force found 12)
EXACT_MAX_POINTS = 8000


def point_index(descriptors: np.ndarray, binary: bool) -> cv2.DescriptorMatcher:
    """A nearest-neighbour index over the map points' descriptors (one row per point):
    brute force up to ``EXACT_MAX_POINTS`` points, else approximate — LSH for binary ORB
    (12 tables, 20-bit keys, no multi-probe), 4 randomized k-d trees for SIFT. OpenCV's
    RNG is seeded first (``cv2.setRNGSeed(0)``): the hash functions, so every match and
    pose, are the same in every run.

    Against the 66 000 points of new-object's 333-view map and 2000 ORB queries of a
    1280×720 held-out view, LSH takes ~15 ms; brute force over every point took ~540 ms,
    and over the 4000 longest tracks it could afford it solved 149 of 200 held-out views
    where the index solves 190 (docs/models.md, "Relocalization")."""
    rows: np.ndarray[Any, np.dtype[np.uint8 | np.float32]] = np.ascontiguousarray(
        descriptors, dtype=np.uint8 if binary else np.float32
    )
    index: cv2.DescriptorMatcher
    if len(rows) <= EXACT_MAX_POINTS:
        index = cv2.BFMatcher(cv2.NORM_HAMMING if binary else cv2.NORM_L2)
    else:
        params: dict[str, bool | int | float | str] = (
            {"algorithm": 6, "table_number": 12, "key_size": 20, "multi_probe_level": 0}
            if binary
            else {"algorithm": 1, "trees": 4}
        )
        index = cv2.FlannBasedMatcher(params, {"checks": 32 if binary else 64})
        cv2.setRNGSeed(0)  # train() draws the hash functions (the trees)
    index.add([rows])
    index.train()
    return index


class MapMatcher:
    """Matching of frames against one :class:`FeatureMap` (see the module doc).

    ``views``: mapping views whose points are candidates; ``radius_px``: search radius
    around a prior's projection (pixels of a 1280-wide frame, scaled with the width);
    ``max_distance``: descriptor distance (ORB: Hamming bits; SIFT: L2); ``ratio``: the
    best candidate within reach must beat the second by this factor.
    """

    def __init__(
        self,
        fmap: FeatureMap,
        views: int = 6,
        radius_px: float = 40.0,
        max_distance: float = 64.0,
        ratio: float = 0.9,
        ransac_px: float = 4.0,
        fine_min: int = 30,
    ) -> None:
        self.map = fmap
        self.binary = fmap.feature.kind == "orb"
        self.views = views
        self.radius_px = radius_px
        self.max_distance = max_distance if self.binary else max(max_distance, 250.0)
        self.ratio = ratio
        self.ransac_px = ransac_px
        self.fine_min = fine_min
        self.centres = fmap.view_centres()
        self.axes = fmap.view_R_cw[:, 2, :]
        self.depth = np.maximum(np.linalg.norm(fmap.view_t_cw, axis=1), 0.1)
        order = np.argsort(fmap.obs_view, kind="stable")
        cuts = np.searchsorted(fmap.obs_view[order], np.arange(fmap.n_views + 1))
        self.obs_of_view = [order[cuts[v] : cuts[v + 1]] for v in range(fmap.n_views)]
        self.index = point_index(fmap.point_descriptors, self.binary)
        # which mapping views see each point (n_points × n_views), for the views' vote
        self.point_views = csr_matrix(
            (np.ones(len(fmap.obs_point), dtype=np.float32), (fmap.obs_point, fmap.obs_view)),
            shape=(fmap.n_points, fmap.n_views),
        )

    # -- candidates --------------------------------------------------------------------

    def nearest_views(self, prior: CameraPose) -> np.ndarray:
        """The ``views`` mapping views closest to ``prior`` (position + axis angle)."""
        R_wc = prior.rotation_world_cam()
        axis = R_wc[:, 2]
        d = np.linalg.norm(self.centres - prior.position, axis=1)
        ang = np.arccos(np.clip(self.axes @ axis, -1.0, 1.0))
        score = d + ang * self.depth
        return np.argsort(score)[: self.views]

    def candidates(self, prior: CameraPose) -> np.ndarray:
        """Observation indices of the nearest views (unique per point: the nearest view's)."""
        obs = np.concatenate([self.obs_of_view[v] for v in self.nearest_views(prior)])
        _, first = np.unique(self.map.obs_point[obs], return_index=True)
        return obs[np.sort(first)]

    def visible(self, sol: Solution, intr: Intrinsics) -> int:
        """How many candidate points of the views nearest ``sol``'s pose project into the
        frame in front of the camera: what a right pose should find again."""
        pid = self.map.obs_point[self.candidates(sol.pose())]
        X = self.map.points[pid]
        R, _ = cv2.Rodrigues(sol.rvec)
        front = X @ R[2] + sol.tvec[2] > 0.05
        if not front.any():
            return 0
        proj, _ = cv2.projectPoints(
            X[front].reshape(-1, 1, 3), sol.rvec, sol.tvec, intr.K, intr.dist
        )
        u, v = proj.reshape(-1, 2).T
        return int(np.count_nonzero((u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)))

    # -- matching ----------------------------------------------------------------------

    def guided(
        self,
        xy: np.ndarray,
        desc: np.ndarray,
        tree: cKDTree,
        intr: Intrinsics,
        rvec: np.ndarray,
        tvec: np.ndarray,
        obs: np.ndarray,
        radius_px: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Projection-guided matches: ``(frame keypoint indices, map point ids)``."""
        fmap = self.map
        pid = fmap.obs_point[obs]
        X = fmap.points[pid]
        R, _ = cv2.Rodrigues(rvec)
        z = X @ R[2] + tvec[2]
        front = z > 0.05
        if not front.any():
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        obs, pid, X = obs[front], pid[front], X[front]
        proj, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, tvec, intr.K, intr.dist)
        proj = proj.reshape(-1, 2)
        w, h = intr.size
        inside = (proj[:, 0] > -radius_px) & (proj[:, 0] < w + radius_px)
        inside &= (proj[:, 1] > -radius_px) & (proj[:, 1] < h + radius_px)
        obs, pid, proj = obs[inside], pid[inside], proj[inside]
        if len(obs) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        # the ``REACH_K`` keypoints nearest each projection, within the radius (missing
        # neighbours come back with index len(xy) and an infinite distance)
        k = min(REACH_K, len(xy))
        px, kp = tree.query(proj, k=k, distance_upper_bound=radius_px)
        px, kp = px.reshape(len(proj), k), kp.reshape(len(proj), k)
        near = np.isfinite(px)
        if not near.any():
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        dist = np.full(kp.shape, np.inf)
        rows, cols = np.nonzero(near)
        dist[rows, cols] = descriptor_distance(
            fmap.obs_desc[obs[rows]], desc[kp[rows, cols]], self.binary
        )
        # the best and the second-best keypoint of each candidate point (ratio test)
        best_col = dist.argmin(axis=1)
        best_d = dist[np.arange(len(dist)), best_col]
        second_d = np.partition(dist, 1, axis=1)[:, 1] if k > 1 else np.full(len(dist), np.inf)
        ok = (best_d <= self.max_distance) & (best_d < self.ratio * second_d)
        m_kp = kp[np.flatnonzero(ok), best_col[ok]].astype(np.int64)
        m_pid, m_d = pid[ok].astype(np.int64), best_d[ok]
        if len(m_kp) == 0:
            return m_kp, m_pid
        # one map point per keypoint: the closest in descriptor space
        order = np.lexsort((m_d, m_kp))
        m_kp, m_pid = m_kp[order], m_pid[order]
        first = np.r_[True, m_kp[1:] != m_kp[:-1]]
        return m_kp[first], m_pid[first]

    def unguided(
        self, desc: np.ndarray, ratio: float = 0.8, top_views: int = 3
    ) -> tuple[np.ndarray, np.ndarray]:
        """The frame against every map point (:func:`point_index`), then the mapping
        views' vote: ``(frame keypoint indices, map point ids)`` of the ratio-test matches
        whose points the ``top_views`` most voted views see (all of them if that leaves
        fewer than 12)."""
        if len(desc) < 2 or self.map.n_points < 2:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        q = desc if self.binary else desc.astype(np.float32)
        knn = self.index.knnMatch(q, k=2)
        pairs = [m for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        kp = np.fromiter((m[0].queryIdx for m in pairs), np.int64, len(pairs))
        pid = np.fromiter((m[0].trainIdx for m in pairs), np.int64, len(pairs))
        if len(pid) < 12:
            return kp, pid
        votes = np.asarray(self.point_views[pid].sum(axis=0)).ravel()
        best = np.argsort(-votes)[:top_views]
        seen = np.asarray(self.point_views[pid][:, best].sum(axis=1)).ravel() > 0
        return (kp[seen], pid[seen]) if seen.sum() >= 12 else (kp, pid)

    def locate(
        self,
        xy: np.ndarray,
        desc: np.ndarray,
        intr: Intrinsics,
        prior: CameraPose | None,
        kp_scale: np.ndarray | None = None,
    ) -> Solution | None:
        """The pose of a frame with keypoints ``xy`` (px), descriptors ``desc`` and
        pyramid scales ``kp_scale`` (the last refinement uses the finer keypoints)."""
        if len(xy) < 6:
            return None
        scale = intr.width / 1280.0
        tree = cKDTree(xy)
        sol: Solution | None = None
        if prior is not None:
            R, t = prior.as_cam_marker()
            rvec, _ = cv2.Rodrigues(R)
            obs = self.candidates(prior)
            kp, pid = self.guided(
                xy, desc, tree, intr, rvec.reshape(3), t, obs, self.radius_px * scale
            )
            sol = solve_pnp(
                self.map.points[pid], xy[kp], pid, intr, self.ransac_px * max(scale, 0.5), 300
            )
        if sol is None:
            kp, pid = self.unguided(desc)
            sol = solve_pnp(
                self.map.points[pid], xy[kp], pid, intr, 1.5 * self.ransac_px * max(scale, 0.5),
                1000,
            )  # fmt: skip
            if sol is None:
                return None
        # refine: guided again from the solved pose, small radius
        obs = self.candidates(sol.pose())
        kp, pid = self.guided(xy, desc, tree, intr, sol.rvec, sol.tvec, obs, 8.0 * max(scale, 0.5))
        refined = solve_pnp(
            self.map.points[pid], xy[kp], pid, intr, self.ransac_px * max(scale, 0.5), 100,
            guess=(sol.rvec, sol.tvec),
        )  # fmt: skip
        best = refined if refined is not None and refined.inliers >= sol.inliers else sol
        if kp_scale is not None and best is refined and refined is not None:
            best = self._refine_fine(best, xy, kp, kp_scale, intr)
        return best

    def _refine_fine(
        self, sol: Solution, xy: np.ndarray, kp: np.ndarray, kp_scale: np.ndarray, intr: Intrinsics
    ) -> Solution:
        """LM on the inliers found at the finest pyramid levels (scale ≤ 1.5), when there
        are ``fine_min`` of them: coarse-level keypoints are located ±scale px."""
        lookup = {tuple(p): s for p, s in zip(xy[kp], kp_scale[kp])}
        fine = np.array([lookup.get(tuple(p), 9.0) <= 1.5 for p in sol.xy])
        if fine.sum() < self.fine_min:
            return sol
        X = self.map.points[sol.point_ids[fine]].reshape(-1, 1, 3)
        x = sol.xy[fine].reshape(-1, 1, 2)
        rv, tv = cv2.solvePnPRefineLM(
            X, x, intr.K, intr.dist, sol.rvec.copy().reshape(3, 1), sol.tvec.copy().reshape(3, 1)
        )
        proj, _ = cv2.projectPoints(
            self.map.points[sol.point_ids].reshape(-1, 1, 3), rv, tv, intr.K, intr.dist
        )
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - sol.xy) ** 2, axis=1))))
        return Solution(rv.reshape(3), tv.reshape(3), sol.xy, sol.point_ids, rms, sol.matches)
