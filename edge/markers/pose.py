"""Tracker-neutral pose estimation of square markers and marker rigs.

Every tracker (``aruco``, ``apriltag``, ``artoolkit``) hands its corners to this module, so
the three share one way to solve a square, resolve the planar two-fold ambiguity ("flip"),
solve a whole rig jointly, refine corners and score reliability.

Conventions (see :mod:`edge.types`):

* corners are in pixels, shape 4×2, ordered TL, TR, BR, BL in the marker's upright
  reading; the object points are :func:`edge.markers.rig.square_corners` (x right, y up, z out of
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
from edge.markers.rig import square_corners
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
# Ambiguity reported when both IPPE solutions refine to the same pose (one minimum).
MERGED_AMBIGUITY = 0.01

# Profile passes of the line refinement (the first centres the profiles on the edges).
LINE_PASSES = 2
# Sampling step (px) of the edge profiles.
PROFILE_STEP_PX = 0.25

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
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    tvec = np.asarray(t, dtype=np.float64).reshape(3, 1).copy()
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.K, intr.dist, rvec, tvec, _LM_CRITERIA)
    R2, _ = cv2.Rodrigues(rvec)
    return R2, tvec.reshape(3), _rms(obj, img, rvec, tvec, intr)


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


def flip_margin_factor(best_error_px: float, alternative_error_px: float) -> float:
    """How safely the image tells a square's two IPPE branches apart, in [0.2, 1].

    ``best_error_px`` / ``alternative_error_px``: RMS reprojection errors (px) of the chosen
    and of the other branch. Their gap is compared with the corner noise
    :data:`FLIP_NOISE_PX`: 0.2 up to a gap of 1× the noise (the branch was picked by noise:
    a flip is as likely as not), smoothstep to 1 at 2× (``inf`` alternative, one minimum:
    1). Small or far squares have the smallest gaps, so this is what keeps their flips out
    of collected data (the ``[collect] min_reliability`` gate, 0.5 by default)."""
    if not np.isfinite(alternative_error_px):
        return 1.0
    x = (alternative_error_px - best_error_px) / FLIP_NOISE_PX
    s = _clip01(x - 1.0)
    return 0.2 + 0.8 * s * s * (3.0 - 2.0 * s)


def error_ratio(best: float, second: float) -> float:
    """``err(best)/err(second)`` with both floored at :data:`ERROR_FLOOR_PX`, in (0, 1]."""
    b = max(best, ERROR_FLOOR_PX)
    s = max(second, ERROR_FLOOR_PX)
    return _clip01(b / s, 1e-6) if s > 0 else 1.0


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
    img = _check_points(points_px, obj.shape[0], "solve_rig image points")
    if obj.shape[0] < 4:
        raise InputError(f"solve_rig: need at least 4 points, got {obj.shape[0]}")
    if initial is None:
        R, t, err = solve_rig_candidates(obj, img, intrinsics)[0]
        return R, t, err
    return _refine_lm(obj, img, intrinsics, initial[0], initial[1])


def _outward_normals(c: np.ndarray) -> np.ndarray:
    """Unit normals (4×2) of the edges ``c[i] → c[i+1]`` of a 4×2 quad, pointing away from
    its centre (either corner order)."""
    e = c[[1, 2, 3, 0]] - c
    inv = 1.0 / np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1])
    n = np.empty((4, 2))
    n[:, 0], n[:, 1] = e[:, 1] * inv, -e[:, 0] * inv
    centre = c.sum(axis=0) / 4.0
    n[n[:, 0] * (centre[0] - c[:, 0]) + n[:, 1] * (centre[1] - c[:, 1]) > 0] *= -1.0
    return n


def offset_quad(corners_px: np.ndarray, delta_px: float) -> np.ndarray:
    """The quad (4×2 px, any consistent order) with every edge line moved ``delta_px``
    pixels outwards (negative: inwards), corners re-intersected: the inverse of a uniform
    erosion of a dark square, such as over-exposure of its light surround causes."""
    c = _check_points(corners_px, 4, "offset_quad corners")
    n = _outward_normals(c)
    lines = np.empty((4, 3))
    lines[:, :2] = n
    lines[:, 2] = n[:, 0] * c[:, 0] + n[:, 1] * c[:, 1] + delta_px
    out = _intersect(lines)
    if out is None:
        raise InputError("offset_quad: degenerate quad (parallel adjacent edges)")
    return out


# --- sub-pixel corner refinement ------------------------------------------------------


def _refine_subpix(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    side = side_length_px(corners)
    win = int(np.clip(round(side / 10.0), 2, 7))
    pts = corners.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    cv2.cornerSubPix(gray, pts, (win, win), (-1, -1), crit)
    return pts.reshape(-1, 2).astype(np.float64)


def _fit_lines(pts: np.ndarray, good: np.ndarray) -> np.ndarray | None:
    """Total-least-squares lines ``(nx, ny, c)`` (4×3, ``nx·x + ny·y = c``) through the
    points ``pts[i][good[i]]`` of each of the 4 edges (``pts`` 4×n×2 px, ``good`` 4×n), each
    refitted once without its points farther than max(0.5 px, ~3σ); all 4 edges at once.
    ``None`` if an edge has fewer than 3 points."""
    w = good.astype(np.float64)
    lines = np.empty((4, 3))
    for it in range(2):
        cnt = w.sum(axis=1)
        if np.any(cnt < 3):
            return None
        m = (w[:, :, None] * pts).sum(axis=1) / cnt[:, None]  # 4×2
        q = pts - m[:, None, :]
        qx, qy = q[..., 0], q[..., 1]
        sxx = np.sum(w * qx * qx, axis=1)
        syy = np.sum(w * qy * qy, axis=1)
        sxy = np.sum(w * qx * qy, axis=1)
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of largest spread
        nx, ny = -np.sin(theta), np.cos(theta)
        lines[:, 0], lines[:, 1] = nx, ny
        lines[:, 2] = nx * m[:, 0] + ny * m[:, 1]
        if it == 1:
            break
        r = np.abs(qx * nx[:, None] + qy * ny[:, None])
        mean_r = np.sum(w * r, axis=1) / cnt  # mean|r| ≈ 0.8σ: 3σ
        keep = r <= np.maximum(0.5, 3.75 * mean_r)[:, None]
        if np.all(keep | (w == 0.0)):
            break  # no outliers: the refit would give the same lines
        w = w * keep
    return lines


def _edge_profiles(
    img: np.ndarray, c: np.ndarray, steps: np.ndarray, s_par: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grey profiles along the outward normals of the quad's 4 edges (corners ``c`` in the
    ROI's pixels), sampled at the offsets ``steps`` (px, negative: inside) at the fractions
    ``s_par`` of each edge. Returns ``(profiles 4n×m, base 4×n×2, outward normals 4×2)``."""
    e = c[[1, 2, 3, 0]] - c
    nrm = _outward_normals(c)
    base = c[:, None, :] + s_par[None, :, None] * e[:, None, :]  # 4 × n × 2
    # one two-channel coordinate map (4n profiles × m samples), sampled in one remap; each
    # axis written straight into it (a broadcast over a last axis of 2 is ~5× slower)
    m = len(steps)
    grid = np.empty((4, len(s_par), m, 2), dtype=np.float32)
    for ax in (0, 1):
        np.add(
            base[:, :, ax, None], steps[None, None, :] * nrm[:, None, None, ax], out=grid[..., ax]
        )
    prof = cv2.remap(
        img, grid.reshape(-1, m, 2), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return prof.astype(np.float64), base, nrm


def _edge_crossings(
    prof: np.ndarray, steps: np.ndarray, groups: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel position (px along the profile) of each profile's dark→light edge and the
    edge contrast (grey levels).

    The edge is the first crossing, going outwards from the darkest sample inside (offsets
    ≤ 0), of the level halfway between the dark and the light level, linearly interpolated:
    for a symmetric blur of an unclipped edge that level is crossed on the edge. Dark level:
    the darkest sample inside. Light level: the brightest sample outside — unless the
    profile falls again further out (a dark neighbour within a few blur widths, such as the
    outer marker's ring cells 5 mm outside a nested inner marker: the light plateau is never
    reached there and the half level would sit too low, moving the edge inwards by ~0.15 px),
    then the median light level of the profiles of the same group (``groups`` equal
    consecutive blocks of rows, the row count a multiple of it: one per edge) that do
    reach a plateau (of all groups if fewer than 3 of its own do;
    :func:`_plateau_levels`). NaN where a profile has no crossing."""
    i0 = int(np.searchsorted(steps, 0.0))
    rows_all = np.arange(prof.shape[0])
    k_dark = np.argmin(prof[:, : i0 + 1], axis=1)
    dark = prof[rows_all, k_dark]
    outer = prof[:, i0:]
    k_max = np.argmax(outer, axis=1)
    bright = outer[rows_all, k_max]
    # light side falls again by more than 10 % of the contrast after its maximum: the
    # minimum after the maximum is the suffix minimum (reversed running minimum) there
    suffix_min = np.minimum.accumulate(outer[:, ::-1], axis=1)[:, ::-1]
    bar = bright - suffix_min[rows_all, k_max] > 0.1 * (bright - dark)
    level = _plateau_levels(bright, bar, groups) if bar.any() else bright
    half = (0.5 * (dark + level))[:, None]
    # first sample pair (lo < half <= hi) at or after the darkest inside sample
    ge = prof >= half
    cross = (ge[:, 1:] > ge[:, :-1]) & (np.arange(prof.shape[1] - 1) >= k_dark[:, None])
    k = np.argmax(cross, axis=1)
    found = cross[rows_all, k]
    p0, p1 = prof[rows_all, k], prof[rows_all, k + 1]
    frac = (half[:, 0] - p0) / np.where(found, p1 - p0, 1.0)
    pos = steps[k] + np.minimum(np.maximum(frac, 0.0), 1.0) * (steps[1] - steps[0])
    pos[~found] = np.nan
    return pos, bright - dark


def _plateau_levels(bright: np.ndarray, bar: np.ndarray, groups: int) -> np.ndarray:
    """Light levels of :func:`_edge_crossings`: ``bright`` where ``bar`` is False; where it
    is True, the larger of ``bright`` and the median (upper median, grey levels) of the
    non-``bar`` values of the same group (``groups`` equal consecutive blocks) — of all
    groups if fewer than 3 of its own — or ``bright`` if fewer than 3 exist at all. All
    groups at once: a per-group loop cost ~4× more."""
    g = max(groups, 1)
    B, bar_g = bright.reshape(g, -1), bar.reshape(g, -1)
    cnt = B.shape[1] - bar_g.sum(axis=1)  # plateau profiles per group
    srt = np.sort(np.where(bar_g, np.inf, B), axis=1)  # plateau values first, ascending
    mid = srt[np.arange(g), np.minimum(cnt // 2, B.shape[1] - 1)]
    usable = cnt >= 3
    if not usable.all():
        everywhere = bright[~bar]  # the whole edge has dark neighbours: the quad's others
        if everywhere.size >= 3:
            mid = np.where(
                usable, mid, np.partition(everywhere, everywhere.size // 2)[everywhere.size // 2]
            )
            usable[:] = True
    return np.where(bar_g & usable[:, None], np.maximum(B, mid[:, None]), B).ravel()


def _intersect(lines: list[np.ndarray] | np.ndarray) -> np.ndarray | None:
    """Corner ``i`` = intersection of edge lines ``i−1`` and ``i`` (``nx·x + ny·y = c``).

    Plain float arithmetic: on 4 lines numpy's per-call overhead costs ~5× the work."""
    L = np.asarray(lines, dtype=np.float64).reshape(4, 3).tolist()
    out = []
    for (a1, b1, c1), (a2, b2, c2) in zip(L[-1:] + L[:-1], L):
        det = a1 * b2 - a2 * b1
        if abs(det) < 1e-9:
            return None
        out.append(((c1 * b2 - c2 * b1) / det, (a1 * c2 - a2 * c1) / det))
    return np.array(out)


def _refine_lines(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Fit a straight line to each of the quad's 4 edges, then intersect adjacent lines.

    Edge points: grey profiles across each edge (outward normal, every 0.25 px, from
    ``side/9`` px inside — within the black border of every family here — to ``side/10``
    px outside) at 15–85 % of its length, all sampled in one ``cv2.remap``; on each the
    half-contrast crossing (:func:`_edge_crossings`, exact for a symmetric blur, where the
    maximum of the gradient is not). Lines: total least squares with one outlier-rejection
    pass (:func:`_fit_lines`) over the points of at least a quarter of the edge's best
    contrast. :data:`LINE_PASSES` passes, each re-sampling around the last one's quad: a
    profile that starts ~1 px off its edge may miss the light plateau. Over-exposure
    (clipped white) still moves all edges inwards by about the same amount; the joint rig
    solve corrects that (:meth:`edge.markers.tracking.RigTracker`, ``erosion_max_px``). Assumes a
    dark square on a lighter surround (every marker family here). Corners in and out: 4×2
    px."""
    c = corners.astype(np.float64).reshape(4, 2)
    side = side_length_px(c)
    n_samples = int(min(max(side / 2.0, 6.0), 40.0))
    r_in = min(max(side / 9.0, 1.5), 6.0)
    r_out = min(max(side / 10.0, 1.5), 6.0)
    pad = max(r_in, r_out) + 3.0
    x0 = int(max(0, np.floor(c[:, 0].min() - pad)))
    y0 = int(max(0, np.floor(c[:, 1].min() - pad)))
    x1 = int(min(gray.shape[1], np.ceil(c[:, 0].max() + pad) + 1))
    y1 = int(min(gray.shape[0], np.ceil(c[:, 1].max() + pad) + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return c
    e = c[[1, 2, 3, 0]] - c
    if float(np.min(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1])) < 16.0:  # an edge under 4 px
        return c
    # work on the quad's neighbourhood only (float copy of a small ROI, not the frame)
    img = gray[y0:y1, x0:x1].astype(np.float32)
    origin = np.array([x0, y0], dtype=np.float64)
    cur = c - origin
    s_par = np.linspace(0.15, 0.85, n_samples)
    steps = np.arange(-r_in, r_out + 0.5 * PROFILE_STEP_PX, PROFILE_STEP_PX)
    out = cur
    for _ in range(LINE_PASSES):
        # each pass re-centres the profiles on the last pass's edges: a profile that starts
        # ~1 px off the edge may not reach the light plateau, which biases its half level
        prof, base, nrm = _edge_profiles(img, out, steps, s_par)
        pos, contrast = _edge_crossings(prof, steps, groups=4)
        pos = pos.reshape(4, n_samples)
        contrast = contrast.reshape(4, n_samples)
        good = np.isfinite(pos) & (contrast > 0.25 * contrast.max(axis=1, keepdims=True))
        edge_pts = base + np.where(good, pos, 0.0)[:, :, None] * nrm[:, None, :]
        lines = _fit_lines(edge_pts, good)
        if lines is None:
            return c
        nxt = _intersect(lines)
        if nxt is None:
            return c
        moved = nxt - cur
        lim = max(3.0, 0.2 * side)
        if float(np.max(np.sum(moved * moved, axis=1))) > lim * lim:
            return c
        out = nxt
    return out + origin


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
