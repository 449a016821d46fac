"""Rotation and pose algebra in float64.

Quaternions are scalar-first ``(w, x, y, z)``, unit length, and canonicalised to
``w ≥ 0`` (q and −q are the same rotation). Poses are ``(R, t)`` pairs meaning
``X_a = R @ X_b + t`` for ``T_a←b``; 4×4 homogeneous matrices are used where composing
chains is clearer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np
import numpy.typing as npt


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with ``w ≥ 0`` (ties on w = 0 broken by the first non-zero part)."""
    q = np.asarray(q, dtype=np.float64).reshape(4)
    q = q / np.linalg.norm(q)
    if abs(q[0]) <= 1e-12:  # a half-turn: w is 0 up to rounding, decide by the axis
        q[0] = 0.0
        lead = next((c for c in q[1:] if abs(c) > 1e-12), 1.0)
        return (q if lead > 0 else -q) + 0.0  # + 0.0 turns -0.0 into 0.0
    return (q if q[0] > 0 else -q) + 0.0


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method, stable)."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    diag = (R[0, 0], R[1, 1], R[2, 2])
    i = int(np.argmax((tr, *diag)))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s)
    return canonical_quat(np.array(q))


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64).reshape(4) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (rotation b first, then a)."""
    w1, x1, y1, z1 = np.asarray(a, dtype=np.float64)
    w2, x2, y2, z2 = np.asarray(b, dtype=np.float64)
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def rodrigues(rvec: npt.ArrayLike) -> np.ndarray:
    """Rotation matrix of an axis-angle vector (radians), like ``cv2.Rodrigues``."""
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return cast("np.ndarray", np.eye(3) + skew(r))
    k = r / theta
    Kx = skew(k)
    return cast("np.ndarray", np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * (Kx @ Kx))


def axis_angle(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (radians) of a rotation matrix; inverse of :func:`rodrigues`."""
    q = quat_from_matrix(R)
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * np.arctan2(s, q[0])
    return cast("np.ndarray", q[1:] / s * angle)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]×``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def to_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4×4 homogeneous matrix of ``(R, t)``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def from_matrix(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of a 4×4 homogeneous matrix."""
    T = np.asarray(T, dtype=np.float64)
    return T[:3, :3].copy(), T[:3, 3].copy()


def compose(
    R_ab: np.ndarray, t_ab: np.ndarray, R_bc: np.ndarray, t_bc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``T_a←c = T_a←b · T_b←c`` as ``(R, t)``."""
    R_ab = np.asarray(R_ab, dtype=np.float64)
    return R_ab @ R_bc, R_ab @ np.asarray(t_bc, dtype=np.float64).reshape(3) + np.reshape(t_ab, 3)


def invert(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_b←a`` from ``T_a←b`` as ``(R, t)``."""
    R = np.asarray(R, dtype=np.float64)
    return R.T, -R.T @ np.asarray(t, dtype=np.float64).reshape(3)


def rotation_error_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle between two orientations, ``2·acos|⟨q₁,q₂⟩|`` in degrees (float64)."""
    a = np.asarray(q1, dtype=np.float64)
    b = np.asarray(q2, dtype=np.float64)
    d = abs(float(np.dot(a / np.linalg.norm(a), b / np.linalg.norm(b))))
    return float(np.degrees(2.0 * np.arccos(min(1.0, d))))


def rotation_error_deg_matrices(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle between two rotation matrices in degrees (same metric as the quaternion form)."""
    return rotation_error_deg(quat_from_matrix(R1), quat_from_matrix(R2))


def translation_error(x1: np.ndarray, x2: np.ndarray) -> float:
    """Euclidean distance between two positions, in the positions' unit."""
    return float(
        np.linalg.norm(np.asarray(x1, dtype=np.float64) - np.asarray(x2, dtype=np.float64))
    )


def centre_shift_px(
    dtheta_x: float, dtheta_y: float, dx_m: float, dy_m: float, depth_m: float, focal_px: float
) -> float:
    """Image displacement (px) of the point on the optical axis at ``depth_m`` (m) while the
    camera turns by the small angles ``dtheta_x``, ``dtheta_y`` (rad, about its own x and y
    axes) and moves by ``dx_m``, ``dy_m`` (m, camera frame).

    From ``Ẋ = −ω × X − v`` at ``X = (0, 0, d)``: ``du = f(−θ_y − x/d)``,
    ``dv = f(θ_x − y/d)``. Rotation and translation combine with their signs, so an
    operator who circles the object while keeping it centred moves it by ~0 px (the
    background smears, the object does not): this is the motion blur that matters for the
    object, integrated over an exposure."""
    du = -dtheta_y - dx_m / depth_m
    dv = dtheta_x - dy_m / depth_m
    return focal_px * math.hypot(du, dv)


def look_at(
    eye: np.ndarray, target: np.ndarray, up: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """``R_world←cam`` for an OpenCV camera at ``eye`` looking at ``target``.

    Camera z points at the target, x to the right, y down (image down is as close to
    −``up`` as the view allows).
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up: pick any right vector
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
        if np.linalg.norm(x) < 1e-9:
            x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a closed polygon (n×3, camera frame, m) to ``z ≥ near``
    (m): what of it lies in front of the camera's near plane, as a k×3 polygon (k = 0
    when none does)."""
    z = poly[:, 2]
    if np.all(z >= near):
        return poly
    if np.all(z < near):
        return poly[:0]
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.asarray(out).reshape(-1, 3)
