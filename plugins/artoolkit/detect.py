"""Dark square quads in an image, as ARToolKit finds them.

1. Threshold so that dark pixels are foreground (ARToolKit's labelling): ``"adaptive"``
   (local mean, the default: robust to uneven light; plus every pixel below half the Otsu
   level, so that thick black borders are not hollowed out), ``"otsu"`` (one global threshold
   from the histogram) or a fixed grey level 0–255 (ARToolKit's manual mode, default 100).
2. Outer boundaries of the dark regions (``cv2.RETR_CCOMP`` top level, so a marker printed
   in the white hole of another — the Nestmarker — is found as well as its parent).
3. Boundary → 4-vertex convex polygon (``cv2.approxPolyDP``), rejected if a side is shorter
   than ``min_side_px`` or the region touches the image border.
4. Corners as ARToolKit's ``arGetLine`` makes them: a straight line fitted to the boundary
   pixels of each side (the 5 % at either end dropped), adjacent lines intersected.
5. Optional sub-pixel refinement of those corners on the grey image
   (:func:`edge.markers.refine.refine_corners`, default ``"lines"``: edge lines from intensity
   profiles, which removes the half-pixel bias of boundary pixels).

Corners are pixels in OpenCV's convention (pixel centres at integer coordinates), ordered
clockwise as seen in the image (x right, y down). Which corner is the marker's top-left is
decided by pattern matching (:mod:`plugins.artoolkit.pattern`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge import ConfigError
from edge.markers import REFINE_METHODS, refine_corners

THRESHOLD_MODES = ("adaptive", "otsu")
ARTOOLKIT_DEFAULT_THRESHOLD = 100
ADAPTIVE_C = 7.0  # grey levels a pixel must be below its local mean to count as dark
DEEP_DARK_SHARE = 0.5  # with "adaptive": below this share of the Otsu level is always dark


@dataclass
class Quad:
    """One dark square candidate: ``corners`` 4×2 px (clockwise in the image), its area in
    px² and the mean side length in px."""

    corners: np.ndarray
    area_px: float
    side_px: float


def parse_threshold(mode: str | int) -> str | int:
    """Validate a threshold mode: ``"adaptive"``, ``"otsu"`` or a grey level 0–255 (int or
    digit string). Raises :class:`ConfigError` otherwise."""
    if isinstance(mode, int) and not isinstance(mode, bool):
        level = mode
    elif isinstance(mode, str) and mode.strip().isdigit():
        level = int(mode.strip())
    elif isinstance(mode, str) and mode in THRESHOLD_MODES:
        return mode
    else:
        raise ConfigError(
            f"artoolkit threshold {mode!r}: use 'adaptive', 'otsu' or a grey level 0..255"
        )
    if not 0 <= level <= 255:
        raise ConfigError(f"artoolkit threshold {level}: a grey level must be in 0..255")
    return level


def dark_mask(gray: np.ndarray, mode: str | int = "adaptive") -> np.ndarray:
    """uint8 mask, 255 where the pixel counts as dark (marker ink)."""
    mode = parse_threshold(mode)
    if mode == "adaptive":
        h, w = gray.shape[:2]
        block = max(15, (min(h, w) // 16) | 1)
        local = cv2.adaptiveThreshold(
            gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, ADAPTIVE_C
        )
        # A local threshold hollows out dark areas wider than its window (inside them the
        # pixel equals its local mean), which splits a thick black border into bands and
        # makes spurious quads. Pixels far below the global (Otsu) level are dark anyway.
        otsu, _ = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        _, deep = cv2.threshold(gray, DEEP_DARK_SHARE * otsu, 255, cv2.THRESH_BINARY_INV)
        return cv2.bitwise_or(local, deep)
    if mode == "otsu":
        _, m = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        return m
    _, m = cv2.threshold(gray, int(mode), 255, cv2.THRESH_BINARY_INV)
    return m


def _fit_side_lines(contour: np.ndarray, idx: np.ndarray) -> np.ndarray | None:
    """``arGetLine``: a line through the boundary pixels of each side, ends trimmed by 5 %,
    returned as 4 rows ``(nx, ny, c)`` with ``nx·x + ny·y = c``."""
    n = len(contour)
    lines = np.empty((4, 3))
    for i in range(4):
        a, b = int(idx[i]), int(idx[(i + 1) % 4])
        length = (b - a) % n
        trim = round(0.05 * length)
        if length - 2 * trim < 2:
            return None
        seg_idx = (a + trim + np.arange(length - 2 * trim + 1)) % n
        seg = contour[seg_idx].astype(np.float32)
        vx, vy, x0, y0 = cv2.fitLine(seg, cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        nx, ny = -float(vy), float(vx)
        lines[i] = (nx, ny, nx * float(x0) + ny * float(y0))
    return lines


def _intersect(lines: np.ndarray) -> np.ndarray | None:
    """Corner ``i`` is where side ``i−1`` meets side ``i``."""
    out = np.empty((4, 2))
    for i in range(4):
        A = np.array([lines[i - 1, :2], lines[i, :2]])
        det = np.linalg.det(A)
        if abs(det) < 1e-6:
            return None
        out[i] = np.linalg.solve(A, np.array([lines[i - 1, 2], lines[i, 2]]))
    return out


def _clockwise(c: np.ndarray) -> np.ndarray:
    """Order so that the shoelace area in image coordinates (y down) is positive, i.e. the
    corners run clockwise as seen on screen."""
    x, y = c[:, 0], c[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return c if area > 0 else c[::-1].copy()


def detect_quads(
    gray: np.ndarray,
    threshold: str | int = "adaptive",
    min_side_px: float = 8.0,
    refine: str = "lines",
) -> list[Quad]:
    """Every dark convex quadrilateral in ``gray`` (uint8, H×W), largest first."""
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"detect_quads needs a uint8 grey image, got {gray.dtype} {gray.shape}")
    if refine not in REFINE_METHODS:
        raise ConfigError(f"artoolkit refine {refine!r}: valid: {', '.join(REFINE_METHODS)}")
    h, w = gray.shape
    mask = dark_mask(gray, threshold)
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return []
    quads: list[Quad] = []
    min_len = 4 * min_side_px
    for contour, hier in zip(contours, hierarchy[0]):
        if hier[3] != -1 or len(contour) < min_len:  # holes, and regions too small
            continue
        pts = contour.reshape(-1, 2)
        x0, y0 = pts.min(axis=0)
        x1, y1 = pts.max(axis=0)
        if x0 <= 0 or y0 <= 0 or x1 >= w - 1 or y1 >= h - 1:  # cut by the image edge
            continue
        perimeter = float(len(pts))
        poly = cv2.approxPolyDP(contour, max(1.5, 0.03 * perimeter), True)
        if len(poly) != 4 or not cv2.isContourConvex(poly):
            continue
        poly = poly.reshape(4, 2)
        # indices of the polygon's vertices along the contour, in contour order
        idx = np.array([int(np.flatnonzero((pts == p).all(axis=1))[0]) for p in poly])
        order = np.argsort(idx)
        idx = idx[order]
        lines = _fit_side_lines(pts, idx)
        corners = _intersect(lines) if lines is not None else None
        if (
            corners is None
            or np.max(np.linalg.norm(corners - poly[order], axis=1)) > 0.1 * (perimeter / 4) + 2
        ):
            corners = poly[order].astype(np.float64)
        corners = _clockwise(corners)
        sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
        if sides.min() < min_side_px:
            continue
        if refine != "none":
            corners = refine_corners(gray, corners, refine)
        quads.append(
            Quad(corners=corners, area_px=float(cv2.contourArea(poly)), side_px=float(sides.mean()))
        )
    quads.sort(key=lambda q: -q.area_px)
    return quads
