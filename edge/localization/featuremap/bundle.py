"""Bundle adjustment of the map's points AND camera poses, the labels as priors.

``scipy.optimize.least_squares`` (trust-region reflective, LSMR steps) over

* per view ``rvec, tvec`` of ``T_cam←world`` (Rodrigues vector, rad; metres),
* per point ``X`` (world, m),

with whitened residuals, so that one robust loss (``huber`` by default, scale
``loss_scale`` in σ units) treats a mismatched feature and a wrong label alike:

* **reprojection**: ``(π(R X + t) − x) · f / σ_px`` per observation, ``x`` the undistorted
  normalised keypoint, ``f`` the view's focal length (px), ``σ_px`` the keypoint noise;
* **pose prior** per view: ``log(R R_labelᵀ) / σ_rot`` (rad) and ``(t − t_label) / σ_t`` (m).
  The marker gives ``t`` (the marker centre in the camera) to about 0.1–0.2 % of the
  distance and the rotation to about 0.1° (docs/trackers.md); the camera *position*
  ``−Rᵀt`` inherits the rotation error times the distance, which is what bundle
  adjustment corrects.

The Jacobian is analytic (:func:`jacobian`: a residual depends on one view's 6
parameters and one point's 3; the rotation through SO(3)'s left Jacobian), in the
sparsity pattern of :func:`_sparsity_fast`. Finite differences on that pattern needed
about 9 residual evaluations per Jacobian and were 76 % of the adjustment's time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

# scipy and threadpoolctl are imported where used: ``edge.localization`` (which every
# estimator imports) would otherwise pay ~1 s of scipy imports at start-up


@dataclass(frozen=True)
class PriorSigmas:
    """The labels' uncertainty: ``rotation_deg`` (rad in the residual), ``t_fraction`` of
    the camera–world-origin distance with a floor ``t_min_m`` (metres)."""

    rotation_deg: float = 0.1
    t_fraction: float = 0.002
    t_min_m: float = 0.0005

    def to_dict(self) -> dict[str, float]:
        return {
            "rotation_deg": self.rotation_deg,
            "t_fraction_of_distance": self.t_fraction,
            "t_min_m": self.t_min_m,
        }


@dataclass
class BundleResult:
    """Refined ``rvecs``/``tvecs`` (V×3, ``T_cam←world``), ``points`` (N×3 world, m),
    per-observation reprojection errors (px) after the last pass, cost history, and
    the conditional standard deviations of every view's pose (its 6×6 information block
    with the points held fixed, so a lower bound): ``rotation_std_deg`` (V, the least
    determined axis) and ``position_std_m`` (V, the camera centre's largest axis)."""

    rvecs: np.ndarray
    tvecs: np.ndarray
    points: np.ndarray
    errors_px: np.ndarray
    initial_rms_px: float
    final_rms_px: float
    nfev: int
    rotation_std_deg: np.ndarray
    position_std_m: np.ndarray


def project(
    rvecs: np.ndarray, tvecs: np.ndarray, X: np.ndarray, view: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised projections (M×2) and depths (M) of points ``X`` (M×3).

    With ``view`` (M indices) the poses are per view (``rvecs``/``tvecs`` V×3, one
    rotation matrix per view: 25× cheaper than a rotation per observation); without it
    they are per row (M×3 each)."""
    from scipy.spatial.transform import Rotation

    if view is None:
        Xc = Rotation.from_rotvec(rvecs).apply(X) + tvecs
    else:
        R = Rotation.from_rotvec(rvecs).as_matrix()
        Xc = np.einsum("mij,mj->mi", R[view], X) + tvecs[view]
    z = Xc[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    return Xc[:, :2] / zs[:, None], z


def _sparsity_fast(
    n_views: int, n_points: int, obs_view: np.ndarray, obs_point: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """The Jacobian's sparsity pattern as COO ``(rows, columns, shape)``: per observation
    its two rows over the view's 6 and the point's 3 columns, per view its 6 prior rows
    over its 6 columns (the order :func:`jacobian` fills)."""
    m = len(obs_view)
    r_obs = np.repeat(np.arange(2 * m), 9)
    cam_cols = (6 * obs_view[:, None] + np.arange(6)).repeat(2, axis=0)
    pt_cols = (6 * n_views + 3 * obs_point[:, None] + np.arange(3)).repeat(2, axis=0)
    c_obs = np.concatenate([cam_cols, pt_cols], axis=1).ravel()
    r_pri = np.repeat(2 * m + np.arange(6 * n_views), 6)
    c_pri = np.tile(np.arange(6), 6 * n_views) + 6 * np.repeat(np.arange(n_views), 36)
    rows = np.concatenate([r_obs, r_pri])
    cols = np.concatenate([c_obs, c_pri])
    shape = (2 * m + 6 * n_views, 6 * n_views + 3 * n_points)
    return rows, cols, shape


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]×`` of each row of ``v`` (N×3 → N×3×3)."""
    z = np.zeros(len(v))
    return np.stack(
        [
            np.stack([z, -v[:, 2], v[:, 1]], axis=1),
            np.stack([v[:, 2], z, -v[:, 0]], axis=1),
            np.stack([-v[:, 1], v[:, 0], z], axis=1),
        ],
        axis=1,
    )


def left_jacobian(w: np.ndarray, inverse: bool = False) -> np.ndarray:
    """SO(3)'s left Jacobian ``J_l(ω)`` (or its inverse) of each rotation vector (N×3 →
    N×3×3): ``exp([ω + δ]×) ≈ exp([J_l(ω) δ]×) exp([ω]×)``."""
    theta = np.linalg.norm(w, axis=1)
    W = _skew(w)
    W2 = W @ W
    small = theta < 1e-6
    t = np.where(small, 1.0, theta)
    if inverse:
        b = np.full(len(theta), -0.5)
        c = np.where(small, 1.0 / 12.0, 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    else:
        b = np.where(small, 0.5, (1.0 - np.cos(t)) / t**2)
        c = np.where(small, 1.0 / 6.0, (t - np.sin(t)) / t**3)
    return np.asarray(np.eye(3) + b[:, None, None] * W + c[:, None, None] * W2)


def jacobian(
    p: np.ndarray,
    n_v: int,
    obs_view: np.ndarray,
    obs_point: np.ndarray,
    scale_obs: np.ndarray,
    prior_rvecs: np.ndarray,
    w_rot: np.ndarray,
    w_t: np.ndarray,
    pattern: tuple[np.ndarray, np.ndarray, tuple[int, int]],
) -> Any:
    """The residuals' Jacobian at ``p`` (see :func:`bundle_adjust`), a CSR matrix in
    ``pattern`` (rows, columns, shape of :func:`_sparsity_fast`). ``scale_obs``: per
    observation ``f / σ_px``."""
    from scipy.sparse import csr_matrix
    from scipy.spatial.transform import Rotation

    cams = p[: 6 * n_v].reshape(n_v, 6)
    rv, tv = cams[:, :3], cams[:, 3:]
    X = p[6 * n_v :].reshape(-1, 3)[obs_point]
    R = Rotation.from_rotvec(rv).as_matrix()
    RX = np.einsum("mij,mj->mi", R[obs_view], X)
    Xc = RX + tv[obs_view]
    z = np.where(np.abs(Xc[:, 2]) < 1e-9, 1e-9, Xc[:, 2])
    # d(x/z, y/z)/dXc, times f/σ (m×2×3)
    P = np.zeros((len(z), 2, 3))
    P[:, 0, 0] = P[:, 1, 1] = 1.0 / z
    P[:, 0, 2] = -Xc[:, 0] / z**2
    P[:, 1, 2] = -Xc[:, 1] / z**2
    P *= scale_obs[:, None, None]
    d_rot = P @ (-_skew(RX) @ left_jacobian(rv)[obs_view])
    d_point = P @ R[obs_view]
    data_obs = np.concatenate([d_rot, P, d_point], axis=2)  # rows: rvec, tvec, point
    # priors: log(R R_labelᵀ)·w_rot (d = J_l(φ)⁻¹ J_l(ω)) and (t − t_label)·w_t
    phi = (Rotation.from_rotvec(rv) * Rotation.from_rotvec(prior_rvecs).inv()).as_rotvec()
    block = np.zeros((n_v, 6, 6))
    block[:, :3, :3] = (left_jacobian(phi, inverse=True) @ left_jacobian(rv)) * w_rot[:, None, None]
    block[:, 3:, 3:] = np.eye(3) * w_t[:, None, None]
    rows, cols, shape = pattern
    data = np.concatenate([data_obs.ravel(), block.ravel()])
    return csr_matrix((data, (rows, cols)), shape=shape)


def bundle_adjust(
    rvecs0: np.ndarray,
    tvecs0: np.ndarray,
    points0: np.ndarray,
    obs_view: np.ndarray,
    obs_point: np.ndarray,
    obs_xn: np.ndarray,
    focal_px: np.ndarray,
    prior_rvecs: np.ndarray,
    prior_tvecs: np.ndarray,
    sigma_rot_rad: np.ndarray,
    sigma_t_m: np.ndarray,
    sigma_px: float | np.ndarray = 1.0,
    loss: str = "huber",
    loss_scale: float = 2.0,
    max_nfev: int = 100,
) -> BundleResult:
    """Refine views and points (see the module doc). ``obs_*``: per observation its view,
    point and undistorted normalised keypoint; ``focal_px``: per view; ``sigma_px``: the
    keypoints' standard deviation (px; scalar or per observation, e.g. the pyramid
    scale); ``sigma_rot_rad``/``sigma_t_m``: per view prior standard deviations."""
    from scipy.spatial.transform import Rotation
    from threadpoolctl import threadpool_limits

    n_v, n_p = len(rvecs0), len(points0)
    obs_view = np.asarray(obs_view, dtype=np.int64)
    obs_point = np.asarray(obs_point, dtype=np.int64)
    f_obs = np.asarray(focal_px, dtype=np.float64)[obs_view]
    s_obs = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), f_obs.shape)
    prior_rot = Rotation.from_rotvec(prior_rvecs)
    w_rot = 1.0 / np.asarray(sigma_rot_rad, dtype=np.float64)
    w_t = 1.0 / np.asarray(sigma_t_m, dtype=np.float64)

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cams = p[: 6 * n_v].reshape(n_v, 6)
        return cams[:, :3], cams[:, 3:], p[6 * n_v :].reshape(n_p, 3)

    def residuals(p: np.ndarray) -> np.ndarray:
        rv, tv, X = unpack(p)
        proj, _ = project(rv, tv, X[obs_point], obs_view)
        r_obs = (proj - obs_xn) * (f_obs / s_obs)[:, None]
        r_rot = (Rotation.from_rotvec(rv) * prior_rot.inv()).as_rotvec() * w_rot[:, None]
        r_t = (tv - prior_tvecs) * w_t[:, None]
        r_pri = np.concatenate([r_rot, r_t], axis=1)
        return np.concatenate([r_obs.ravel(), r_pri.ravel()])

    x0 = np.concatenate([np.hstack([rvecs0, tvecs0]).ravel(), np.asarray(points0).ravel()])
    r0 = residuals(x0)
    m = len(obs_view)
    e0 = np.linalg.norm(r0[: 2 * m].reshape(-1, 2), axis=1) * s_obs
    initial_rms = float(np.sqrt(np.mean(e0**2))) if m else 0.0
    pattern = _sparsity_fast(n_v, n_p, obs_view, obs_point)
    scale_obs = f_obs / s_obs

    def jac(p: np.ndarray) -> Any:
        return jacobian(p, n_v, obs_view, obs_point, scale_obs, prior_rvecs, w_rot, w_t, pattern)

    # one BLAS thread: LSMR's many small dot products were 3.5x slower with OpenBLAS's
    # threads on a loaded 2-core machine (12.8 s → 3.7 s for 57 views, measured)
    with threadpool_limits(limits=1, user_api="blas"):
        res = _solve(residuals, x0, jac, loss, loss_scale, max_nfev)
    rv, tv, X = unpack(res.x)
    errors = np.linalg.norm(residuals(res.x)[: 2 * m].reshape(-1, 2), axis=1) * s_obs
    rot_std, pos_std = _pose_std(res.jac, rv, tv, n_v)
    return BundleResult(
        rvecs=rv.copy(),
        tvecs=tv.copy(),
        points=X.copy(),
        errors_px=errors,
        initial_rms_px=initial_rms,
        final_rms_px=float(np.sqrt(np.mean(errors**2))) if m else 0.0,
        nfev=int(res.nfev),
        rotation_std_deg=rot_std,
        position_std_m=pos_std,
    )


def _solve(
    residuals: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    jac: Callable[[np.ndarray], Any],
    loss: str,
    loss_scale: float,
    max_nfev: int,
) -> Any:
    from scipy.optimize import least_squares

    return least_squares(
        residuals,
        x0,
        jac=jac,
        method="trf",
        tr_solver="lsmr",
        loss=loss,
        f_scale=loss_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        # tight tolerances: with LSMR steps the early steps are small and the default
        # tolerances stopped far from the optimum (first-order optimality 1e5, measured)
        xtol=1e-14,
        ftol=1e-12,
    )


def _pose_std(jac: Any, rv: np.ndarray, tv: np.ndarray, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """Conditional per-view standard deviations from the Gauss–Newton information blocks
    (residuals are whitened, so the covariance is the inverse information)."""
    J = jac.tocsc()[:, : 6 * n_v]
    info = (J.T @ J).toarray() if n_v * 6 <= 4000 else None
    rot = np.full(n_v, np.nan)
    pos = np.full(n_v, np.nan)
    for v in range(n_v):
        if info is not None:
            block = info[6 * v : 6 * v + 6, 6 * v : 6 * v + 6]
        else:
            Jv = J[:, 6 * v : 6 * v + 6]
            block = (Jv.T @ Jv).toarray()
        try:
            cov = np.linalg.inv(block)
        except np.linalg.LinAlgError:
            continue
        rot[v] = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0.0))))
        # camera centre c = -R(rvec)^T t: its Jacobian by central differences (3×6)
        Jc = np.zeros((3, 6))
        p0 = np.concatenate([rv[v], tv[v]])
        for k in range(6):
            h = np.zeros(6)
            h[k] = 1e-6
            Jc[:, k] = (_centre(p0 + h) - _centre(p0 - h)) / 2e-6
        pos[v] = float(np.sqrt(max(np.linalg.eigvalsh(Jc @ cov @ Jc.T).max(), 0.0)))
    return rot, pos


def _centre(p: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(p[:3]).as_matrix()
    return np.asarray(-R.T @ p[3:])
