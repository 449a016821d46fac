"""Where the marker is in a sample's image: the mask inpainting fills.

The dataset stores each sample's camera pose, the rig and the intrinsics, so the marker's
image region is known without tracking again: every rig element's square, grown in its
own plane by ``margin_m`` on each side (the white quiet zone a printed marker needs and a
little of the sheet), is projected through the camera (lens distortion included; edges
sampled densely so distorted edges stay covered, parts behind the camera clipped) and
the filled polygon is dilated by ``margin_px`` plus the sample's own figures: its RMS
reprojection error and predicted motion blur (pixels, rounded up). Nested elements lie
inside their parent and add nothing; extra elements of a rig add their own squares.

Frames: the sample's pose is camera→``pose_frame`` (MCS or object frame); the manifest's
object calibration gives ``T_MCS←object`` (:func:`edge.dataset.frame_to_mcs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edge import geometry
from edge.rig import Rig, RigElement, square_corners
from edge.types import CameraPose, Intrinsics

EDGE_SAMPLES = 24  # points per square edge (distortion bends straight edges)
NEAR_M = 0.01  # points nearer than this to the camera plane are clipped


@dataclass(frozen=True)
class MaskSettings:
    """``margin_m`` grows each element's square in its plane (metres, each side);
    ``margin_px`` dilates the projected region (pixels) on top of the sample's
    reprojection error and motion blur."""

    margin_m: float = 0.010
    margin_px: int = 3

    def __post_init__(self) -> None:
        if self.margin_m < 0 or self.margin_px < 0:
            raise ValueError("mask margins must be >= 0")


def cam_from_mcs(
    pose: CameraPose, R_mcs_frame: np.ndarray, t_mcs_frame: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←MCS`` from a camera pose in a frame and ``T_MCS←frame``."""
    R_cf, t_cf = pose.as_cam_marker()  # T_cam<-frame
    R_fm, t_fm = geometry.invert(R_mcs_frame, t_mcs_frame)  # T_frame<-MCS
    return geometry.compose(R_cf, t_cf, R_fm, t_fm)


def element_outline_cam(
    element: RigElement, R_cm: np.ndarray, t_cm: np.ndarray, margin_m: float
) -> np.ndarray:
    """The grown square of one rig element as a dense closed polygon in the camera frame."""
    corners = square_corners(element.size_m + 2.0 * margin_m)
    s = np.linspace(0.0, 1.0, EDGE_SAMPLES, endpoint=False)[:, None]
    dense = np.concatenate([corners[i] + s * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])
    mcs = dense @ np.asarray(element.R).T + np.asarray(element.t)
    return geometry.clip_near(mcs @ R_cm.T + t_cm, NEAR_M)


def marker_mask(
    intrinsics: Intrinsics,
    rig: Rig,
    R_cm: np.ndarray,
    t_cm: np.ndarray,
    settings: MaskSettings = MaskSettings(),
    extra_px: float = 0.0,
) -> np.ndarray:
    """uint8 H×W mask (255 = marker) of every known element of ``rig`` seen from
    ``T_cam←MCS = (R_cm, t_cm)``; ``extra_px`` widens the dilation (reprojection error,
    motion blur of the sample)."""
    w, h = intrinsics.size
    mask: np.ndarray = np.zeros((h, w), np.uint8)
    rvec = np.zeros(3)
    tvec = np.zeros(3)
    for element in rig.elements:
        if not element.known:
            continue
        poly = element_outline_cam(element, R_cm, t_cm, settings.margin_m)
        if len(poly) < 3:
            continue
        px, _ = cv2.projectPoints(poly, rvec, tvec, intrinsics.K, intrinsics.dist)
        px = px.reshape(-1, 2)
        if not np.all(np.isfinite(px)):
            continue
        # keep far-off coordinates within what fillPoly's int32 fixed point can take
        px = np.clip(px, -4.0 * (w + h), 4.0 * (w + h))
        cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 255, cv2.LINE_8, shift=4)
    grow = settings.margin_px + math.ceil(max(0.0, extra_px))
    if grow > 0 and mask.any():
        k = 2 * grow + 1
        mask = np.asarray(cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))))
    return mask


def coplanar_with_mcs(rig: Rig, tol: float = 1e-9) -> bool:
    """True when every known element lies in the MCS plane z = 0 (the plane a rectified
    fill works in)."""
    for e in rig.elements:
        if not e.known:
            continue
        n = np.asarray(e.R)[:, 2]
        if abs(abs(n[2]) - 1.0) > tol or abs(float(np.asarray(e.t)[2])) > tol:
            return False
    return True
