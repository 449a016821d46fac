"""The marker's plane seen face-on: a rectified texture of the MCS plane ``z = 0`` around
the marker, and the way back into the image.

Exemplar inpainting copies patches, so a patch must fit inside the texture it is to
continue. In the image the white sheet around a marker seen from 2 m is a few pixels
wide and foreshortened; in the plane, at a metric scale chosen so that the hole is
``hole_px`` texels across, it is always the same width. :func:`plane_rect` builds that
view (texel centre → MCS point → pixel through the camera, lens distortion included);
:func:`image_to_plane` maps image pixels back onto the plane (undistort, ray, plane).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.types import Intrinsics


@dataclass(frozen=True)
class PlaneRect:
    """A face-on texel grid of the MCS plane: texel ``(i, j)`` centre is the MCS point
    ``(x0 + (i + ½)·m, y0 + (j + ½)·m, 0)`` with ``m`` = ``metres_per_texel``;
    ``map_x``/``map_y`` its pixel in the image (float32, for ``cv2.remap``), ``valid``
    where that pixel is in front of the camera and inside the image."""

    x0: float
    y0: float
    metres_per_texel: float
    map_x: np.ndarray
    map_y: np.ndarray
    valid: np.ndarray

    def texel_of(self, xy: np.ndarray) -> np.ndarray:
        """MCS plane points (N×2, metres) → texel coordinates (N×2, float, centre convention)."""
        m = self.metres_per_texel
        return np.stack([(xy[:, 0] - self.x0) / m - 0.5, (xy[:, 1] - self.y0) / m - 0.5], axis=1)


def image_to_plane(
    pixels: np.ndarray, intrinsics: Intrinsics, R_cm: np.ndarray, t_cm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Where the rays of ``pixels`` (N×2) meet the MCS plane: ``(xy (N×2, m), ok)``;
    ``ok`` is False for rays that miss it (parallel, or behind the camera)."""
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    norm = cv2.undistortPoints(pts, intrinsics.K, intrinsics.dist).reshape(-1, 2)
    rays_cam = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    centre = -R_cm.T @ np.asarray(t_cm, dtype=np.float64).reshape(3)
    rays = rays_cam @ R_cm  # = (R_cm^T @ ray)^T: directions in the MCS
    dz = rays[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -centre[2] / dz
    ok = np.isfinite(lam) & (lam > 0) & (np.abs(dz) > 1e-9)
    xy = centre[:2] + lam[:, None] * rays[:, :2]
    xy[~ok] = 0.0
    return xy, ok


def plane_rect(
    hole: np.ndarray,
    intrinsics: Intrinsics,
    R_cm: np.ndarray,
    t_cm: np.ndarray,
    hole_px: int,
    search: float,
    max_texels: int = 768,
) -> tuple[PlaneRect, np.ndarray, np.ndarray] | None:
    """The rectified view around ``hole`` (bool H×W) with the hole ``hole_px`` texels
    across and ``search`` hole extents of context on each side; also the plane points of
    the hole pixels (N×2) and their image coordinates (N×2, x, y). ``None`` when some hole
    pixel's ray misses the plane (the plane is not where the hole is: fill in the image)."""
    ys, xs = np.nonzero(hole)
    pix = np.stack([xs, ys], axis=1).astype(np.float64)
    xy, ok = image_to_plane(pix, intrinsics, R_cm, t_cm)
    if not ok.all():
        return None
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    extent = float(max(hi - lo))
    if not extent > 0:
        return None
    m = extent / hole_px
    pad = search * extent
    n = np.ceil((hi - lo + 2 * pad) / m).astype(int)
    if int(n.max()) > max_texels:  # a grazing view stretches the plane: cap the grid
        m *= n.max() / max_texels
        n = np.ceil((hi - lo + 2 * pad) / m).astype(int)
    x0, y0 = float(lo[0] - pad), float(lo[1] - pad)
    gx = x0 + (np.arange(n[0]) + 0.5) * m
    gy = y0 + (np.arange(n[1]) + 0.5) * m
    X, Y = np.meshgrid(gx, gy)
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    cam = P @ R_cm.T + np.asarray(t_cm, dtype=np.float64).reshape(3)
    front = cam[:, 2] > 1e-3
    uv = np.full((len(P), 2), -1e6)
    if front.any():
        proj, _ = cv2.projectPoints(
            cam[front], np.zeros(3), np.zeros(3), intrinsics.K, intrinsics.dist
        )
        uv[front] = proj.reshape(-1, 2)
    w, h = intrinsics.size
    valid = front & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    shape = (int(n[1]), int(n[0]))
    rect = PlaneRect(
        x0,
        y0,
        float(m),
        uv[:, 0].reshape(shape).astype(np.float32),
        uv[:, 1].reshape(shape).astype(np.float32),
        valid.reshape(shape),
    )
    return rect, xy, pix
