"""Object calibration (paper, end of §3.2): reference points of the object triangulated in
the MCS from two or more views with known marker poses; from them the object frame and
the ball centre.

Each view gives ``T_cam←MCS`` (``R``, ``t`` from the tracker, metres) and the pixel
positions of some reference points. :func:`triangulate_points` undistorts the pixels,
solves every point by linear DLT over all views that see it (SVD of the stacked
``x × (P X) = 0`` rows) and refines it by minimising the reprojection error in pixels
(``scipy.optimize.least_squares``, Levenberg–Marquardt through OpenCV's projection with
distortion).

The object frame (``T_MCS←object``) has its origin at the centroid of the points (or at a
chosen point); with three or more non-collinear points its axes come from them (x towards
a chosen point, z the normal of the plane through origin, x point and a third point,
oriented like MCS +z), else the axes stay the MCS axes. The ball centre defaults to the
object origin. The result is stored as JSON (``watchpose-object-calibration/1``, metres)
and the dataset sink copies it into the manifest.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from edge import geometry
from edge.errors import InputError
from edge.files import read_json, write_text_atomic
from edge.types import CameraPose, Intrinsics

FORMAT = "watchpose-object-calibration/1"


@dataclass
class CalibrationView:
    """One view: ``T_cam←MCS`` (metres), intrinsics, and the pixels of reference points.

    ``points_px`` maps a reference-point name to its (u, v) pixel position in this image
    (distorted, as seen); points not visible in the view are simply absent.
    """

    R: np.ndarray
    t: np.ndarray
    intrinsics: Intrinsics
    points_px: dict[str, tuple[float, float]] = field(default_factory=dict)
    label: str = ""

    def projection(self) -> np.ndarray:
        """The normalised projection matrix ``[R | t]`` (3×4, undistorted image plane)."""
        return np.hstack([np.asarray(self.R, float), np.asarray(self.t, float).reshape(3, 1)])


def _undistort(view: CalibrationView, px: np.ndarray) -> np.ndarray:
    """Pixels → normalised image coordinates (N×2) with the view's K and distortion."""
    pts = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, view.intrinsics.K, view.intrinsics.dist).reshape(-1, 2)


def triangulate_dlt(projections: Sequence[np.ndarray], normalised: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of one point from N ≥ 2 views.

    ``projections`` are 3×4 ``[R | t]``, ``normalised`` N×2 undistorted image coordinates.
    Returns the point (3,) in the frame the projections map from (the MCS).
    """
    rows = []
    for P, (x, y) in zip(projections, np.asarray(normalised, dtype=np.float64)):
        rows.append(x * P[2] - P[0])
        rows.append(y * P[2] - P[1])
    A = np.asarray(rows)
    A /= np.linalg.norm(A, axis=1, keepdims=True)  # equal weight per equation
    _, _, vt = np.linalg.svd(A)
    X = vt[-1]
    if abs(X[3]) < 1e-12:
        raise InputError("triangulation: the point is at infinity (views nearly parallel)")
    return cast("np.ndarray", X[:3] / X[3])


def _reproject(view: CalibrationView, X: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(np.asarray(view.R, dtype=np.float64))
    px, _ = cv2.projectPoints(
        np.asarray(X, dtype=np.float64).reshape(1, 3),
        rvec,
        np.asarray(view.t, dtype=np.float64).reshape(3, 1),
        view.intrinsics.K,
        view.intrinsics.dist,
    )
    return px.reshape(2)


@dataclass(frozen=True)
class TriangulatedPoint:
    """A reference point in the MCS (metres) with its RMS reprojection error (pixels) and
    the smallest angle between its viewing rays (radians; small = poorly conditioned)."""

    name: str
    position_m: np.ndarray
    rms_px: float
    n_views: int
    ray_angle_rad: float


def triangulate_points(
    views: Sequence[CalibrationView], refine: bool = True
) -> list[TriangulatedPoint]:
    """Triangulate every reference point seen in at least two views (MCS, metres)."""
    if len(views) < 2:
        raise InputError(f"object calibration needs at least two views, got {len(views)}")
    names: list[str] = []
    for v in views:
        for n in v.points_px:
            if n not in names:
                names.append(n)
    out = []
    for name in names:
        seen = [v for v in views if name in v.points_px]
        if len(seen) < 2:
            raise InputError(
                f"object calibration: reference point {name!r} is marked in "
                f"{len(seen)} view(s); it needs at least two"
            )
        norm = np.vstack([_undistort(v, np.asarray(v.points_px[name])) for v in seen])
        X = triangulate_dlt([v.projection() for v in seen], norm)
        if refine:
            # imported here: scipy.optimize costs ~0.5 s, and every command imports this
            # module (the processor) while only a calibration needs the solver
            from scipy.optimize import least_squares

            def residuals(
                p: np.ndarray, seen: list[CalibrationView] = seen, name: str = name
            ) -> np.ndarray:
                return np.concatenate(
                    [_reproject(v, p) - np.asarray(v.points_px[name], float) for v in seen]
                )

            X = least_squares(residuals, X, method="lm", xtol=1e-12, ftol=1e-12).x
        res = np.concatenate(
            [_reproject(v, X) - np.asarray(v.points_px[name], float) for v in seen]
        ).reshape(-1, 2)
        centres = [-np.asarray(v.R).T @ np.asarray(v.t).reshape(3) for v in seen]
        rays = [(X - c) / np.linalg.norm(X - c) for c in centres]
        min_angle = min(
            float(np.arccos(np.clip(np.dot(rays[i], rays[j]), -1.0, 1.0)))
            for i in range(len(rays))
            for j in range(i + 1, len(rays))
        )
        depths = [float((np.asarray(v.R) @ X + np.asarray(v.t).reshape(3))[2]) for v in seen]
        if min(depths) <= 0:
            raise InputError(
                f"object calibration: reference point {name!r} triangulates behind a camera; "
                "check that the points are paired correctly between views"
            )
        out.append(
            TriangulatedPoint(
                name=name,
                position_m=X,
                rms_px=float(np.sqrt(np.mean(np.sum(res * res, axis=1)))),
                n_views=len(seen),
                ray_angle_rad=min_angle,
            )
        )
    return out


@dataclass
class ObjectCalibration:
    """The object frame ``T_MCS←object`` (R, t in metres), the reference points in the MCS
    and the ball centre in the MCS."""

    R_mcs_object: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_mcs_object: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ball_centre_mcs: np.ndarray = field(default_factory=lambda: np.zeros(3))
    points: dict[str, np.ndarray] = field(default_factory=dict)
    rms_px: dict[str, float] = field(default_factory=dict)
    n_views: int = 0

    @property
    def ball_centre_object(self) -> np.ndarray:
        """The ball centre in the object frame (metres)."""
        return cast(
            "np.ndarray",
            self.R_mcs_object.T @ (np.asarray(self.ball_centre_mcs) - self.t_mcs_object),
        )

    def to_object(self, pose: CameraPose) -> CameraPose:
        """A camera pose in the MCS expressed in the object frame."""
        R = self.R_mcs_object
        pos = R.T @ (pose.position - self.t_mcs_object)
        Rwc = R.T @ pose.rotation_world_cam()
        return CameraPose(position=pos, quaternion=geometry.quat_from_matrix(Rwc))

    def to_mcs(self, pose: CameraPose) -> CameraPose:
        """A camera pose in the object frame expressed in the MCS (the inverse of
        :meth:`to_object`)."""
        R = self.R_mcs_object
        pos = R @ pose.position + self.t_mcs_object
        Rwc = R @ pose.rotation_world_cam()
        return CameraPose(position=pos, quaternion=geometry.quat_from_matrix(Rwc))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "units": "metres; rvec axis-angle radians",
            "frames": "R_mcs_object, t_mcs_object: T_MCS<-object (X_mcs = R X_obj + t)",
            "R_mcs_object": np.asarray(self.R_mcs_object).tolist(),
            "t_mcs_object": np.asarray(self.t_mcs_object).tolist(),
            "ball_centre_mcs": np.asarray(self.ball_centre_mcs).tolist(),
            "points_mcs": {k: np.asarray(v).tolist() for k, v in self.points.items()},
            "rms_px": dict(self.rms_px),
            "n_views": self.n_views,
        }

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], source: str = "object calibration"
    ) -> ObjectCalibration:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise InputError(f"{source}: not a {FORMAT} document")
        try:
            R = np.asarray(data["R_mcs_object"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(data["t_mcs_object"], dtype=np.float64).reshape(3)
            c = np.asarray(data.get("ball_centre_mcs", t), dtype=np.float64).reshape(3)
            pts = {
                str(k): np.asarray(v, dtype=np.float64).reshape(3)
                for k, v in data.get("points_mcs", {}).items()
            }
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{source}: malformed: {exc}") from exc
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError(f"{source}: R_mcs_object is not a rotation matrix")
        return cls(R, t, c, pts, dict(data.get("rms_px", {})), int(data.get("n_views", 0)))

    def save(self, path: str | Path) -> None:
        """Atomically, through :mod:`edge.files` (a full disk: one ``WriteError``)."""
        write_text_atomic(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> ObjectCalibration:
        data = read_json(path, "object calibration", InputError)
        return cls.from_dict(data, source=f"object calibration {path}")


def object_frame(
    points: dict[str, np.ndarray],
    origin: str | None = None,
    x_point: str | None = None,
    plane_point: str | None = None,
    ball_centre: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(R_MCS←object, t_MCS←object, ball centre in the MCS)`` from reference points.

    Origin: the named point, or the centroid. Axes: with ``x_point`` and ``plane_point``
    (or, by default, when three or more points are given: the first point other than the
    origin for x and the point making the best-conditioned plane for z) x points at
    ``x_point``, z is the plane normal turned towards MCS +z, y = z × x. Otherwise the
    MCS axes. The ball centre is the named point or the origin.
    """
    if not points:
        raise InputError("object frame needs at least one reference point")
    P = {k: np.asarray(v, dtype=np.float64).reshape(3) for k, v in points.items()}
    for name in (origin, x_point, plane_point, ball_centre):
        if name is not None and name not in P:
            raise InputError(
                f"object frame: no reference point named {name!r} (have: {', '.join(P)})"
            )
    o = P[origin] if origin else np.mean(list(P.values()), axis=0)
    R = np.eye(3)
    names = [n for n in P if n != origin]
    if x_point is None and plane_point is None and len(P) >= 3:
        x_point = max(names, key=lambda n: np.linalg.norm(P[n] - o))
        rest = [n for n in names if n != x_point]
        dx = P[x_point] - o
        plane_point = max(rest, key=lambda n: np.linalg.norm(np.cross(dx, P[n] - o)), default=None)
    if x_point is not None and plane_point is not None:
        x = P[x_point] - o
        if np.linalg.norm(x) < 1e-9:
            raise InputError(f"object frame: x point {x_point!r} coincides with the origin")
        x /= np.linalg.norm(x)
        z = np.cross(x, P[plane_point] - o)
        if np.linalg.norm(z) < 1e-6 * np.linalg.norm(P[plane_point] - o) + 1e-12:
            raise InputError("object frame: the reference points are collinear")
        z /= np.linalg.norm(z)
        if z[2] < 0:
            z = -z
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1)
    elif x_point is not None or plane_point is not None:
        raise InputError("object frame: give both x_point and plane_point, or neither")
    c = P[ball_centre] if ball_centre else o
    return R, o, c


def calibrate(
    views: Sequence[CalibrationView],
    origin: str | None = None,
    x_point: str | None = None,
    plane_point: str | None = None,
    ball_centre: str | None = None,
) -> ObjectCalibration:
    """Triangulate the reference points and build the :class:`ObjectCalibration`."""
    tri = triangulate_points(views)
    pts = {p.name: p.position_m for p in tri}
    R, t, c = object_frame(pts, origin, x_point, plane_point, ball_centre)
    return ObjectCalibration(
        R_mcs_object=R,
        t_mcs_object=t,
        ball_centre_mcs=c,
        points=pts,
        rms_px={p.name: p.rms_px for p in tri},
        n_views=len(views),
    )
