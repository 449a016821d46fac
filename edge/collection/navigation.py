"""The navigation hint: where on the current ball the operator should go next.

The hint is the uncovered target direction nearest (great circle) to the current
viewpoint on the current shell's ball. It is returned as :class:`edge.types.NavigationHint`
in the ball's frame (MCS axes, or the object frame once calibrated): ``direction`` is the
unit target, ``position_m`` = centre + radius · direction (metres), ``angle_rad`` the
great-circle angle still to travel.
"""

from __future__ import annotations

import math

import numpy as np

from edge.collection.balls import Ball
from edge.types import NavigationHint


def nearest_uncovered(
    ball: Ball, viewpoint: np.ndarray, skip: np.ndarray | None = None
) -> tuple[int, float] | None:
    """``(target index, great-circle angle in radians)`` of the uncovered target nearest
    to ``viewpoint``, or None when every target is covered.

    Targets closer than λ to a kept viewpoint are skipped while any other uncovered
    target remains: the λ gate would refuse a frame taken there, so an operator sent to
    one would wait forever."""
    if ball.n_covered >= len(ball.targets):
        return None
    scores = ball.targets @ np.asarray(viewpoint, dtype=np.float64)
    open_ = ~ball.covered & ~ball.blocked
    if skip is not None:
        open_ &= ~skip
    if not open_.any():
        open_ = ~ball.covered
    scores[~open_] = -np.inf
    i = int(np.argmax(scores))
    return i, math.acos(max(-1.0, min(1.0, float(scores[i]))))


def navigation_hint(
    ball: Ball, viewpoint: np.ndarray, centre: np.ndarray, skip: np.ndarray | None = None
) -> NavigationHint | None:
    """The hint for an operator at ``viewpoint`` on ``ball`` (None when the ball is full).

    ``skip`` (bool per target) marks targets given up as unreachable; they are offered only
    when nothing else is left."""
    found = nearest_uncovered(ball, viewpoint, skip)
    if found is None:
        return None
    i, angle = found
    direction = ball.targets[i].copy()
    return NavigationHint(
        shell_m=ball.radius_m,
        direction=direction,
        position_m=np.asarray(centre, dtype=np.float64).reshape(3) + ball.radius_m * direction,
        angle_rad=angle,
        coverage=ball.coverage,
    )


def tangent_towards(viewpoint: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Unit tangent at ``viewpoint`` along the great circle to ``target`` (zeros if equal
    or antipodal) — the direction to move on the ball."""
    v = np.asarray(viewpoint, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64) - float(np.dot(target, v)) * v
    n = float(np.linalg.norm(t))
    return t / n if n > 1e-12 else np.zeros(3)
