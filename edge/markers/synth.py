"""Exact-ground-truth synthetic views of planar markers (for tests and tracker benchmarks).

A marker's artwork (uint8 grey, edge to edge, from its family's ``artwork(element,
px_per_m)``) is mapped onto the element's plane and projected through a pinhole camera
with :func:`cv2.warpPerspective`; super-sampling plus ``INTER_AREA`` down-sizing gives
correct area sampling at range. Distortion is not modelled (use zero ``dist``).

Frames: ``R, t`` = ``T_cam←MCS`` (metres); an element's ``R, t`` = ``T_MCS←element``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import cast

import cv2
import numpy as np

from edge.rig import RigElement
from edge.types import Intrinsics


def artwork_homography(
    R_cam_el: np.ndarray, t_cam_el: np.ndarray, K: np.ndarray, size_m: float, art_px: int
) -> np.ndarray:
    """3×3 homography from artwork pixel coordinates (OpenCV pixel-centre convention: the
    centre of the top-left pixel is (0, 0)) to image pixels, for an element of side
    ``size_m`` posed at ``T_cam←element``."""
    s = size_m / art_px
    # artwork px (u, v) -> element plane (x, y): x = (u + 0.5)·s − size/2, y = size/2 − (v + 0.5)·s
    A = np.array([[s, 0.0, 0.5 * s - size_m / 2], [0.0, -s, size_m / 2 - 0.5 * s], [0, 0, 1.0]])
    P = K @ np.column_stack([R_cam_el[:, 0], R_cam_el[:, 1], np.reshape(t_cam_el, 3)])
    return cast("np.ndarray", P @ A)


def render_elements(
    elements: Iterable[RigElement],
    artwork: Callable[[RigElement, float], np.ndarray],
    R: np.ndarray,
    t: np.ndarray,
    intrinsics: Intrinsics,
    background: np.ndarray | int = 200,
    supersample: int = 2,
    px_per_m: float | None = None,
) -> np.ndarray:
    """Render rig elements seen by a camera at ``T_cam←MCS = (R, t)``; parents are drawn
    before their nested children. Returns a grey uint8 image of ``intrinsics.size``."""
    w, h = intrinsics.size
    ss = max(1, int(supersample))
    Ks = intrinsics.K.copy()
    Ks[:2, :] *= ss
    Ks[0, 2] = (intrinsics.K[0, 2] + 0.5) * ss - 0.5
    Ks[1, 2] = (intrinsics.K[1, 2] + 0.5) * ss - 0.5
    if isinstance(background, np.ndarray):
        canvas = cv2.resize(background, (w * ss, h * ss), interpolation=cv2.INTER_LINEAR)
    else:
        canvas = np.full((h * ss, w * ss), int(background), np.uint8)
    els = sorted(elements, key=lambda e: 0 if e.parent is None else 1)
    for e in els:
        R_ce = R @ np.asarray(e.R)
        t_ce = R @ np.asarray(e.t) + np.reshape(t, 3)
        depth = float(t_ce[2])
        if depth <= 0:
            continue
        ppm = px_per_m or float(np.clip(1.5 * Ks[0, 0] / depth, 2000.0, 16000.0))
        art = artwork(e, ppm)
        H = artwork_homography(R_ce, t_ce, Ks, e.size_m, art.shape[0])
        # the warped artwork is already weighted by its coverage (zero outside): blend it
        # as canvas·(1 − coverage) + warped (×coverage again darkened light edges: a white
        # bordered element came out ~0.4 px small)
        warped = cv2.warpPerspective(
            art.astype(np.float32), H, (w * ss, h * ss), flags=cv2.INTER_LINEAR
        )
        m = cv2.warpPerspective(
            np.ones(art.shape, np.float32), H, (w * ss, h * ss), flags=cv2.INTER_LINEAR
        )
        canvas = np.clip(np.rint(canvas * (1.0 - m) + warped), 0, 255).astype(np.uint8)
    if ss > 1:
        canvas = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA)
    return canvas


def add_noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian sensor noise of ``sigma`` grey levels, clipped to uint8."""
    noisy = image.astype(np.float32) + rng.normal(0.0, sigma, image.shape).astype(np.float32)
    return np.clip(noisy, 0, 255).astype(np.uint8)


def look_at_pose(
    distance_m: float,
    tilt_deg: float,
    azimuth_deg: float = 0.0,
    roll_deg: float = 0.0,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←MCS`` of a camera at ``distance_m`` from ``target`` (default the MCS origin),
    ``tilt_deg`` off the marker normal towards azimuth ``azimuth_deg`` (MCS x-y plane),
    looking at the target, rolled by ``roll_deg`` about its optical axis."""
    from edge import geometry

    tgt = np.zeros(3) if target is None else np.asarray(target, dtype=np.float64)
    th, ph = np.radians(tilt_deg), np.radians(azimuth_deg)
    eye = tgt + distance_m * np.array(
        [np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    )
    R_wc = geometry.look_at(eye, tgt, up=(0.0, 1.0, 0.0))
    roll = geometry.rodrigues(np.array([0.0, 0.0, np.radians(roll_deg)]))
    R_wc = R_wc @ roll
    R_cw = R_wc.T
    return R_cw, -R_cw @ eye
