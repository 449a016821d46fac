"""Tracker-neutral pose estimation of square markers and marker rigs.

Every tracker (``aruco``, ``apriltag``, ``artoolkit``) hands its corners to this module, so
the three share one way to solve a square, resolve the planar two-fold ambiguity ("flip"),
solve a whole rig jointly, refine corners and score reliability.

Conventions (see :mod:`edge.types`):

* corners are in pixels, shape 4×2, ordered TL, TR, BR, BL in the marker's upright
  reading; the object points are :func:`edge.rig.square_corners` (x right, y up, z out of
  the face), exactly what ``SOLVEPNP_IPPE_SQUARE`` expects;
* poses are ``T_cam←element`` (``X_cam = R @ X_element + t``), metres and radians;
* reprojection errors are RMS over the points, in pixels.
"""

from __future__ import annotations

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
# Ambiguity reported when both IPPE solutions refine to the same pose (one minimum).
MERGED_AMBIGUITY = 0.01

REFINE_METHODS = ("none", "subpix", "lines")
DEFAULT_REFINE = "lines"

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


def _check_points(points_px: np.ndarray, n: int | None, what: str) -> np.ndarray:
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
    proj, _ = cv2.projectPoints(
        np.asarray(points_3d, dtype=np.float64),
        rvec,
        np.asarray(t, dtype=np.float64),
        intr.K,
        intr.dist,
    )
    d = proj.reshape(-1, 2) - np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _refine_lm(obj: np.ndarray, img: np.ndarray, intr: Intrinsics, R: np.ndarray, t: np.ndarray):
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    tvec = np.asarray(t, dtype=np.float64).reshape(3, 1).copy()
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.K, intr.dist, rvec, tvec, _LM_CRITERIA)
    R2, _ = cv2.Rodrigues(rvec)
    return R2, tvec.reshape(3)


def rotation_angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle of ``R1ᵀR2`` in degrees (same metric as
    :func:`edge.geometry.rotation_error_deg_matrices`, cheaper: trace form, clipped)."""
    c = (float(np.sum(np.asarray(R1) * np.asarray(R2))) - 1.0) / 2.0
    return float(np.degrees(np.arccos(min(1.0, max(-1.0, c)))))


def side_length_px(corners_px: np.ndarray) -> float:
    """Mean edge length of a 4×2 quad in pixels."""
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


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
    a = float(np.clip((ambiguity - 0.5) / 0.5, 0.0, 1.0))
    amb = 1.0 - 0.5 * a * a
    s = float(np.clip((side_px - 8.0) / (30.0 - 8.0), 0.0, 1.0))
    size = s * s * (3.0 - 2.0 * s)
    return float(np.clip(fit * amb * size, 0.0, 1.0))


def error_ratio(best: float, second: float) -> float:
    """``err(best)/err(second)`` with both floored at :data:`ERROR_FLOOR_PX`, in (0, 1]."""
    b = max(best, ERROR_FLOOR_PX)
    s = max(second, ERROR_FLOOR_PX)
    return float(np.clip(b / s, 1e-6, 1.0)) if s > 0 else 1.0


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
    img = _check_points(corners_px, 4, "solve_square corners")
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
        R, t = _refine_lm(obj, img, intrinsics, R0, t0)
        if t[2] <= 0:  # behind the camera: LM wandered off, keep the unrefined one
            R, t = R0, t0
        sols.append((reprojection_rms(obj, img, R, t, intrinsics), R, t))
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
    img = _check_points(points_px, obj.shape[0], "solve_rig image points")
    if obj.shape[0] < 4:
        raise InputError(f"solve_rig: need at least 4 points, got {obj.shape[0]}")
    flags = cv2.SOLVEPNP_IPPE if _is_planar(obj) else cv2.SOLVEPNP_SQPNP
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, intrinsics.K, intrinsics.dist, flags=flags)
    out = []
    for rvec, tvec in zip(rvecs[:n], tvecs[:n]):
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            continue
        R0, _ = cv2.Rodrigues(rvec)
        R, t = _refine_lm(obj, img, intrinsics, R0, tvec)
        out.append((R, t, reprojection_rms(obj, img, R, t, intrinsics)))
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
    img = _check_points(points_px, obj.shape[0], "solve_rig image points")
    if obj.shape[0] < 4:
        raise InputError(f"solve_rig: need at least 4 points, got {obj.shape[0]}")
    if initial is None:
        R, t, err = solve_rig_candidates(obj, img, intrinsics)[0]
        return R, t, err
    R, t = _refine_lm(obj, img, intrinsics, initial[0], initial[1])
    return R, t, reprojection_rms(obj, img, R, t, intrinsics)


# --- sub-pixel corner refinement ------------------------------------------------------


def _refine_subpix(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    side = side_length_px(corners)
    win = int(np.clip(round(side / 10.0), 2, 7))
    pts = corners.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    cv2.cornerSubPix(gray, pts, (win, win), (-1, -1), crit)
    return pts.reshape(-1, 2).astype(np.float64)


def _fit_line(pts: np.ndarray) -> np.ndarray | None:
    """Total-least-squares line ``(nx, ny, c)`` with ``nx·x + ny·y = c`` through ``pts``
    (k×2), refitted once without points farther than max(0.5 px, ~3σ)."""
    for _ in range(2):
        if len(pts) < 3:
            return None
        m = pts.mean(axis=0)
        q = pts - m
        sxx = float(q[:, 0] @ q[:, 0])
        syy = float(q[:, 1] @ q[:, 1])
        sxy = float(q[:, 0] @ q[:, 1])
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of largest spread
        n = np.array([-np.sin(theta), np.cos(theta)])
        r = np.abs(q @ n)
        keep = r <= max(0.5, 3.75 * float(r.mean()))  # mean|r| ≈ 0.8σ: 3σ
        if keep.all():
            break
        pts = pts[keep]
    return np.array([n[0], n[1], float(n @ m)])


def _refine_lines(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Fit a straight line to each of the quad's 4 edges from sub-pixel edge points found
    along the edge normals (maximum of the rising intensity gradient, parabola-interpolated,
    all edges sampled in one ``cv2.remap``), then intersect adjacent lines. Robust to blur,
    where corner detectors round corners off. Assumes a dark square on a lighter surround
    (every marker family here)."""
    c = corners.astype(np.float64).reshape(4, 2)
    side = side_length_px(c)
    n_samples = int(min(max(side / 2.0, 6.0), 40.0))
    reach = min(max(side / 14.0, 1.5), 6.0)
    m_steps = round(2 * reach / 0.5) + 1
    steps = np.linspace(-reach, reach, m_steps)
    step = steps[1] - steps[0]
    pad = reach + 3.0
    x0 = int(max(0, np.floor(c[:, 0].min() - pad)))
    y0 = int(max(0, np.floor(c[:, 1].min() - pad)))
    x1 = int(min(gray.shape[1], np.ceil(c[:, 0].max() + pad) + 1))
    y1 = int(min(gray.shape[0], np.ceil(c[:, 1].max() + pad) + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return c
    # work on the quad's neighbourhood only (float copy of a small ROI, not the frame)
    img = gray[y0:y1, x0:x1].astype(np.float32)
    a = c
    b = np.roll(c, -1, axis=0)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    if length.min() < 4:
        return c
    d = d / length[:, None]
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    inward = np.sum(nrm * (c.mean(axis=0) - a), axis=1) > 0
    nrm[inward] *= -1.0  # normals point outwards
    s_par = np.linspace(0.15, 0.85, n_samples)
    base = a[:, None, :] + s_par[None, :, None] * (b - a)[:, None, :]  # 4 × n × 2
    pts = base[:, :, None, :] + steps[None, None, :, None] * nrm[:, None, None, :]
    mx = (pts[..., 0] - x0).reshape(4 * n_samples, m_steps).astype(np.float32)
    my = (pts[..., 1] - y0).reshape(4 * n_samples, m_steps).astype(np.float32)
    prof = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # going outwards the grey rises at the outer edge; an inner edge (dark border → light
    # cell) falls, so only rising steps count
    grad = np.maximum(np.diff(prof, axis=1), 0.0)  # 4n × (m-1)
    k = np.argmax(grad, axis=1)
    rows = np.arange(grad.shape[0])
    last = grad.shape[1] - 1
    g0 = grad[rows, np.maximum(k - 1, 0)]
    g1 = grad[rows, k]
    g2 = grad[rows, np.minimum(k + 1, last)]
    den = g0 - 2 * g1 + g2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(np.abs(den) > 1e-6, 0.5 * (g0 - g2) / den, 0.0)
    off = np.clip(off, -0.5, 0.5)
    pos = (steps[0] + (k + 0.5 + off) * step).reshape(4, n_samples)
    g1 = g1.reshape(4, n_samples)
    strong = g1 > 0.25 * g1.max(axis=1, keepdims=True)
    edge_pts = base + pos[:, :, None] * nrm[:, None, :]
    lines = []
    for i in range(4):
        line = _fit_line(edge_pts[i][strong[i]])
        if line is None:
            return c
        lines.append(np.array([line[0], line[1], -line[2]]))
    out = np.empty((4, 2))
    for i in range(4):
        (a1, b1, c1), (a2, b2, c2) = lines[(i - 1) % 4], lines[i]
        det = a1 * b2 - a2 * b1  # intersection of a·x + b·y + c = 0 lines
        if abs(det) < 1e-9:
            return c
        out[i] = ((b1 * c2 - b2 * c1) / det, (a2 * c1 - a1 * c2) / det)
    if np.max(np.linalg.norm(out - c, axis=1)) > max(3.0, 0.2 * side):
        return c
    return out


def refine_corners(
    gray: np.ndarray, corners: np.ndarray, method: str = DEFAULT_REFINE
) -> np.ndarray:
    """Sub-pixel refinement of a quad's 4 corners (4×2 px, TL, TR, BR, BL), same order out.

    ``method``: ``"none"`` (as given), ``"subpix"`` (``cv2.cornerSubPix`` with a window of
    ~1/10 of the side) or ``"lines"`` (edge-line fit, see :func:`_refine_lines`). The
    default ``"lines"`` was chosen by measured accuracy on warped, blurred, noisy markers
    (figures in ``docs/trackers.md``). A refinement that fails (too small, lines parallel,
    moved corners too far) returns the input corners.
    """
    if method not in REFINE_METHODS:
        raise InputError(
            f"unknown corner refinement {method!r}; valid: {', '.join(REFINE_METHODS)}"
        )
    c = _check_points(corners, 4, "refine_corners corners")
    if gray.ndim != 2:
        raise InputError(f"refine_corners: needs a grey image, got shape {gray.shape}")
    if method == "none":
        return c.copy()
    if method == "subpix":
        return _refine_subpix(gray, c)
    return _refine_lines(gray, c)
