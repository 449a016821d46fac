"""Pose-correct augmentation: pure functions ``View → View`` (image, intrinsics, pose).

Frames: the pose is the camera→world pose of :class:`edge.types.CameraPose` (metres,
OpenCV camera axes: x right, y down, z forward). Every geometric augmentation is a
resampling of the camera's rays, so it is exact for any lens (distortion included):
for an output pixel its ray is found (``cv2.undistortPoints``), mapped to the source
camera's ray, and projected there (``cv2.projectPoints``); with no distortion this is the
homography ``K_src · A⁻¹ · K_out⁻¹`` (``cv2.warpPerspective``).

* :func:`rotate` — the camera turns about its optical axis by ``angle_deg``. A positive
  angle turns the image content **counter-clockwise on screen** and is a camera rotation
  about its **+z** (forward) axis by the same angle: ``R_world←cam' = R_world←cam ·
  Rz(angle)`` (proof: a world point's new camera coordinates are ``Rz(−angle)`` of the
  old ones; with y pointing down, ``Rz(−angle)`` turns from +y towards +x, which is
  counter-clockwise as displayed; ``tests/test_augment.py`` checks it by tracking, and
  that the −z reading fails). Camera centre unchanged. Exact.
* :func:`zoom_pose` — zoom by ``s`` about the principal point with the output cropped
  to the same size, imitating a camera moved forward along its optical axis by
  ``Δ = d (1 − 1/s)``, ``d`` the depth of the object's reference point; intrinsics
  kept. Exact only for points at depth ``d``: a point at depth ``Z`` lands
  ``(s − 1)(1 − d/Z)`` of its distance from the principal point off where the moved
  camera would see it, and a plane at depth ``Z`` gives a pose ``|Z − d|(1 − 1/s)``
  off along the optical axis. Hence the limit on ``s`` (``max_zoom``).
* :func:`zoom_focal` — the exact alternative: the same pose, focal lengths × ``s``
  (the image is what a longer lens would see), for models that take intrinsics.
* :func:`photometric` — brightness (gain), contrast (about the mean) and white balance
  (per-channel gains), for industrial lighting; geometry unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from edge import geometry
from edge.errors import InputError
from edge.types import CameraPose, Intrinsics

BORDERS = {"reflect": cv2.BORDER_REFLECT_101, "constant": cv2.BORDER_CONSTANT}


@dataclass(frozen=True)
class View:
    """One image with its intrinsics and its camera pose (camera→world, metres)."""

    image: np.ndarray
    intrinsics: Intrinsics
    pose: CameraPose


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about +z by ``angle_rad`` (right-handed: from +x towards +y)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def resample(
    image: np.ndarray,
    src: Intrinsics,
    out: Intrinsics,
    ray_out_to_src: np.ndarray,
    border: str = "reflect",
) -> np.ndarray:
    """The image a camera ``out`` would see whose ray ``x`` is the source camera's ray
    ``ray_out_to_src @ x`` (3×3, normalised camera coordinates); same distortion model
    (``out.dist``, ``src.dist``)."""
    if border not in BORDERS:
        raise InputError(f"augment border must be one of {sorted(BORDERS)}, got {border!r}")
    w, h = out.size
    flags = cv2.INTER_CUBIC
    mode = BORDERS[border]
    if not np.any(src.dist) and not np.any(out.dist):
        H = src.K @ ray_out_to_src @ np.linalg.inv(out.K)  # output pixel -> source pixel
        return cv2.warpPerspective(
            image, H, (w, h), flags=flags | cv2.WARP_INVERSE_MAP, borderMode=mode
        )
    ys, xs = np.mgrid[0:h, 0:w]
    pix = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64).reshape(-1, 1, 2)
    norm = cv2.undistortPoints(pix, out.K, out.dist).reshape(-1, 2)
    rays = np.concatenate([norm, np.ones((len(norm), 1))], axis=1) @ ray_out_to_src.T
    front = rays[:, 2] > 1e-9
    uv = np.full((len(rays), 2), -1e6)
    if front.any():
        proj, _ = cv2.projectPoints(rays[front], np.zeros(3), np.zeros(3), src.K, src.dist)
        uv[front] = proj.reshape(-1, 2)
    mx = uv[:, 0].reshape(h, w).astype(np.float32)
    my = uv[:, 1].reshape(h, w).astype(np.float32)
    return cv2.remap(image, mx, my, flags, borderMode=mode)


def object_depth(pose: CameraPose, point: np.ndarray) -> float:
    """Depth (m, along the optical axis) of a world point in the camera of ``pose``."""
    R_wc = pose.rotation_world_cam()
    return float((R_wc.T @ (np.asarray(point, dtype=np.float64) - pose.position))[2])


def augment(
    view: View,
    angle_deg: float = 0.0,
    zoom: float = 1.0,
    mode: str = "pose",
    depth_m: float | None = None,
    border: str = "reflect",
) -> View:
    """Rotation about the optical axis and zoom in one resampling (they commute).

    ``mode = "pose"``: intrinsics kept, the camera moved forward by ``d (1 − 1/zoom)``
    with ``d = depth_m`` (required when ``zoom ≠ 1``); ``mode = "focal"``: pose kept,
    focal lengths × ``zoom``."""
    if zoom <= 0:
        raise InputError(f"zoom must be > 0, got {zoom}")
    if mode not in ("pose", "focal"):
        raise InputError(f"zoom mode must be 'pose' or 'focal', got {mode!r}")
    theta = math.radians(angle_deg)
    K = view.intrinsics
    R_wc = view.pose.rotation_world_cam()
    position = view.pose.position
    out_k = K
    if mode == "focal" and zoom != 1.0:
        Kz = K.K.copy()
        Kz[0, 0] *= zoom
        Kz[0, 1] *= zoom
        Kz[1, 1] *= zoom
        out_k = replace(K, K=Kz)
        scale = np.eye(3)
    else:
        scale = np.diag([1.0 / zoom, 1.0 / zoom, 1.0])
        if zoom != 1.0:
            if depth_m is None or not depth_m > 0:
                raise InputError("a pose-mode zoom needs the object's depth (> 0 m)")
            position = position + depth_m * (1.0 - 1.0 / zoom) * R_wc[:, 2]
    # new ray x' = Rz(-θ)·S·x  =>  source ray = S⁻¹·Rz(θ)·x'
    ray_map = scale @ rot_z(theta)
    image = resample(view.image, K, out_k, ray_map, border)
    pose = CameraPose(position=position, quaternion=geometry.quat_from_matrix(R_wc @ rot_z(theta)))
    return View(image=image, intrinsics=out_k, pose=pose)


def rotate(view: View, angle_deg: float, border: str = "reflect") -> View:
    """Camera turned about its optical axis: image counter-clockwise on screen by
    ``angle_deg``, ``R_world←cam' = R_world←cam · Rz(+angle)``."""
    return augment(view, angle_deg=angle_deg, border=border)


def zoom_pose(view: View, zoom: float, depth_m: float, border: str = "reflect") -> View:
    """Zoom + centre crop as a camera moved forward (intrinsics kept; exact at ``depth_m``)."""
    return augment(view, zoom=zoom, mode="pose", depth_m=depth_m, border=border)


def zoom_focal(view: View, zoom: float, border: str = "reflect") -> View:
    """Zoom + centre crop as a longer lens: pose kept, focal lengths × ``zoom`` (exact)."""
    return augment(view, zoom=zoom, mode="focal", border=border)


def zoom_for_distance(distance_m: float, target_m: float, depth_m: float) -> float:
    """The zoom that imitates moving from ``distance_m`` to ``target_m`` from the object
    (the camera moves forward by the difference; the object, at ``depth_m``, keeps its
    apparent size): ``s = d / (d − Δ)``. ``inf`` when the move reaches the object's
    depth."""
    delta = distance_m - target_m
    if delta >= depth_m:
        return math.inf
    return depth_m / (depth_m - delta)


@dataclass(frozen=True)
class Photometric:
    """``gain`` (brightness, ×), ``contrast`` (× about the image mean), ``white_balance``
    per-channel gains (B, G, R)."""

    gain: float = 1.0
    contrast: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @classmethod
    def draw(cls, rng: np.random.Generator, strength: float = 1.0) -> Photometric:
        """Industrial lighting: gain 0.7–1.3, contrast 0.8–1.2, white balance ±10 % per
        channel (ranges × ``strength``)."""
        g = 1.0 + strength * rng.uniform(-0.3, 0.3)
        c = 1.0 + strength * rng.uniform(-0.2, 0.2)
        wb = 1.0 + strength * rng.uniform(-0.1, 0.1, size=3)
        return cls(float(g), float(c), (float(wb[0]), float(wb[1]), float(wb[2])))

    def to_dict(self) -> dict[str, float | list[float]]:
        return {
            "gain": self.gain,
            "contrast": self.contrast,
            "white_balance_bgr": list(self.white_balance),
        }


def photometric(view: View, p: Photometric) -> View:
    """Brightness, contrast and white balance; intrinsics and pose unchanged."""
    img = view.image.astype(np.float32)
    mean = float(img.mean())
    img = (img - mean) * p.contrast + mean
    img *= p.gain
    if img.ndim == 3:
        img *= np.asarray(p.white_balance, dtype=np.float32)[: img.shape[2]]
    out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    return View(image=out, intrinsics=view.intrinsics, pose=view.pose)
