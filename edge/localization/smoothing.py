"""Temporal smoothing of regressed camera poses (optional in ``watchpose localize``).

A per-frame pose regressor jitters from frame to frame; a handheld camera moves smoothly.
:class:`PoseSmoother` is a first-order low-pass filter on the frame clock: with time
constant ``tau`` (s) each new pose pulls the estimate by ``α = 1 − exp(−Δt/τ)`` —
linearly for the position, by normalised linear interpolation (the quaternion sign
aligned first) for the orientation, which equals slerp to second order for the small steps
between frames. A jump larger than ``reset_m`` or ``reset_deg`` (the camera was switched to
another view, or the model switched objects) restarts the filter instead of dragging the
estimate across.
"""

from __future__ import annotations

import math

import numpy as np

from edge.geometry import canonical_quat, rotation_error_deg
from edge.types import CameraPose


class PoseSmoother:
    """Exponential smoothing of :class:`CameraPose` in time (``tau_s`` > 0 seconds)."""

    def __init__(self, tau_s: float, reset_m: float = 0.5, reset_deg: float = 45.0) -> None:
        if tau_s <= 0:
            raise ValueError(f"smoothing time constant must be > 0 s, got {tau_s}")
        self.tau_s = float(tau_s)
        self.reset_m = float(reset_m)
        self.reset_deg = float(reset_deg)
        self._pose: CameraPose | None = None
        self._t_ns: int | None = None

    def reset(self) -> None:
        self._pose = None
        self._t_ns = None

    def update(self, pose: CameraPose, t_ns: int) -> CameraPose:
        """The smoothed pose after ``pose`` observed at ``t_ns`` (ns, frame clock)."""
        prev, t_prev = self._pose, self._t_ns
        self._t_ns = int(t_ns)
        if prev is None or t_prev is None or t_ns <= t_prev:
            self._pose = pose
            return pose
        jump_m = float(np.linalg.norm(pose.position - prev.position))
        if (
            jump_m > self.reset_m
            or rotation_error_deg(pose.quaternion, prev.quaternion) > self.reset_deg
        ):
            self._pose = pose
            return pose
        a = 1.0 - math.exp(-(t_ns - t_prev) * 1e-9 / self.tau_s)
        q = np.asarray(pose.quaternion, dtype=np.float64)
        if float(np.dot(q, prev.quaternion)) < 0:
            q = -q
        out = CameraPose(
            position=prev.position + a * (pose.position - prev.position),
            quaternion=canonical_quat(prev.quaternion + a * (q - prev.quaternion)),
        )
        self._pose = out
        return out
