"""Outer-level detection of nested ArUco markers.

The outer quad comes from the ArUco detector's own candidate list (``rejectedImgPoints``:
every dark quad that did not decode as a marker of the inner dictionary — the outer
marker's 8×8 grid never does) or, optionally, from a contour search of our own. Each
candidate is unwarped through its homography, its 8×8 cells sampled, the threshold set
between the black border and the white ring cells, and the 20 ring bits matched against
:data:`plugins.aruco.families.RING_CODES` in the 4 rotations (up to 2 bit errors
corrected). Corners come out TL, TR, BR, BL in the marker's upright reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from plugins.aruco.families import (
    BORDER_CELLS,
    OUTER_CELLS,
    RING_CELLS,
    RING_CODES,
    RING_MAX_CORRECTION,
    code_bits,
)

_CELL_PX = 6  # pixels per cell in the unwarped sample image
_CODE_BITS = np.stack([code_bits(c) for c in RING_CODES])  # ids × 20
_BORDER_IDX = tuple(np.array(BORDER_CELLS).T)
_RING_IDX = tuple(np.array(RING_CELLS).T)
_UNWARP = np.array(
    [
        [0, 0],
        [OUTER_CELLS * _CELL_PX, 0],
        [OUTER_CELLS * _CELL_PX] * 2,
        [0, OUTER_CELLS * _CELL_PX],
    ],
    dtype=np.float32,
)


@dataclass
class OuterDetection:
    """One decoded outer marker: ``marker_id``, ``corners`` (4×2 px, TL, TR, BR, BL),
    ``bit_errors`` corrected, ``contrast`` (grey levels between border and white cells)."""

    marker_id: int
    corners: np.ndarray
    bit_errors: int
    contrast: float


def sample_cells(gray: np.ndarray, quad: np.ndarray) -> np.ndarray | None:
    """Mean grey of the central part of each of the 8×8 cells of ``quad`` (4×2 px)."""
    src = np.asarray(quad, dtype=np.float32).reshape(4, 2)
    H = cv2.getPerspectiveTransform(src, _UNWARP)
    n = OUTER_CELLS * _CELL_PX
    warped = cv2.warpPerspective(gray, H, (n, n), flags=cv2.INTER_LINEAR)
    cells = warped.reshape(OUTER_CELLS, _CELL_PX, OUTER_CELLS, _CELL_PX)
    m = 1  # skip one pixel at each cell edge (the central 4×4 of 6×6)
    return cells[:, m : _CELL_PX - m, :, m : _CELL_PX - m].mean(axis=(1, 3))


def decode_outer(
    gray: np.ndarray, quad: np.ndarray, min_contrast: float = 20.0
) -> OuterDetection | None:
    """Decode one candidate quad as a nested-aruco outer marker, or ``None``."""
    cells = sample_cells(gray, quad)
    if cells is None:
        return None
    border = cells[_BORDER_IDX]
    ring = cells[_RING_IDX]
    dark = float(np.partition(border, 14)[14])  # median of the 28 border cells
    bright = float(np.mean(np.sort(ring)[-4:]))  # every code has ≥ 8 white ring cells
    contrast = bright - dark
    if contrast < min_contrast:
        return None
    thr = 0.5 * (dark + bright)
    if int(np.sum(border > thr)) > 2:
        return None
    grid = (cells > thr).astype(np.uint8)
    best = (RING_MAX_CORRECTION + 1, -1, 0)
    for k in range(4):
        bits = np.rot90(grid, k)[_RING_IDX]
        d = np.sum(bits[None, :] != _CODE_BITS, axis=1)
        i = int(np.argmin(d))
        if d[i] < best[0]:
            best = (int(d[i]), i, k)
    if best[1] < 0:
        return None
    errors, marker_id, k = best
    corners = np.roll(np.asarray(quad, dtype=np.float64).reshape(4, 2), -k, axis=0)
    return OuterDetection(marker_id, corners, errors, contrast)


def find_quads(
    gray: np.ndarray, min_side_px: float = 8.0, window: int = 0, scale: float = 1.0
) -> list[np.ndarray]:
    """Dark convex quads by adaptive threshold + ``findContours`` + ``approxPolyDP``
    (alternative candidate source), optionally on a copy resized by ``scale`` (cheaper;
    corners are mapped back to full-resolution pixel coordinates, to be refined there).
    Corners are ordered clockwise on screen."""
    img = gray
    if scale != 1.0:
        img = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    win = window or max(3, (min(img.shape[:2]) // 30) | 1)
    bw = cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, win, 7)
    contours, _ = cv2.findContours(bw, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    min_perim = 4 * min_side_px * scale
    for c in contours:
        if len(c) < 4:
            continue
        perim = cv2.arcLength(c, True)
        if perim < min_perim:
            continue
        poly = cv2.approxPolyDP(c, 0.04 * perim, True)
        if len(poly) != 4 or not cv2.isContourConvex(poly):
            continue
        q = poly.reshape(4, 2).astype(np.float64)
        if scale != 1.0:
            q = (q + 0.5) / scale - 0.5  # pixel-centre convention
        # clockwise on screen (y down): positive signed area in image coordinates
        area = 0.5 * np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
        if area < 0:
            q = q[::-1]
        out.append(q)
    return out


def detect_outer(
    gray: np.ndarray, candidates: list[np.ndarray], min_contrast: float = 20.0
) -> list[OuterDetection]:
    """Decode every candidate; where several quads decode to the same id (the outer and
    the inner contour of the border), keep the largest."""
    found: dict[int, OuterDetection] = {}
    for quad in candidates:
        det = decode_outer(gray, quad, min_contrast)
        if det is None:
            continue
        prev = found.get(det.marker_id)
        if prev is None or cv2.contourArea(det.corners.astype(np.float32)) > cv2.contourArea(
            prev.corners.astype(np.float32)
        ):
            found[det.marker_id] = det
    return list(found.values())
