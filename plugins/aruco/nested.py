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
from typing import cast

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
# flat cell index (into the 8×8 grid) of every ring bit in each of the 4 readings
# np.rot90(grid, k)[_RING_IDX], k = 0..3: all four read in one gather (4×20)
_RING_ROT_FLAT = np.stack(
    [
        np.rot90(np.arange(OUTER_CELLS * OUTER_CELLS).reshape(OUTER_CELLS, -1), k)[_RING_IDX]
        for k in range(4)
    ]
)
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
    return cast(
        "np.ndarray | None", cells[:, m : _CELL_PX - m, :, m : _CELL_PX - m].mean(axis=(1, 3))
    )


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
    bits = (cells.ravel() > thr)[_RING_ROT_FLAT]  # 4 rotations × 20 ring bits
    # bit distances of the 4 readings to every code (4 × ids); the first minimum in
    # (rotation, id) order wins
    d = (bits[:, None, :] != _CODE_BITS[None, :, :]).sum(axis=2)
    k, marker_id = divmod(int(np.argmin(d)), d.shape[1])
    errors = int(d[k, marker_id])
    if errors > RING_MAX_CORRECTION:
        return None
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


def _inside(points: np.ndarray, quad: np.ndarray) -> bool:
    """True if every point (k×2 px) lies strictly inside the convex ``quad`` (4×2 px, either
    corner order)."""
    e = quad[[1, 2, 3, 0]] - quad
    rel = points[:, None, :] - quad[None, :, :]  # k × 4 edges × 2
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def detect_outer(
    gray: np.ndarray,
    candidates: list[np.ndarray],
    min_contrast: float = 20.0,
    known: list[np.ndarray] | None = None,
) -> list[OuterDetection]:
    """Decode every candidate; where several quads decode to the same id (the outer and
    the inner contour of the border), keep the largest.

    Candidates are tried largest first, and one lying wholly inside a quad that is already
    accounted for — an inner-dictionary marker in ``known`` (4×2 px each) or an outer
    marker decoded before it — is skipped without sampling: it is part of that marker's
    pattern (bit cells, ring cells, the border's inner contour), and an outer marker never
    lies inside another marker (~45 µs of CPU saved per skipped candidate)."""
    found: dict[int, OuterDetection] = {}
    taken = [np.asarray(q, dtype=np.float64).reshape(4, 2) for q in known or []]
    areas = [cv2.contourArea(np.asarray(q, dtype=np.float32).reshape(4, 2)) for q in candidates]
    for j in sorted(range(len(candidates)), key=lambda j: -areas[j]):
        quad = np.asarray(candidates[j], dtype=np.float64).reshape(4, 2)
        if any(_inside(quad, q) for q in taken):
            continue
        det = decode_outer(gray, quad, min_contrast)
        if det is None:
            continue
        if det.marker_id not in found:  # largest first: a later quad of the same id is smaller
            found[det.marker_id] = det
            taken.append(det.corners)
    return list(found.values())
