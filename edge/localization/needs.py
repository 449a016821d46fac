""" "Collect more here": the viewpoints where the live error of the pose model was large.

While localizing with the marker in view, each frame's true camera pose (the marker's)
is mapped onto the virtual ball of its distance shell exactly as a collection session
maps it (:class:`edge.collection.balls.VirtualBalls`, the ``[collect]`` shells and ball
centre). Where the model's error exceeds ``max_position_mm`` or ``max_rotation_deg`` the
viewpoint is marked, at least ``lambda_chord`` apart from the marks already on that ball
(like λ in collection). The marks are what the next collection session should cover: they
are drawn on the live view's ball and written to a JSON file (:meth:`NeedsMap.save`) with
the camera positions that would cover them (ball frame = MCS, or the object frame with an
object calibration; metres).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from edge.collection.balls import VirtualBalls, shell_key

NEEDS_FORMAT = "watchpose-collect-more/1"


class NeedsMap:
    """Marks on virtual balls where the model needs more training data."""

    def __init__(
        self,
        balls: VirtualBalls,
        max_position_mm: float,
        max_rotation_deg: float,
    ) -> None:
        self.balls = balls
        self.max_position_mm = float(max_position_mm)
        self.max_rotation_deg = float(max_rotation_deg)
        self.marks: list[list[dict[str, Any]]] = [[] for _ in balls.balls]
        self.observed = 0

    def observe(self, position_m: np.ndarray, position_mm: float, rotation_deg: float) -> bool:
        """A frame whose true camera position (ball frame, m) is ``position_m`` had these
        errors; True if its viewpoint was marked "collect more here"."""
        shell, viewpoint, _dist = self.balls.locate(position_m)
        if shell is None:
            return False
        self.observed += 1
        if position_mm <= self.max_position_mm and rotation_deg <= self.max_rotation_deg:
            return False
        ball = self.balls.balls[shell]
        if not ball.passes_lambda(viewpoint):
            return False
        ball.add(viewpoint)
        self.marks[shell].append(
            {
                "viewpoint": [float(v) for v in viewpoint],
                "position_m": [
                    float(v) for v in np.asarray(self.balls.centre) + ball.radius_m * viewpoint
                ],
                "position_error_mm": float(position_mm),
                "rotation_error_deg": float(rotation_deg),
            }
        )
        return True

    @property
    def count(self) -> int:
        return sum(len(m) for m in self.marks)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": NEEDS_FORMAT,
            "units": {"viewpoint": "unit vector, ball frame", "position_m": "metres, ball frame"},
            "ball_centre_m": [float(v) for v in self.balls.centre],
            "thresholds": {
                "position_mm": self.max_position_mm,
                "rotation_deg": self.max_rotation_deg,
            },
            "frames_observed": self.observed,
            "shells": {
                shell_key(b.radius_m): {"radius_m": b.radius_m, "marks": marks}
                for b, marks in zip(self.balls.balls, self.marks)
            },
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path
