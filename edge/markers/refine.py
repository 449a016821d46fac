"""Sub-pixel corner refinement of square markers, shared by every tracker.

A detector's quad (4×2 pixels, TL, TR, BR, BL) is refined either by OpenCV's
``cornerSubPix`` (``"subpix"``) or by fitting the four edge lines to intensity profiles
across the edges and intersecting them (``"lines"``, the default: unbiased by the corner's
blur, and it uses the whole edge rather than a window at the corner). Coordinates follow
OpenCV's pixel-centre convention (the centre of the top-left pixel is (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import InputError
from edge.markers.pose import check_points, side_length_px

# Profile passes of the line refinement (the first centres the profiles on the edges).
LINE_PASSES = 2
# Sampling step (px) of the edge profiles.
PROFILE_STEP_PX = 0.25
# Spacing (px) of the profiles along an edge in the last pass, and the most profiles on
# one edge: one per pixel of edge length (every 2 px before issue 14: half the pixels
# unused; measured in docs/trackers.md), at most 48 (a 70-px edge span; beyond that the
# corners are already at ~0.01 px).
PROFILE_SPACING_PX = 1.0
MAX_PROFILES_PER_EDGE = 48.0

REFINE_METHODS = ("none", "subpix", "lines")
DEFAULT_REFINE = "lines"


def outward_normals(c: np.ndarray) -> np.ndarray:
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
    c = check_points(corners_px, 4, "offset_quad corners")
    n = outward_normals(c)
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


def _fit_lines(pts: np.ndarray, good: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Total-least-squares lines ``(nx, ny, c)`` (4×3, ``nx·x + ny·y = c``) through the
    points ``pts[i][good[i]]`` of each of the 4 edges (``pts`` 4×n×2 px, ``good`` 4×n), each
    refitted once without its points farther than max(0.5 px, ~3σ); all 4 edges at once.
    Returns the lines and the points used (4×n bool); ``None`` if an edge has fewer than 3
    points."""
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
    return lines, w > 0.0


def edge_profiles(
    img: np.ndarray, c: np.ndarray, steps: np.ndarray, s_par: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grey profiles along the outward normals of the quad's 4 edges (corners ``c`` in the
    ROI's pixels), sampled at the offsets ``steps`` (px, negative: inside) at the fractions
    ``s_par`` of each edge. Returns ``(profiles 4n×m, base 4×n×2, outward normals 4×2)``."""
    e = c[[1, 2, 3, 0]] - c
    nrm = outward_normals(c)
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


def edge_levels(
    prof: np.ndarray, steps: np.ndarray, groups: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per profile (rows of ``prof``, sampled at the offsets ``steps``, px, negative:
    inside the dark side): the index of the darkest sample inside (offsets ≤ 0), the dark
    level (that sample), the light level and the brightest sample outside (grey levels).

    Light level: the brightest sample outside — unless the profile falls again further
    out (a dark neighbour within a few blur widths, such as the outer marker's ring cells
    5 mm outside a nested inner marker: the light plateau is never reached there and the
    half level would sit too low, moving the edge inwards by ~0.15 px), then the median
    light level of the profiles of the same group (``groups`` equal consecutive blocks of
    rows, the row count a multiple of it: one per edge) that do reach a plateau (of all
    groups if fewer than 3 of its own do; :func:`_plateau_levels`)."""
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
    return k_dark, dark, level, bright


def _edge_crossings(
    prof: np.ndarray, steps: np.ndarray, groups: int = 1, with_levels: bool = False
) -> tuple[np.ndarray, ...]:
    """Sub-pixel position (px along the profile) of each profile's dark→light edge and the
    edge contrast (grey levels); with ``with_levels`` also the dark and light levels.

    The edge is the first crossing, going outwards from the darkest sample inside (offsets
    ≤ 0), of the level halfway between the dark and the light level of
    :func:`edge_levels`, linearly interpolated: for a symmetric blur of an unclipped edge
    that level is crossed on the edge. NaN where a profile has no crossing."""
    rows_all = np.arange(prof.shape[0])
    k_dark, dark, level, bright = edge_levels(prof, steps, groups)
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
    if with_levels:
        return pos, bright - dark, dark, level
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


@dataclass(frozen=True)
class QuadEdges:
    """The edge crossings a ``lines`` refinement fitted its lines to: ``points`` (M×2 px)
    and ``edge`` (M ints): point ``j`` lies on the quad's edge ``edge[j]``, from corner
    ``edge[j]`` to corner ``edge[j] + 1`` (TL→TR, TR→BR, BR→BL, BL→TL); ``light_inside``
    as given to :func:`refine_lines`; ``levels`` the medians of the profiles' dark and
    light plateau levels (grey levels of the image, ink and paper); ``contrast`` each of
    the 4 edges' contrast, light plateau minus ink (grey levels, the upper median over the
    edge's profiles; :func:`edge_levels`: a dark neighbour beyond a narrow light gap does
    not lower it, an occluder's flat surface does)."""

    points: np.ndarray
    edge: np.ndarray
    light_inside: bool = False
    levels: tuple[float, float] | None = None
    contrast: tuple[float, float, float, float] | None = None


def refine_lines(
    gray: np.ndarray, corners: np.ndarray, light_inside: bool = False
) -> tuple[np.ndarray, QuadEdges | None]:
    """Fit a straight line to each of the quad's 4 edges, then intersect adjacent lines.

    Edge points: grey profiles across each edge (outward normal, every 0.25 px, from
    ``side/9`` px inside — within the black border of every family here — to ``side/10``
    px outside) every :data:`PROFILE_SPACING_PX` along 15–85 % of its length, all sampled
    in one ``cv2.remap``; on each the half-contrast crossing (:func:`_edge_crossings`,
    exact for a symmetric blur, where the maximum of the gradient is not). Lines: total
    least squares with one outlier-rejection pass (:func:`_fit_lines`) over the points of
    at least a quarter of the edge's best contrast. :data:`LINE_PASSES` passes, each
    re-sampling around the last one's quad: a profile that starts ~1 px off its edge may
    miss the light plateau. Over-exposure (clipped white) still moves all edges inwards by
    about the same amount; the joint rig solve corrects that
    (:meth:`edge.markers.tracking.RigTracker`, ``erosion_max_px``). Assumes a dark square on
    a lighter surround, or with ``light_inside`` a light square in a darker frame (the
    detected quad of AprilTag's reversed-border families). Corners in and out: 4×2 px,
    with the last pass's crossings (:class:`QuadEdges`, image pixels), or ``None`` and the
    input corners where the refinement failed."""
    c = corners.astype(np.float64).reshape(4, 2)
    side = side_length_px(c)
    n_full = int(min(max(side / PROFILE_SPACING_PX, 6.0), MAX_PROFILES_PER_EDGE))
    r_in = min(max(side / 9.0, 1.5), 6.0)
    r_out = min(max(side / 10.0, 1.5), 6.0)
    pad = max(r_in, r_out) + 3.0
    x0 = int(max(0, np.floor(c[:, 0].min() - pad)))
    y0 = int(max(0, np.floor(c[:, 1].min() - pad)))
    x1 = int(min(gray.shape[1], np.ceil(c[:, 0].max() + pad) + 1))
    y1 = int(min(gray.shape[0], np.ceil(c[:, 1].max() + pad) + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return c, None
    e = c[[1, 2, 3, 0]] - c
    if float(np.min(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1])) < 16.0:  # an edge under 4 px
        return c, None
    # work on the quad's neighbourhood only (float copy of a small ROI, not the frame)
    img = gray[y0:y1, x0:x1].astype(np.float32)
    if light_inside:
        img = 255.0 - img  # a dark square again
    origin = np.array([x0, y0], dtype=np.float64)
    cur = c - origin
    steps = np.arange(-r_in, r_out + 0.5 * PROFILE_STEP_PX, PROFILE_STEP_PX)
    out = cur
    used: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    for k_pass in range(LINE_PASSES):
        # the passes before the last only re-centre the profiles: half the density will do
        n_samples = n_full if k_pass == LINE_PASSES - 1 else max(6, n_full // 2)
        s_par = np.linspace(0.15, 0.85, n_samples)
        # each pass re-centres the profiles on the last pass's edges: a profile that starts
        # ~1 px off the edge may not reach the light plateau, which biases its half level
        prof, base, nrm = edge_profiles(img, out, steps, s_par)
        pos, contrast, dark, light = _edge_crossings(prof, steps, groups=4, with_levels=True)
        pos = pos.reshape(4, n_samples)
        contrast = contrast.reshape(4, n_samples)
        good = np.isfinite(pos) & (contrast > 0.25 * contrast.max(axis=1, keepdims=True))
        edge_pts = base + np.where(good, pos, 0.0)[:, :, None] * nrm[:, None, :]
        fitted = _fit_lines(edge_pts, good)
        if fitted is None:
            return c, None
        lines, keep = fitted
        nxt = _intersect(lines)
        if nxt is None:
            return c, None
        moved = nxt - cur
        lim = max(3.0, 0.2 * side)
        if float(np.max(np.sum(moved * moved, axis=1))) > lim * lim:
            return c, None
        out = nxt
        used = (edge_pts, keep, dark, light)
    assert used is not None  # LINE_PASSES >= 1
    edge_pts, keep, dark, light = used
    d, lt = float(np.median(dark)), float(np.median(light))
    # each edge's light plateau (a dark neighbour beyond a narrow gap does not count) over
    # its ink: the upper median of its profiles
    per_edge = np.sort((light - dark).reshape(4, -1), axis=1)[:, edge_pts.shape[1] // 2]
    levels = (255.0 - lt, 255.0 - d) if light_inside else (d, lt)
    idx = np.nonzero(keep)
    return out + origin, QuadEdges(
        edge_pts[idx] + origin,
        idx[0].astype(np.int64),
        light_inside,
        levels,
        tuple(float(v) for v in per_edge),  # type: ignore[arg-type]
    )


def refine_corners(
    gray: np.ndarray, corners: np.ndarray, method: str = DEFAULT_REFINE
) -> np.ndarray:
    """Sub-pixel refinement of a quad's 4 corners (4×2 px, TL, TR, BR, BL), same order out.

    ``method``: ``"none"`` (as given), ``"subpix"`` (``cv2.cornerSubPix`` with a window of
    ~1/10 of the side) or ``"lines"`` (edge-line fit, see :func:`refine_lines`). The
    default ``"lines"`` was chosen by measured accuracy on warped, blurred, noisy markers
    (figures in ``docs/trackers.md``). A refinement that fails (too small, lines parallel,
    moved corners too far) returns the input corners.
    """
    if method not in REFINE_METHODS:
        raise InputError(
            f"unknown corner refinement {method!r}; valid: {', '.join(REFINE_METHODS)}"
        )
    c = check_points(corners, 4, "refine_corners corners")
    if gray.ndim != 2:
        raise InputError(f"refine_corners: needs a grey image, got shape {gray.shape}")
    if method == "none":
        return c.copy()
    if method == "subpix":
        return _refine_subpix(gray, c)
    return refine_lines(gray, c)[0]
