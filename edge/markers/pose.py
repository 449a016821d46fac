"""Tracker-neutral pose estimation of square markers and marker rigs.

Every tracker (``aruco``, ``apriltag``, ``artoolkit``) hands its corners to this module, so
the three share one way to solve a square, resolve the planar two-fold ambiguity ("flip"),
solve a whole rig jointly and score reliability. Corner refinement is
:mod:`edge.markers.refine`.

Conventions (see :mod:`edge.types`):

* corners are in pixels, shape 4×2, ordered TL, TR, BR, BL in the marker's upright
  reading; the object points are :func:`edge.rig.square_corners` (x right, y up, z out of
  the face), exactly what ``SOLVEPNP_IPPE_SQUARE`` expects;
* poses are ``T_cam←element`` (``X_cam = R @ X_element + t``), metres and radians;
* reprojection errors are RMS over the points, in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edge import geometry
from edge.errors import InputError
from edge.rig import square_corners
from edge.types import Intrinsics

# A pose pair whose error ratio err(best)/err(second) is above this is "ambiguous": the
# choice between the two IPPE solutions is then made by temporal consistency.
AMBIGUITY_THRESHOLD = 0.4
# Reprojection errors below this floor (px) are treated as equal when forming the ratio,
# so that two near-perfect fits of a noise-free image are not called unambiguous by 1e-9.
ERROR_FLOOR_PX = 0.05
# Corner noise (px RMS) of refined corners on real-looking frames: two IPPE solutions whose
# reprojection errors differ by less than this cannot be told apart (see flip_margin_factor).
FLIP_NOISE_PX = 0.1
# ... for squares of at least this mean side (px); smaller ones are noisier in inverse
# proportion to their side (flip_noise_px): on the simulator at 640×480, 24 px squares at
# 2 m fitted their wrong IPPE branch better by up to 0.27 px (docs/trackers.md).
FLIP_NOISE_SIDE_PX = 48.0
# Ambiguity reported when both IPPE solutions refine to the same pose (one minimum).
MERGED_AMBIGUITY = 0.01

_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 1e-10)


@dataclass
class SquarePose:
    """Pose of one square element.

    ``R``, ``t``: ``T_cam←element`` (3×3, 3-vector in metres). ``reprojection_error``: RMS
    corner error of the chosen solution in pixels. ``ambiguity``: err(best)/err(second) of
    the two IPPE solutions, in (0, 1] (small = unambiguous, 1 = the two are equally good).
    ``reliability`` in [0, 1] from :func:`reliability_score`. ``alternative`` is the other
    IPPE solution ``(R, t)`` (refined), ``alternative_error`` its RMS error in pixels;
    ``flipped_by_history`` is True when the solution with the larger error was kept because
    it agrees with ``previous_R``.
    """

    R: np.ndarray
    t: np.ndarray
    reprojection_error: float
    ambiguity: float
    reliability: float
    alternative: tuple[np.ndarray, np.ndarray] | None = None
    alternative_error: float = float("inf")
    side_px: float = 0.0
    flipped_by_history: bool = False

    @property
    def rvec(self) -> np.ndarray:
        return geometry.axis_angle(self.R)


def check_points(points_px: np.ndarray, n: int | None, what: str) -> np.ndarray:
    pts = np.asarray(points_px, dtype=np.float64)
    if pts.ndim == 3 and pts.shape[1] == 1:
        pts = pts[:, 0, :]
    if pts.ndim != 2 or pts.shape[1] != 2 or (n is not None and pts.shape[0] != n):
        want = f"{n}×2" if n is not None else "N×2"
        raise InputError(f"{what}: expected {want} pixel coordinates, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{what}: pixel coordinates contain NaN or infinity")
    return pts


def reprojection_rms(
    points_3d: np.ndarray, points_px: np.ndarray, R: np.ndarray, t: np.ndarray, intr: Intrinsics
) -> float:
    """RMS distance in pixels between ``points_px`` and the projection of ``points_3d``
    (object frame, metres) through ``T_cam←object = (R, t)``."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return _rms(points_3d, points_px, rvec, t, intr)


def _rms(
    points_3d: np.ndarray, points_px: np.ndarray, rvec: np.ndarray, t: np.ndarray, intr: Intrinsics
) -> float:
    """:func:`reprojection_rms` from a Rodrigues vector ``rvec`` (rad) instead of ``R``."""
    proj, _ = cv2.projectPoints(
        np.asarray(points_3d, dtype=np.float64),
        rvec,
        np.asarray(t, dtype=np.float64),
        intr.K,
        intr.dist,
    )
    d = proj.reshape(-1, 2) - np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    return math.sqrt(float((d * d).sum()) / d.shape[0])


def _refine_lm(
    obj: np.ndarray, img: np.ndarray, intr: Intrinsics, R: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(R, t, rms px)`` after ``solvePnPRefineLM`` from ``(R, t)`` (object → camera, m)."""
    rvec0, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    tvec0 = np.asarray(t, dtype=np.float64).reshape(3, 1).copy()
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.K, intr.dist, rvec0, tvec0, _LM_CRITERIA)
    R2 = np.asarray(cv2.Rodrigues(rvec)[0], dtype=np.float64)
    return R2, np.asarray(tvec).reshape(3), _rms(obj, img, rvec, tvec, intr)


def _clip01(x: float, lo: float = 0.0) -> float:
    """``x`` clipped to ``[lo, 1]`` (plain floats: ``np.clip`` on a scalar costs a few µs)."""
    return min(1.0, max(lo, float(x)))


def rotation_angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle of ``R1ᵀR2`` in degrees (same metric as
    :func:`edge.geometry.rotation_error_deg_matrices`, cheaper: trace form, clipped)."""
    c = (float((np.asarray(R1) * np.asarray(R2)).sum()) - 1.0) / 2.0
    return math.degrees(math.acos(_clip01(c, -1.0)))


def side_length_px(corners_px: np.ndarray) -> float:
    """Mean edge length of a 4×2 quad in pixels."""
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    d = c[[1, 2, 3, 0]] - c
    return float(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).sum() / 4.0)


def reliability_score(reprojection_error_px: float, ambiguity: float, side_px: float) -> float:
    """A reliability in [0, 1] that collection gates can threshold.

    Product of three factors, each in [0, 1]:

    * fit: ``1 / (1 + (e / 1 px)²)`` for the RMS reprojection error ``e`` (1 px → 0.5);
    * ambiguity: 1 up to ``ambiguity = 0.5``, falling quadratically to 0.5 at 1 (a
      fronto-parallel or far marker whose flip cannot be told from the image alone: the
      position is still good, the rotation is uncertain);
    * size: smoothstep from 0 at 8 px to 1 at 30 px mean side length (below ~8 px the bits
      cannot be read and corner noise dominates the pose).
    """
    if not np.isfinite(reprojection_error_px) or side_px <= 0:
        return 0.0
    fit = 1.0 / (1.0 + (reprojection_error_px / 1.0) ** 2)
    a = _clip01((ambiguity - 0.5) / 0.5)
    amb = 1.0 - 0.5 * a * a
    s = _clip01((side_px - 8.0) / (30.0 - 8.0))
    size = s * s * (3.0 - 2.0 * s)
    return _clip01(fit * amb * size)


def flip_noise_px(side_px: float) -> float:
    """Corner noise (px RMS) that a flip decision must beat for a square of mean side
    ``side_px`` (px): :data:`FLIP_NOISE_PX` down to :data:`FLIP_NOISE_SIDE_PX`, growing in
    inverse proportion to the side below it."""
    return FLIP_NOISE_PX * max(1.0, FLIP_NOISE_SIDE_PX / max(float(side_px), 1.0))


def flip_margin_factor(
    best_error_px: float, alternative_error_px: float, noise_px: float = FLIP_NOISE_PX
) -> float:
    """How safely the image tells a pose's two flip branches apart, in [0.2, 1].

    ``best_error_px`` / ``alternative_error_px``: RMS reprojection errors (px) of the chosen
    and of the other branch. Their gap is compared with the corner noise ``noise_px``
    (:func:`flip_noise_px` of the square's side): 0.2 up to a gap of 1× the noise (the
    branch was picked by noise: a flip is as likely as not) and for a chosen branch that
    fits *worse* (one held by the previous frame's rotation), smoothstep to 1 at 2× (``inf``
    alternative, one minimum: 1). Small or far squares have the smallest gaps, so this is
    what keeps their flips out of collected data (the ``[collect] min_reliability`` gate,
    0.5 by default)."""
    if not np.isfinite(alternative_error_px):
        return 1.0
    x = (alternative_error_px - best_error_px) / noise_px
    s = _clip01(x - 1.0)
    return 0.2 + 0.8 * s * s * (3.0 - 2.0 * s)


def pose_covariance(
    object_points: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    intrinsics: Intrinsics,
    noise_px: np.ndarray,
) -> np.ndarray:
    """The Gauss–Newton covariance ``(JᵀWJ)⁻¹`` (6×6, float64) of the pose
    ``T_cam←obj = (R, t)`` of ``object_points`` (N×3, metres, the object frame: the MCS
    for a rig) whose image points carry independent noise ``noise_px`` (N, px RMS per
    axis), ``W = diag(1/σ²)``, ``J`` the pinhole projection's Jacobian at the pose (lens
    distortion left out: it hardly changes an uncertainty).

    Parametrisation (the order of rows and columns): ``[ω_x, ω_y, ω_z, t_x, t_y, t_z]`` —
    ``ω`` a small rotation vector (rad) applied on the left, in the **camera frame**
    (``R ← exp([ω]×)·R``), and ``t`` the translation of ``T_cam←obj`` (m, camera frame)
    — the update :func:`refine_on_edges` uses. :func:`camera_centre_covariance` maps it
    onto the camera centre in the object frame. All entries ``inf`` where the corners do
    not determine the pose (singular normal matrix)."""
    X = np.asarray(object_points, np.float64) @ np.asarray(R, np.float64).T
    Xc = X + np.asarray(t, np.float64).reshape(1, 3)
    z = np.maximum(Xc[:, 2], 1e-9)
    fx, fy = float(intrinsics.K[0, 0]), float(intrinsics.K[1, 1])
    # d(u, v)/d(Xc) per point (2×3), then d(Xc)/dω = −[R·X]×, d(Xc)/dt = I
    dproj = np.zeros((len(Xc), 2, 3))
    dproj[:, 0, 0] = fx / z
    dproj[:, 0, 2] = -fx * Xc[:, 0] / z**2
    dproj[:, 1, 1] = fy / z
    dproj[:, 1, 2] = -fy * Xc[:, 1] / z**2
    skew = np.zeros((len(X), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -X[:, 2], X[:, 1], -X[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = X[:, 2], -X[:, 1], X[:, 0]
    J = np.concatenate([dproj @ -skew, dproj], axis=2)  # N×2×6
    w = 1.0 / np.maximum(np.asarray(noise_px, np.float64), 1e-9) ** 2
    info = np.einsum("n,nij,nik->jk", w, J, J)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    return 0.5 * (cov + cov.T)


def variance_factor(
    object_points: np.ndarray,
    points_px: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    intrinsics: Intrinsics,
    noise_px: np.ndarray,
) -> float:
    """How much more the image points miss the pose than their noise says, ≥ 1: the a
    posteriori variance factor ``Σ(r/σ)² / (2N − 6)`` of the reprojection residuals ``r``
    (px; ``object_points`` N×3 m, ``points_px`` N×2, ``noise_px`` N px per axis) under
    ``T_cam←obj = (R, t)``, floored at 1 (never shrinks a covariance). A quad whose
    corners do not fit one square (one corner on an occluder, a bent sheet) has a pose
    the noise model alone would call certain; multiplied by this, its
    :func:`pose_covariance` says it is not. 1 where there are no residual degrees of
    freedom (N ≤ 3)."""
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    dof = 2 * len(obj) - 6
    if dof <= 0:
        return 1.0
    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    proj, _ = cv2.projectPoints(obj, rvec, np.asarray(t, np.float64), intrinsics.K, intrinsics.dist)
    r = (proj.reshape(-1, 2) - np.asarray(points_px, np.float64).reshape(-1, 2)) / np.maximum(
        np.asarray(noise_px, np.float64).reshape(-1, 1), 1e-9
    )
    return max(1.0, float((r * r).sum()) / dof)


def camera_centre_covariance(cov: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 3×3 covariance (m²) of the camera centre ``C = −Rᵀt`` in the object frame
    (MCS) from the pose covariance ``cov`` of :func:`pose_covariance` (``ω`` in the camera
    frame, ``t``): to first order ``dC = −Rᵀ([t]×·ω + dt)``."""
    R = np.asarray(R, np.float64)
    tx, ty, tz = (float(v) for v in np.asarray(t, np.float64).reshape(3))
    t_skew = np.array([[0.0, -tz, ty], [tz, 0.0, -tx], [-ty, tx, 0.0]])
    G = -R.T @ np.hstack([t_skew, np.eye(3)])  # 3×6
    return np.asarray(G @ np.asarray(cov, np.float64) @ G.T)


def rotation_std_from_covariance(cov: np.ndarray) -> float:
    """The rotation σ (degrees) along the least determined axis of a
    :func:`pose_covariance`: the square root of the largest eigenvalue of its ω block."""
    if not np.all(np.isfinite(cov)):
        return math.inf
    eig = np.linalg.eigvalsh(cov[:3, :3])
    return math.degrees(math.sqrt(max(float(eig[-1]), 0.0)))


def position_std_pct(cov: np.ndarray, R: np.ndarray, t: np.ndarray) -> float:
    """The camera position's σ in % of its distance from the object frame's origin:
    ``100·√trace(Σ_C) / |C|``, ``Σ_C`` = :func:`camera_centre_covariance` — the RMS
    length of the camera-centre error vector (the figure the label benches compare with
    the real error ``|C − C_true|``; for a single dominant axis it is that axis's σ)."""
    if not np.all(np.isfinite(cov)):
        return math.inf
    C = -np.asarray(R, np.float64).T @ np.asarray(t, np.float64).reshape(3)
    cov_c = camera_centre_covariance(cov, R, t)
    return (
        100.0 * math.sqrt(max(float(np.trace(cov_c)), 0.0)) / max(float(np.linalg.norm(C)), 1e-12)
    )


def rotation_std_deg(
    object_points: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    intrinsics: Intrinsics,
    noise_px: np.ndarray,
) -> float:
    """The rotation's standard deviation (degrees) along its least determined axis, for
    the pose ``T_cam←obj = (R, t)`` of ``object_points`` (N×3, metres) whose image points
    carry independent noise ``noise_px`` (N, px RMS per axis): from the Gauss–Newton
    covariance :func:`pose_covariance` (a rotation ``ω`` applied in the camera frame, rad,
    and ``t``).

    Why: a square seen nearly head-on from far has a tilt the image hardly constrains (the
    corners move by ``≈ f·a²/Z² · δθ`` px, ``a`` its half side: 0.7 px per radian for a
    100 mm square at 2 m at f = 804 px), and when the two IPPE branches merge the flip
    margin cannot see it; a label needs its rotation known, so every rig pose carries this
    figure (``RigPose.rotation_std_deg``) and the collection's ``max_rotation_std_deg``
    gate refuses a pose above it."""
    return rotation_std_from_covariance(pose_covariance(object_points, R, t, intrinsics, noise_px))


def error_ratio(best: float, second: float) -> float:
    """``err(best)/err(second)`` with both floored at :data:`ERROR_FLOOR_PX`, in (0, 1]."""
    b = max(best, ERROR_FLOOR_PX)
    s = max(second, ERROR_FLOOR_PX)
    return _clip01(b / s, 1e-6) if s > 0 else 1.0


def square_fit_rms(corners_px: np.ndarray, intrinsics: Intrinsics) -> float:
    """How far 4 corners (px) are from the perspective image of a square: the RMS error
    (px) of the better ``SOLVEPNP_IPPE_SQUARE`` solution (unrefined; independent of the
    square's size). ``inf`` for a degenerate quad."""
    img = check_points(corners_px, 4, "square_fit_rms corners")
    n, _r, _t, errs = cv2.solvePnPGeneric(
        square_corners(1.0), img, intrinsics.K, intrinsics.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if n == 0 or errs is None or not np.all(np.isfinite(np.asarray(errs))):
        return float("inf")
    return float(np.min(errs)) * math.sqrt(2.0)  # per-coordinate → per-point RMS


def solve_square(
    corners_px: np.ndarray,
    size_m: float,
    intrinsics: Intrinsics,
    previous_R: np.ndarray | None = None,
) -> SquarePose:
    """``T_cam←element`` of a square of side ``size_m`` (metres) from its 4 corners (px).

    Both solutions of ``SOLVEPNP_IPPE_SQUARE`` are refined with Levenberg–Marquardt
    (``solvePnPRefineLM``). The one with the smaller reprojection error wins unless the
    pair is ambiguous (error ratio above :data:`AMBIGUITY_THRESHOLD`) and ``previous_R``
    (``R_cam←element`` of the last frame) is given: then the solution whose rotation is
    closer to ``previous_R`` is kept.
    """
    img = check_points(corners_px, 4, "solve_square corners")
    if not size_m > 0:
        raise InputError(f"solve_square: marker size must be positive metres, got {size_m}")
    obj = square_corners(size_m)
    n, rvecs, tvecs, _errs = cv2.solvePnPGeneric(
        obj, img, intrinsics.K, intrinsics.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if n == 0 or not np.all(np.isfinite(np.asarray(rvecs[0]))):
        # OpenCV's IPPE_SQUARE returns NaN for an exactly fronto-parallel square on the
        # optical axis; the general planar IPPE handles that case.
        n, rvecs, tvecs, _errs = cv2.solvePnPGeneric(
            obj, img, intrinsics.K, intrinsics.dist, flags=cv2.SOLVEPNP_IPPE
        )
    if n == 0:
        raise InputError("solve_square: IPPE found no pose for these corners (degenerate quad)")
    raw = []
    errs = np.asarray(_errs, dtype=np.float64).ravel() * np.sqrt(
        2.0
    )  # per-coordinate → per-point RMS
    for j, (rvec, tvec) in enumerate(zip(rvecs[:n], tvecs[:n])):
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            continue  # IPPE gives NaN for the second solution of an exactly frontal view
        R0, _ = cv2.Rodrigues(rvec)
        e0 = float(errs[j]) if j < len(errs) and np.isfinite(errs[j]) else None
        if e0 is None:
            e0 = reprojection_rms(obj, img, R0, tvec, intrinsics)
        raw.append((e0, R0, tvec.reshape(3)))
    raw.sort(key=lambda s: s[0])
    sols = []
    for k, (err0, R0, t0) in enumerate(raw):
        # LM on the best solution always; on the second only when it may compete (its
        # unrefined error within reach of the best's), else keep it as IPPE gave it
        if k > 0 and error_ratio(raw[0][0], err0) < 0.5 * AMBIGUITY_THRESHOLD:
            sols.append((err0, R0, t0))
            continue
        R, t, err = _refine_lm(obj, img, intrinsics, R0, t0)
        if t[2] <= 0:  # behind the camera: LM wandered off, keep the unrefined one
            R, t, err = R0, t0, reprojection_rms(obj, img, R0, t0, intrinsics)
        sols.append((err, R, t))
    if not sols:
        raise InputError("solve_square: IPPE found no finite pose for these corners")
    sols.sort(key=lambda s: s[0])
    best = sols[0]
    second = sols[1] if len(sols) > 1 else None
    if second is not None and rotation_angle_deg(best[1], second[1]) < 0.5:
        second = None  # both refined to one minimum
    ambiguity = error_ratio(best[0], second[0]) if second is not None else MERGED_AMBIGUITY
    flipped = False
    if second is not None and previous_R is not None and ambiguity > AMBIGUITY_THRESHOLD:
        d_best = rotation_angle_deg(best[1], previous_R)
        d_second = rotation_angle_deg(second[1], previous_R)
        if d_second < d_best:
            best, second = second, best
            flipped = True
    side = side_length_px(img)
    return SquarePose(
        R=best[1],
        t=best[2],
        reprojection_error=best[0],
        ambiguity=ambiguity,
        reliability=reliability_score(best[0], ambiguity, side),
        alternative=(second[1], second[2]) if second is not None else None,
        alternative_error=second[0] if second is not None else float("inf"),
        side_px=side,
        flipped_by_history=flipped,
    )


def _is_planar(points: np.ndarray, tol: float = 1e-6) -> bool:
    c = points - points.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[-1] <= tol * max(s[0], 1e-12))


def solve_rig_candidates(
    points_mcs: np.ndarray, points_px: np.ndarray, intrinsics: Intrinsics
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Every pose hypothesis of a rig from scratch, refined, best first: the two IPPE
    solutions for a planar point set, one SQPnP solution otherwise. ``(R, t, rms px)``."""
    obj = np.asarray(points_mcs, dtype=np.float64).reshape(-1, 3)
    img = check_points(points_px, obj.shape[0], "solve_rig image points")
    if obj.shape[0] < 4:
        raise InputError(f"solve_rig: need at least 4 points, got {obj.shape[0]}")
    flags = cv2.SOLVEPNP_IPPE if _is_planar(obj) else cv2.SOLVEPNP_SQPNP
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, intrinsics.K, intrinsics.dist, flags=flags)
    out = []
    for rvec, tvec in zip(rvecs[:n], tvecs[:n]):
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            continue
        R0, _ = cv2.Rodrigues(rvec)
        out.append(_refine_lm(obj, img, intrinsics, R0, tvec))
    if not out:
        raise InputError("solve_rig: no finite pose for these points (degenerate layout)")
    out.sort(key=lambda s: s[2])
    return out


def solve_rig(
    points_mcs: np.ndarray,
    points_px: np.ndarray,
    intrinsics: Intrinsics,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Joint ``T_cam←MCS`` from all visible elements' corners at once.

    ``points_mcs``: N×3 corners in the MCS (metres), ``points_px``: the matching N×2
    pixels. With ``initial = (R, t)`` (for example one element's pose mapped into the MCS,
    or the previous frame's rig pose) Levenberg–Marquardt refines from there, which keeps
    the caller's choice of flip. Without it, planar rigs start from ``SOLVEPNP_IPPE`` (the
    lower-error of its two solutions) and others from ``SOLVEPNP_SQPNP``. Returns
    ``(R, t, rms px)``.
    """
    obj = np.asarray(points_mcs, dtype=np.float64).reshape(-1, 3)
    img = check_points(points_px, obj.shape[0], "solve_rig image points")
    if obj.shape[0] < 4:
        raise InputError(f"solve_rig: need at least 4 points, got {obj.shape[0]}")
    if initial is None:
        R, t, err = solve_rig_candidates(obj, img, intrinsics)[0]
        return R, t, err
    return _refine_lm(obj, img, intrinsics, initial[0], initial[1])


# The weighted joint solve's robust loss: residuals beyond this many of their own σ count
# linearly (Huber), so one element whose corners are off by far more than their noise
# cannot pull the pose before it is found and dropped.
ROBUST_SIGMAS = 2.0


def solve_rig_weighted(
    points_mcs: np.ndarray,
    points_px: np.ndarray,
    noise_px: np.ndarray,
    intrinsics: Intrinsics,
    initial: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, float]:
    """Joint ``T_cam←MCS`` over every element's corners, each image point weighted by its
    own noise: least squares (``scipy.optimize.least_squares``, trust region, Huber loss
    at :data:`ROBUST_SIGMAS`) of the reprojection residuals divided by ``noise_px`` (N, px
    RMS per axis, e.g. :func:`flip_noise_px` of each element's side), from ``initial`` =
    ``(R, t)``. The Jacobian is ``cv2.projectPoints``' (distortion included).

    ``points_mcs`` N×3 (metres), ``points_px`` N×2. Returns ``(R, t, rms px)``, the RMS
    unweighted over every point, as :func:`solve_rig` does. Why: an unweighted sum gives
    a 23 px inner square's 4 corners the weight of the well-seen outer square's (issue 16
    traced a 252 mm / 10.5° label to that); weighted, a small, far or partly occluded
    element pulls the pose no more than its corners deserve."""
    from scipy.optimize import least_squares

    obj = np.asarray(points_mcs, dtype=np.float64).reshape(-1, 3)
    img = check_points(points_px, obj.shape[0], "solve_rig_weighted image points")
    w = 1.0 / np.repeat(np.maximum(np.asarray(noise_px, np.float64).reshape(-1), 1e-6), 2)
    if obj.shape[0] < 4 or w.shape[0] != 2 * obj.shape[0]:
        raise InputError("solve_rig_weighted: need ≥ 4 points and one noise figure per point")
    K, dist = intrinsics.K, intrinsics.dist

    def fun(x: np.ndarray) -> np.ndarray:
        proj, _ = cv2.projectPoints(obj, x[:3], x[3:], K, dist)
        return np.asarray((proj.reshape(-1) - img.reshape(-1)) * w)

    def jac(x: np.ndarray) -> np.ndarray:
        _, J = cv2.projectPoints(obj, x[:3], x[3:], K, dist)
        return np.asarray(J[:, :6]) * w[:, None]

    rvec0, _ = cv2.Rodrigues(np.asarray(initial[0], dtype=np.float64))
    x0 = np.concatenate([rvec0.reshape(3), np.asarray(initial[1], np.float64).reshape(3)])
    res = least_squares(
        fun, x0, jac=jac, method="trf", loss="huber", f_scale=ROBUST_SIGMAS,
        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=50,
    )  # fmt: skip
    rvec, tvec = res.x[:3], res.x[3:]
    R = np.asarray(cv2.Rodrigues(rvec)[0], dtype=np.float64)
    return R, np.asarray(tvec, np.float64).copy(), _rms(obj, img, rvec, tvec, intrinsics)


# Edge polish: at most this many Gauss–Newton steps; crossings farther than this many
# robust sigmas (and 0.5 px) from their model line are dropped after the first solve.
EDGE_POLISH_ITERATIONS = 6
EDGE_OUTLIER_SIGMAS = 4.0
# A Gauss–Newton step smaller than this (rad, m: 0.2 µrad, 0.2 µm) ends the iterations.
EDGE_STEP_TOL = 2e-7
# Noise (px) of one edge crossing, at least (the robust spread of the residuals once
# known), and the prior spread (px) of the common erosion δ solved with the pose.
EDGE_NOISE_PX = 0.03
EROSION_PRIOR_PX = 0.5
# δ is solved only where the edges alone give it to this spread (px, 1 σ).
EROSION_MAX_SPREAD_PX = 0.1
_E66 = np.zeros((7, 7))
_E66[6, 6] = 1.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (length 3), broadcasting; ~10× cheaper than
    ``np.cross`` on the small arrays here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


_AXES = np.eye(3)


@np.errstate(divide="ignore", invalid="ignore")
def _edge_residuals(
    R: np.ndarray,
    t: np.ndarray,
    delta: float,
    points: np.ndarray,
    normals: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    line_of: np.ndarray,
    Kinv_T: np.ndarray,
    with_jacobian: bool,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Signed distances (px) of the crossings ``points + δ·normals`` (ideal pixels) to the
    images of their model lines ``A[line_of] → B[line_of]`` (U distinct lines, MCS, m)
    under ``T_cam←MCS = (R, t)``, and optionally their Jacobian (N×7) for the update
    ``R ← exp([ω]×)·R, t ← t + dt`` and ``δ`` (columns ω, dt, δ). The lines are projected
    once each: most crossings share one (an edge holds dozens). A line whose image
    degenerates (it passes through the camera centre) gives non-finite values, without
    a warning: the caller treats them as a singular system."""
    RA, RB = A @ R.T, B @ R.T
    Ac, Bc = RA + t, RB + t
    lin = _cross(Ac, Bc) @ Kinv_T.T  # U image lines (a, b, c): a·u + b·v + c = 0
    li = lin[line_of]
    s = np.sqrt(li[:, 0] ** 2 + li[:, 1] ** 2)
    p = points + delta * normals
    num = li[:, 0] * p[:, 0] + li[:, 1] * p[:, 1] + li[:, 2]
    r = num / s
    if not with_jacobian:
        return r, None
    # d(A_c × B_c) for the 6 pose directions (6 × U × 3): rotation ω_k moves X_c by
    # e_k × (R X), translation by e_k
    e = _AXES[:, None, :]
    dm = np.concatenate(
        [
            _cross(_cross(e, RA[None]), Bc[None]) + _cross(Ac[None], _cross(e, RB[None])),
            _cross(e, (Bc - Ac)[None]),
        ]
    )
    # per line: dl/s and (l₀·dl₀ + l₁·dl₁)/s² (6 × U), so that per crossing
    # dr = (dl·p̃)/s − r·(l₀·dl₀ + l₁·dl₁)/s²
    dl = dm @ Kinv_T.T
    s_u = np.sqrt(lin[:, 0] ** 2 + lin[:, 1] ** 2)
    dl_s = dl / s_u[None, :, None]
    g = (lin[None, :, 0] * dl[..., 0] + lin[None, :, 1] * dl[..., 1]) / (s_u * s_u)[None]
    d = dl_s[:, line_of]  # 6 × N × 3
    J = np.empty((len(r), 7))
    J[:, :6] = (d[..., 0] * p[:, 0] + d[..., 1] * p[:, 1] + d[..., 2] - r * g[:, line_of]).T
    J[:, 6] = (li[:, 0] * normals[:, 0] + li[:, 1] * normals[:, 1]) / s
    return r, J


def refine_on_edges(
    R: np.ndarray,
    t: np.ndarray,
    points_px: np.ndarray,
    normals: np.ndarray,
    lines_mcs: np.ndarray,
    intrinsics: Intrinsics,
    erosion_max_px: float = 0.0,
    line_of: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float, float] | None:
    """``T_cam←MCS`` refined on edge crossings rather than corners: least squares over
    the distances (px) of every crossing ``points_px[i]`` (N×2, observed pixels) to the
    image of the straight model line it lies on — ``lines_mcs[line_of[i]]`` (U×2×3: two
    points of each line in the MCS, metres; without ``line_of`` one line per crossing) —
    by Gauss–Newton from ``(R, t)``.

    Each crossing is one measurement of one edge (the ``lines`` refinement's outer edges,
    a marker's interior cell boundaries: :mod:`edge.markers.cells`), so an unweighted sum
    weighs every element by how much edge it shows. With ``erosion_max_px`` > 0 a common
    shift ``δ`` of every edge along ``normals`` (unit, image, from the dark side to the
    light one: over-exposure erodes every dark area by about the same amount) is solved
    too, clipped to ±``erosion_max_px``; it is observable from edges of both polarities
    (interior boundaries) or of two element sizes, and a Gaussian prior of
    :data:`EROSION_PRIOR_PX` keeps it near 0 where it is not (it would trade against the
    distance). Distortion: the crossings are
    undistorted first (model lines stay straight). Crossings more than
    :data:`EDGE_OUTLIER_SIGMAS` robust sigmas (and 0.5 px) off after the first solve are
    dropped. ``weights`` (N, relative inverse variances, the largest 1) weigh each
    crossing by its element's noise (a small element's edges are noisier: its corner σ,
    :func:`flip_noise_px`, relative to the best element's); without them every crossing
    counts the same. Returns ``(R, t, δ px, rms px)`` — the RMS distance over every
    crossing, the dropped ones included, unweighted — or ``None`` (too few crossings, a
    singular system, behind the camera)."""
    pts = check_points(points_px, None, "refine_on_edges points")
    L = np.asarray(lines_mcs, dtype=np.float64).reshape(-1, 2, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    idx = np.arange(len(L)) if line_of is None else np.asarray(line_of, dtype=np.int64)
    if len(pts) < 12 or idx.shape != (len(pts),) or nrm.shape[0] != len(pts):
        return None
    if idx.min() < 0 or idx.max() >= len(L):
        raise InputError("refine_on_edges: a crossing names a line that is not given")
    if np.any(intrinsics.dist != 0):
        pts = cv2.undistortPoints(
            pts.reshape(-1, 1, 2), intrinsics.K, intrinsics.dist, P=intrinsics.K
        ).reshape(-1, 2)
    Kinv_T = np.linalg.inv(intrinsics.K).T
    R0 = np.asarray(R, dtype=np.float64)
    t0 = np.asarray(t, dtype=np.float64).reshape(3)
    lines = (L[:, 0], L[:, 1], idx)
    sw = np.ones(len(pts)) if weights is None else np.sqrt(np.asarray(weights, np.float64))
    if sw.shape != (len(pts),) or not np.all(np.isfinite(sw)) or sw.max() <= 0:
        raise InputError("refine_on_edges: weights must be N finite values, one positive")
    sw = sw / sw.max()
    free = 7 if erosion_max_px > 0 else 6
    first = _edges_gauss_newton(
        R0, t0, free, pts, nrm, lines, Kinv_T, EDGE_NOISE_PX, erosion_max_px, sw
    )
    if first is None:
        return None
    R1, t1, delta, H = first
    r, _ = _edge_residuals(R1, t1, delta, pts, nrm, *lines, Kinv_T, False)
    r = r * sw
    noise = max(1.4826 * float(np.median(np.abs(r))), EDGE_NOISE_PX)
    if H.shape[0] == 7:
        # the edges must pin δ on their own (its spread without the prior): else hold δ
        # at 0 rather than let the noise pick it (it would trade against the distance)
        prior = (EDGE_NOISE_PX / EROSION_PRIOR_PX) ** 2
        try:
            spread = noise * float(np.sqrt(np.linalg.inv(H - prior * _E66)[6, 6]))
        except np.linalg.LinAlgError:
            spread = np.inf
        if not spread <= EROSION_MAX_SPREAD_PX:
            free, R1, t1 = 6, R0, t0
    keep = np.abs(r) <= max(0.5, EDGE_OUTLIER_SIGMAS * noise)
    if keep.sum() < 12:
        keep[:] = True
    if keep.all() and free == H.shape[0]:
        R, t = R1, t1  # nothing dropped, δ kept: the first solve is the answer
    else:
        kept = (lines[0], lines[1], lines[2][keep])
        second = _edges_gauss_newton(
            R1, t1, free, pts[keep], nrm[keep], kept, Kinv_T, noise, erosion_max_px, sw[keep]
        )
        if second is None:
            return None
        R, t, delta, _H = second
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))) or t[2] <= 0:
        return None
    # the RMS over every crossing, the dropped ones too: a misfit is not hidden
    r, _ = _edge_residuals(R, t, delta, pts, nrm, *lines, Kinv_T, False)
    rms = float(np.sqrt(np.mean(r * r)))
    return (R, t, delta, rms) if np.isfinite(rms) else None


def _edges_gauss_newton(
    R: np.ndarray,
    t: np.ndarray,
    free: int,
    pts: np.ndarray,
    nrm: np.ndarray,
    lines: tuple[np.ndarray, np.ndarray, np.ndarray],
    Kinv_T: np.ndarray,
    noise: float,
    erosion_max_px: float,
    sw: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray] | None:
    """Gauss–Newton of :func:`refine_on_edges` from ``(R, t)`` with δ = 0: the pose (6
    unknowns) or the pose and δ (``free`` = 7; δ held at ±``erosion_max_px`` once it
    reaches it), δ with its prior for crossings of noise ``noise`` px, each crossing's
    residual scaled by ``sw`` (√ of its relative weight); ``lines`` = the
    distinct model lines' two points and each crossing's line. Stops when a step moves
    the pose by under :data:`EDGE_STEP_TOL` (rad and m). Returns ``(R, t, δ, normal
    matrix)`` or ``None`` if singular."""
    prior = (noise / EROSION_PRIOR_PX) ** 2
    delta = 0.0
    H = np.zeros((free, free))
    for _ in range(EDGE_POLISH_ITERATIONS):
        r, J = _edge_residuals(R, t, delta, pts, nrm, *lines, Kinv_T, True)
        assert J is not None  # asked for
        r, J = r * sw, J * sw[:, None]  # each crossing in units of its element's noise
        if not (np.isfinite(r).all() and np.isfinite(J).all()):
            return None  # a model line seen edge-on through the camera centre
        Jf = J[:, :free]
        H = Jf.T @ Jf
        g = Jf.T @ r
        if free == 7:
            H[6, 6] += prior
            g[6] += prior * delta
        try:
            dx = np.linalg.solve(H, -g)
        except np.linalg.LinAlgError:
            return None
        R = geometry.rodrigues(dx[:3]) @ R
        t = t + dx[3:6]
        if free == 7:
            delta += float(dx[6])
            if abs(delta) > erosion_max_px:
                delta = float(np.clip(delta, -erosion_max_px, erosion_max_px))
                free = 6
        if float(np.max(np.abs(dx[:6]))) < EDGE_STEP_TOL:
            break
    return R, t, delta, H
