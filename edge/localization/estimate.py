"""What a pose estimator says about one frame: the pose, where it came from, and whether
it can be trusted (issue 26: "a confident pose must be right").

``source``:

* ``"map"`` — matched to the object's feature map and solved (PnP-RANSAC + refinement);
* ``"track"`` — the map's 2D–3D correspondences of an earlier frame followed by optical
  flow and re-solved;
* ``"regressor"`` — the image-only regressor's pose (coarse: centimetres, degrees);
* ``"none"`` — no pose at all (``pose`` is ``None``: a textureless frame, the object
  not in view).

``confident`` is true only for a pose its estimator can support: enough inliers, a small
reprojection error and, where a prior exists, agreement with it; a regressor's pose is
never confident. ``pose`` is a :class:`edge.types.CameraPose` (metres; camera centre and
camera→world quaternion) in the estimator's world frame (``frame``: ``"mcs"`` or
``"object"``, as the map's or model's dataset).
"""

from __future__ import annotations

from dataclasses import dataclass

from edge.types import CameraPose

SOURCES = ("map", "track", "regressor", "none")


@dataclass(frozen=True)
class PoseEstimate:
    """One frame's pose estimate (see the module doc).

    ``inliers``: 2D–3D correspondences consistent with the pose (0 for a regressor's);
    ``reprojection_error_px``: RMS of the inliers' reprojection errors in pixels of the
    frame (NaN without correspondences); ``frame``: the pose's world frame.
    """

    pose: CameraPose | None
    source: str
    inliers: int = 0
    reprojection_error_px: float = float("nan")
    confident: bool = False
    frame: str = "mcs"

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")
        if self.pose is None and (self.source != "none" or self.confident):
            raise ValueError("an estimate without a pose has source 'none' and is not confident")

    @classmethod
    def none(cls, frame: str = "mcs") -> PoseEstimate:
        """No pose."""
        return cls(pose=None, source="none", frame=frame)
