"""Data types that travel through the frame loop.

Conventions (fixed by the design, see ``docs/conventions.md``):

* Camera frame is OpenCV's: x right, y down, z forward.
* Marker coordinate system (MCS): origin at the rig (Nestmarker) centre, z out of the
  marker face, x to the right and y up when the marker is read upright; corners ordered
  top-left, top-right, bottom-right, bottom-left as ``cv2.aruco`` and
  ``SOLVEPNP_IPPE_SQUARE`` expect.
* ``T_cam←marker`` is what ``solvePnP`` returns: ``X_cam = R @ X_marker + t``.
* Lengths are metres, angles radians, times integer nanoseconds of the source's monotonic
  clock.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge import geometry


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one image stream.

    ``K`` is the 3×3 camera matrix in pixels, ``dist`` the OpenCV distortion coefficients
    (k1, k2, p1, p2[, k3, ...]), ``size`` the image size ``(width, height)`` in pixels that
    ``K`` refers to.
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        """Ideal pinhole with square pixels, principal point at the image centre."""
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2.0)
        K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0, 0, 1.0]])
        return cls(K=K, dist=np.zeros(5), size=(width, height))

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera seen at another resolution (pixel-centre convention of OpenCV).

        A pixel centre ``u`` maps to ``(u + 0.5) * s - 0.5``, so ``cx`` scales the same way;
        distortion coefficients are resolution independent.
        """
        sx = width / self.size[0]
        sy = height / self.size[1]
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Intrinsics(K=K, dist=self.dist.copy(), size=(width, height))

    def to_dict(self) -> dict[str, Any]:
        return {
            "units": "pixels",
            "model": "opencv-pinhole",
            "width": self.size[0],
            "height": self.size[1],
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Intrinsics:
        try:
            return cls(
                K=data["K"], dist=data.get("dist", [0.0] * 5), size=(data["width"], data["height"])
            )
        except (KeyError, ValueError, TypeError) as exc:
            raise ValueError(
                f"intrinsics need keys K (3x3), width, height and optional dist: {exc}"
            ) from exc

    @classmethod
    def load(cls, path: str | Path) -> Intrinsics:
        """Read intrinsics from JSON (this project's format) or OpenCV YAML/XML storage."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such file")
        if path.suffix.lower() in {".yml", ".yaml", ".xml"}:
            import cv2

            try:
                fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            except cv2.error as exc:
                raise ValueError(f"{path}: not an OpenCV FileStorage file: {exc.err}") from None
            if not fs.isOpened():
                raise ValueError(f"{path}: cannot open as OpenCV FileStorage")
            K = fs.getNode("camera_matrix").mat()
            dist = fs.getNode("distortion_coefficients").mat()
            w = int(fs.getNode("image_width").real())
            h = int(fs.getNode("image_height").real())
            fs.release()
            if K is None:
                raise ValueError(f"{path}: no camera_matrix node")
            return cls(K=K, dist=dist if dist is not None else np.zeros(5), size=(w, h))
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: cannot read intrinsics JSON: {exc}") from exc
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")


@dataclass
class Frame:
    """One image from a camera backend.

    ``image`` is uint8, H×W (grey) or H×W×3 (BGR). ``t_ns`` is the source's monotonic
    timestamp of the middle of the exposure in nanoseconds. ``truth`` carries ground truth
    where the source knows it (the simulator): keys documented by that source.
    """

    image: np.ndarray
    t_ns: int
    intrinsics: Intrinsics | None
    source: str
    index: int
    exposure_s: float | None = None
    truth: dict[str, Any] | None = None
    # the file the image was read from, when it was one (a replayed image folder)
    image_name: str | None = None

    @property
    def gray(self) -> np.ndarray:
        """The image as one grey channel (computed once, cached)."""
        cached = self.__dict__.get("_gray")
        if cached is None:
            import cv2

            img = self.image
            cached = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            self.__dict__["_gray"] = cached
        return cached


@dataclass
class MarkerObservation:
    """One marker element seen in one frame.

    ``corners`` are the element's outer corners in pixels (4×2, TL, TR, BR, BL in the
    marker's own upright reading). ``R``, ``t`` are ``T_cam←element`` (metres).
    ``reprojection_error`` is the RMS corner reprojection error in pixels; ``reliability``
    is in [0, 1] (1 = sure) and is what collection gates threshold.
    """

    marker_id: int | str
    element: str
    corners: np.ndarray
    R: np.ndarray
    t: np.ndarray
    reprojection_error: float
    reliability: float
    tracker: str
    family: str = ""

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.t))


@dataclass
class RigPose:
    """``T_cam←MCS`` of a whole marker rig, solved from every visible element jointly.

    Uncertainty (from one Gauss–Newton covariance over every element's corners with the
    trackers' corner-noise model, :func:`edge.markers.pose.pose_covariance`):
    ``rotation_std_deg`` (degrees, the least determined axis), ``position_std_pct`` (the
    camera centre's RMS error in % of its distance) and ``covariance`` (6×6, float64, in
    the parametrisation ``[ω (rad, camera frame, left-applied), t (m)]`` of ``T_cam←MCS``;
    a bundle adjustment weighs the label by its inverse)."""

    rig: str
    R: np.ndarray
    t: np.ndarray
    reprojection_error: float
    reliability: float
    elements: tuple[str, ...]
    tracker: str
    # the rotation's standard deviation (degrees) along its least determined axis, from
    # the corners' noise model (edge.markers.pose.rotation_std_deg); nan = not computed
    rotation_std_deg: float = math.nan
    # the camera position's σ in % of its distance from the MCS origin: the RMS length of
    # the camera-centre error, 100·√trace(Σ_C)/|C| (edge.markers.pose.position_std_pct),
    # from the same covariance; nan = not computed
    position_std_pct: float = math.nan
    # the 6×6 Gauss–Newton covariance (float64) of the pose behind both σ's
    # (edge.markers.pose.pose_covariance): rows/columns [ω_x, ω_y, ω_z, t_x, t_y, t_z],
    # ω a small rotation vector (rad) applied on the left in the camera frame
    # (R ← exp([ω]×)·R) and t the translation (m, camera frame) of T_cam←MCS = (R, t);
    # edge.markers.pose.camera_centre_covariance maps it onto the camera centre in the
    # MCS. None = not computed
    covariance: np.ndarray | None = None

    def camera_pose(self) -> CameraPose:
        return CameraPose.from_cam_marker(self.R, self.t)


@dataclass
class Tracking:
    """What the trackers made of one frame: every element seen, and the rig pose if any."""

    observations: list[MarkerObservation] = field(default_factory=list)
    rig_pose: RigPose | None = None

    @property
    def tracked(self) -> bool:
        return self.rig_pose is not None


@dataclass(frozen=True)
class CameraPose:
    """Camera pose in the MCS (or object frame): the paper's 7-D ``p = [x, q]``.

    ``position`` = ``−Rᵀt`` in metres; ``quaternion`` = quaternion of ``Rᵀ``
    (camera-to-world rotation), scalar first ``(w, x, y, z)`` with ``w ≥ 0``.
    """

    position: np.ndarray
    quaternion: np.ndarray

    @classmethod
    def from_cam_marker(cls, R: np.ndarray, t: np.ndarray) -> CameraPose:
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(3)
        return cls(position=-R.T @ t, quaternion=geometry.quat_from_matrix(R.T))

    def rotation_world_cam(self) -> np.ndarray:
        """``R_world←cam`` (3×3)."""
        return geometry.matrix_from_quat(self.quaternion)

    def as_cam_marker(self) -> tuple[np.ndarray, np.ndarray]:
        """Back to ``T_cam←marker`` ``(R, t)``."""
        Rwc = self.rotation_world_cam()
        return Rwc.T, -Rwc.T @ self.position

    def as_vector(self, unit: str = "mm") -> np.ndarray:
        """The 7-vector ``[x, y, z, qw, qx, qy, qz]`` with the position in ``unit``."""
        scale = {"m": 1.0, "mm": 1000.0}[unit]
        return np.concatenate([self.position * scale, self.quaternion])


POSE_SOURCES = ("map", "track", "regressor", "none")


@dataclass(frozen=True)
class PoseEstimate:
    """A pose estimator's answer for one frame (:class:`edge.host.interfaces.PoseEstimator`).

    ``pose`` is the camera pose in the object's model frame (``ObjectInfo.frame``: MCS or
    object frame), metres; None when the estimator has none (``source == "none"``).
    ``source`` says how it was made: ``"map"`` (matched to the object's feature map),
    ``"track"`` (followed from the previous frame), ``"regressor"`` (an image-only pose
    regressor, coarse), ``"none"``. ``inliers`` are the 2D–3D correspondences that support
    it (0 for a regressor) and ``reprojection_error_px`` their RMS error in pixels.
    ``confident`` is the estimator's promise that the pose is right to its stated accuracy
    (a regressor never makes it: it cannot check its own pose).
    """

    pose: CameraPose | None
    source: str = "none"
    inliers: int = 0
    reprojection_error_px: float = math.nan
    confident: bool = False

    def __post_init__(self) -> None:
        if self.source not in POSE_SOURCES:
            raise ValueError(
                f"PoseEstimate.source must be one of {POSE_SOURCES}, got {self.source!r}"
            )
        if (self.pose is None) != (self.source == "none"):
            raise ValueError("PoseEstimate: a pose needs a source, and source 'none' no pose")
        if self.pose is None and self.confident:
            raise ValueError("PoseEstimate: no pose cannot be confident")

    @classmethod
    def none(cls) -> PoseEstimate:
        """No pose (a textureless frame, the object not in view)."""
        return cls(pose=None, source="none")


@dataclass(frozen=True)
class ObjectInfo:
    """What an estimator knows of one object it localizes: the pose frame its estimates
    are in (``"mcs"`` or ``"object"``), the marker rigs that mark the object (rig names:
    a session switches to this object when one is tracked; a tracked rig not among them
    means another object is in view), the object calibration (``ObjectCalibration``
    dict; needed to bring object-frame estimates into the MCS), the rig itself (``Rig``
    dict, to draw the marker's box when the session has no rig) and where all this came
    from (a model card's path, for messages)."""

    object_id: str
    frame: str = "mcs"
    rigs: tuple[str, ...] = ()
    object_calibration: dict[str, Any] | None = None
    rig: dict[str, Any] | None = None
    source: str = ""


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading in the camera frame (x right, y down, z forward).

    ``gyro`` in rad/s, ``accel`` specific force in m/s² (gravity included, as an
    accelerometer measures it), ``t_ns`` on the source's monotonic clock.
    """

    t_ns: int
    gyro: np.ndarray
    accel: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class NavigationHint:
    """Where the live view asks the operator to go next.

    ``shell_m`` is the ball radius (distance shell), ``direction`` the unit viewpoint (in
    the ball's frame, MCS axes) of the nearest uncovered target, ``position_m`` the camera
    position that would cover it (ball centre + shell · direction, metres, MCS),
    ``angle_rad`` the great-circle angle from the current viewpoint to the target.
    """

    shell_m: float
    direction: np.ndarray
    position_m: np.ndarray
    angle_rad: float
    coverage: float


@dataclass(frozen=True)
class Alert:
    """A condition the operator should see (too fast, lost tracking, disk nearly full …)."""

    code: str
    message: str
    t_ns: int
    severity: str = "warning"  # "info" | "warning" | "error"


@dataclass
class Sample:
    """One kept training sample: an image and its 7-D camera pose, with why it was kept.

    ``pose`` is the camera pose in ``pose_frame`` ("mcs" or "object"), metres inside the
    code (the dataset writer converts to its declared unit). ``viewpoint`` is the unit
    direction from the ball centre to the camera on the shell of radius ``shell_m``.
    """

    frame_index: int
    t_ns: int
    pose: CameraPose
    pose_frame: str = "mcs"
    shell_m: float | None = None
    viewpoint: np.ndarray | None = None
    tracker: str = ""
    elements: tuple[str, ...] = ()
    reprojection_error: float = float("nan")
    reliability: float = float("nan")
    blur: float | None = None
    motion: dict[str, float] = field(default_factory=dict)
    index: int = -1  # assigned by the dataset writer
