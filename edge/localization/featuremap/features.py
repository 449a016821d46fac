"""Local features of one image: OpenCV ORB (binary, Hamming) or SIFT (float, L2).

Keypoints are returned as pixel coordinates of the image they were detected in (OpenCV's
convention, pixel (0, 0) centre at (0, 0)), float64; descriptors as uint8 rows (ORB: 32
bytes; SIFT: 128 values, OpenCV's SIFT descriptors are already in 0…255 and are stored
rounded to uint8, which keeps the map small and matches as well).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FEATURE_TYPES = ("orb", "sift")


@dataclass(frozen=True)
class FeatureParams:
    """What the detector was asked for (stored in the map manifest).

    ``kind``: ``"orb"`` or ``"sift"``; ``max_features``: keypoints per image;
    ``orb_fast_threshold``: ORB's FAST threshold (grey levels; lower finds corners on the
    simulator's smooth paint); ``orb_levels`` / ``orb_scale``: ORB's pyramid.
    """

    kind: str = "orb"
    max_features: int = 3000
    orb_fast_threshold: int = 5
    orb_levels: int = 8
    orb_scale: float = 1.2

    def __post_init__(self) -> None:
        if self.kind not in FEATURE_TYPES:
            raise ValueError(f"feature type must be one of {FEATURE_TYPES}, got {self.kind!r}")

    @property
    def norm(self) -> int:
        """The OpenCV norm of the descriptors (``cv2.NORM_HAMMING`` or ``cv2.NORM_L2``)."""
        return cv2.NORM_HAMMING if self.kind == "orb" else cv2.NORM_L2

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "max_features": self.max_features,
            "orb_fast_threshold": self.orb_fast_threshold,
            "orb_levels": self.orb_levels,
            "orb_scale": self.orb_scale,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> FeatureParams:
        return cls(
            kind=str(data["kind"]),
            max_features=int(data["max_features"]),  # type: ignore[call-overload]
            orb_fast_threshold=int(data.get("orb_fast_threshold", 5)),  # type: ignore[call-overload]
            orb_levels=int(data.get("orb_levels", 8)),  # type: ignore[call-overload]
            orb_scale=float(data.get("orb_scale", 1.2)),  # type: ignore[arg-type]
        )


def make_detector(params: FeatureParams) -> cv2.Feature2D:
    """The OpenCV detector+descriptor for ``params`` (create once, reuse per frame)."""
    if params.kind == "orb":
        orb: cv2.Feature2D = cv2.ORB_create(  # type: ignore[attr-defined]
            nfeatures=params.max_features,
            scaleFactor=params.orb_scale,
            nlevels=params.orb_levels,
            fastThreshold=params.orb_fast_threshold,
        )
        return orb
    # contrastThreshold 0.01 (OpenCV: 0.04): the default finds ~7 keypoints per image on
    # the simulator's smooth paint (336 map points from 48 views, measured)
    sift: cv2.Feature2D = cv2.SIFT_create(nfeatures=params.max_features, contrastThreshold=0.01)  # type: ignore[attr-defined]
    return sift


def to_gray(image: np.ndarray) -> np.ndarray:
    """A uint8 grey image from BGR or grey."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def detect(
    detector: cv2.Feature2D, image: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xy_px (N×2 float64), descriptors (N×D uint8), scale (N float64))`` of one image
    (BGR or grey). ``scale`` is the keypoint's pyramid scale relative to the full image
    (ORB: ``scaleFactor ** octave``; SIFT: ``size / 4``, at least 1): its position is
    about that many pixels uncertain, which weights it in bundle adjustment."""
    kps, desc = detector.detectAndCompute(to_gray(image), mask)
    if desc is None or not kps:
        d = 32 if isinstance(detector, cv2.ORB) else 128
        return np.zeros((0, 2)), np.zeros((0, d), np.uint8), np.zeros(0)
    xy = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    if isinstance(detector, cv2.ORB):
        scale = float(detector.getScaleFactor()) ** np.array(
            [k.octave for k in kps], dtype=np.float64
        )
    else:
        scale = np.maximum(np.array([k.size for k in kps], dtype=np.float64) / 4.0, 1.0)
    if desc.dtype != np.uint8:
        desc = np.clip(np.rint(desc), 0, 255).astype(np.uint8)
    return xy, desc, scale
