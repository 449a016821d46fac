"""The simulated person of ``watchpose calibrate-object --from-sim``: clicks the object's
reference points in the sim camera's frames from the ground truth.

:data:`SIM_POINTS` are four points of the object frame: the reference point (ball centre)
and points 0.25 m along the object's x, y and z axes. :class:`ReferenceClicker` clicks all
four in a frame where the marker pose is known, every point lies in front of the camera
(> 5 cm) and projects into the image, and the camera has turned ≥ 25° (seen from the
reference point) from every view clicked before; each click is off by Gaussian noise of
``noise_px`` per axis, as a person's would be. It keeps the true ``T_MCS←object`` (from the
first clicked frame's truth) to check the calibration against.

The sim camera carries one (:class:`plugins.sim.camera.SimCamera` with
``reference_clicks = true``) and so follows :class:`edge.host.interfaces.ReferencePointSource`.
Poses ``T_a←b`` are ``(R, t)`` with ``X_a = R·X_b + t`` (metres); pixels are distorted, in
OpenCV's convention.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from edge import Frame, InputError, geometry

# The reference points clicked by --from-sim, in the object frame (metres): the reference
# point (ball centre) and points along the object's x, y and z axes.
SIM_POINTS = {
    "reference": (0.0, 0.0, 0.0),
    "x_axis": (0.25, 0.0, 0.0),
    "y_axis": (0.0, 0.25, 0.0),
    "top": (0.0, 0.0, 0.25),
}
# (origin, x-axis point, plane point) of the object frame among SIM_POINTS
SIM_FRAME_POINTS = ("reference", "x_axis", "y_axis")
MIN_VIEW_ANGLE_DEG = 25.0  # between clicked views, seen from the reference point
MIN_DEPTH_M = 0.05  # every point this far in front of the camera


def _far_enough(centre: np.ndarray, chosen: list[np.ndarray], min_deg: float) -> bool:
    return all(
        np.degrees(np.arccos(np.clip(np.dot(centre, c), -1.0, 1.0))) >= min_deg for c in chosen
    )


def _truth(frame: Frame) -> dict[str, Any]:
    truth = frame.truth or {}
    if "T_cam_object" not in truth or frame.intrinsics is None:
        raise InputError("--from-sim: the camera gives no object ground truth")
    return truth


class ReferenceClicker:
    """Clicks :data:`SIM_POINTS` in sim frames (see the module docstring); deterministic in
    ``seed``."""

    def __init__(self, noise_px: float = 0.3, seed: int = 0) -> None:
        self.noise_px = float(noise_px)
        self._rng = np.random.default_rng(seed)
        self._dirs: list[np.ndarray] = []
        self._truth: tuple[np.ndarray, np.ndarray] | None = None
        self._X_obj = np.asarray(list(SIM_POINTS.values()), dtype=np.float64)

    def marker_pose(self, frame: Frame) -> tuple[np.ndarray, np.ndarray] | None:
        """The true ``T_cam←MCS`` of the frame's first rig; None without rigs."""
        rigs = _truth(frame).get("rigs") or {}
        if not rigs:
            return None
        g = next(iter(rigs.values()))
        return np.asarray(g["R"]), np.asarray(g["t"])

    def click(self, frame: Frame) -> dict[str, tuple[float, float]] | None:
        """The noisy pixels of every :data:`SIM_POINTS` point, or None if this frame is not
        a view to use (a point hidden behind or outside the image, or too close in angle to
        a view already clicked)."""
        truth = _truth(frame)
        Ro = np.asarray(truth["T_cam_object"]["R"])
        to = np.asarray(truth["T_cam_object"]["t"]).reshape(3)
        X_obj = self._X_obj
        cam_obj = X_obj @ Ro.T + to
        if np.any(cam_obj[:, 2] <= MIN_DEPTH_M):
            return None
        rvec, _ = cv2.Rodrigues(Ro)
        intr = frame.intrinsics
        assert intr is not None  # checked by _truth
        px, _ = cv2.projectPoints(X_obj.reshape(-1, 1, 3), rvec, to.reshape(3, 1), intr.K,
                                  intr.dist)  # fmt: skip
        px = px.reshape(-1, 2)
        w, h = intr.size
        if np.any(px < 0) or np.any(px[:, 0] > w - 1) or np.any(px[:, 1] > h - 1):
            return None
        centre_dir = -Ro.T @ to
        centre_dir /= np.linalg.norm(centre_dir)
        if not _far_enough(centre_dir, self._dirs, MIN_VIEW_ANGLE_DEG):
            return None
        px = px + self._rng.normal(0.0, self.noise_px, px.shape)
        self._dirs.append(centre_dir)
        # truth: T_MCS←object = T_MCS←cam · T_cam←object (from the ground-truth rig pose)
        rigs = truth.get("rigs") or {}
        if rigs and self._truth is None:
            g = next(iter(rigs.values()))
            Rm, tm = geometry.invert(np.asarray(g["R"]), np.asarray(g["t"]))
            self._truth = geometry.compose(Rm, tm, Ro, to)
        return {name: (float(u), float(v)) for name, (u, v) in zip(SIM_POINTS, px, strict=True)}

    def object_frame(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The true ``T_MCS←object`` (from the first clicked frame); None before one."""
        return self._truth
