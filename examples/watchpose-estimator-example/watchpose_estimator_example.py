"""An example third-party pose-estimator plugin for WatchPose Edge: image retrieval.

Install it (``pip install ./examples/watchpose-estimator-example``) and run
``watchpose localize --camera sim --tracker aruco --estimator nearest-view
--set estimator.nearest-view.dataset=DIR``: the host finds it through the ``watchpose``
entry-point group, with no change to WatchPose.

The estimator ``nearest-view`` is the classic baseline that absolute pose regression is
compared against (Sattler et al., "Understanding the Limitations of CNN-based Absolute
Camera Pose Regression", CVPR 2019): every image of a WatchPose dataset becomes a tiny
normalised grey thumbnail, and a frame gets the pose of the dataset view whose thumbnail
correlates best with its own (maximum normalised cross-correlation). The answer is coarse
— it can only be one of the dataset's poses — so it is reported as ``source
"regressor"`` and never ``confident``; a flat frame (no texture: the correlation is
undefined) gets ``source "none"``.

Options (``[estimator.nearest-view]`` or ``--set estimator.nearest-view.KEY=VALUE``):

``dataset``
    a WatchPose dataset folder (``watchpose collect --out DIR``); required.
``size``
    the thumbnail width in pixels (default 32); the height follows the dataset images'
    aspect ratio.

Only public names are used: :mod:`edge` and :mod:`edge.dataset`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge import (
    CameraPose,
    ConfigError,
    Frame,
    InputError,
    ObjectInfo,
    PoseEstimate,
    Registration,
    hookimpl,
)
from edge.dataset import Dataset

NAME = "nearest-view"

#: A thumbnail whose zero-mean grey values (0–1 scale) have an L2 norm below this is flat.
FLAT_NORM = 1e-3


def _grey(image: np.ndarray) -> np.ndarray:
    """``image`` (uint8 grey H×W, BGR H×W×3 or BGRA H×W×4) as one grey channel, uint8."""
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    if image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return np.ascontiguousarray(image[:, :, 0])


def _centre_crop(grey: np.ndarray, aspect: float) -> np.ndarray:
    """The largest centred part of ``grey`` with width / height = ``aspect``."""
    h, w = grey.shape[:2]
    if w > aspect * h + 0.5:  # too wide: cut the sides
        cw = max(1, round(aspect * h))
        x0 = (w - cw) // 2
        return grey[:, x0 : x0 + cw]
    if h > w / aspect + 0.5:  # too tall: cut top and bottom
        ch = max(1, round(w / aspect))
        y0 = (h - ch) // 2
        return grey[y0 : y0 + ch, :]
    return grey


def thumbnail(image: np.ndarray, width: int, height: int) -> np.ndarray | None:
    """The normalised grey thumbnail of ``image`` as a flat float32 vector.

    The image is made grey, centre-cropped to ``width / height``, resized with area
    interpolation to ``width`` × ``height`` pixels, scaled to 0–1, then given zero mean
    and unit L2 norm, so that the dot product of two thumbnails is their normalised
    cross-correlation (in [−1, 1]). None when the image is flat (no texture: the norm
    after removing the mean is below :data:`FLAT_NORM`), where NCC is undefined.
    """
    grey = _centre_crop(_grey(image), width / height)
    small = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
    v = small.astype(np.float32).ravel() / 255.0
    v -= v.mean()
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm < FLAT_NORM:
        return None
    return v / norm


class NearestViewEstimator:
    """Image retrieval over one WatchPose dataset (follows :class:`edge.PoseEstimator`).

    Built by ``factory(ctx, dataset=..., size=...)``; reads every image of ``dataset``
    once at construction. Its one object is the dataset's object id; its poses are the
    dataset's labels — camera centre in metres and camera→world quaternion (w, x, y, z),
    in the dataset's pose frame (``"mcs"`` or ``"object"``, ``docs/conventions.md``).
    """

    def __init__(self, ctx: Any, dataset: str = "", size: int = 32) -> None:
        """Read the dataset at ``dataset`` (a folder) and make a ``size``-pixel-wide
        thumbnail of each of its images. :class:`edge.ConfigError` (one line) when
        ``dataset`` is not given, is not a dataset or holds no usable sample, or when
        ``size`` is below 4 px."""
        if not dataset:
            raise ConfigError(
                f"estimator.{NAME}.dataset is required: a WatchPose dataset folder "
                f"(e.g. --set estimator.{NAME}.dataset=runs/demo/dataset)"
            )
        if size < 4:
            raise ConfigError(f"estimator.{NAME}.size must be at least 4 px, got {size}")
        path = Path(dataset)
        if not path.is_dir():
            raise ConfigError(f"estimator.{NAME}.dataset must be a dataset folder, got {dataset!r}")
        try:
            ds = Dataset.open(path)
        except InputError as exc:
            raise ConfigError(f"estimator.{NAME}.dataset {dataset!r}: {exc}") from exc
        if len(ds) == 0:
            raise ConfigError(f"estimator.{NAME}.dataset {dataset!r} holds no samples")

        self.dataset_path = path
        self.object_id: str = ds.object_id or path.name
        first = ds.load_image(0)
        h0, w0 = first.shape[:2]
        #: Thumbnail size in pixels (width, height): ``size`` wide, the images' aspect.
        self.thumb_size: tuple[int, int] = (size, max(1, round(size * h0 / w0)))

        vectors: list[np.ndarray] = []
        poses: list[CameraPose] = []
        frames: set[str] = set()
        for i in range(len(ds)):
            record = ds[i]
            try:
                image = first if i == 0 else ds.load_image(i)
            except InputError as exc:
                raise ConfigError(f"estimator.{NAME}.dataset: {exc}") from exc
            v = thumbnail(image, *self.thumb_size)
            if v is None:  # a flat training image matches nothing
                continue
            vectors.append(v)
            poses.append(record.sample.pose)
            frames.add(record.sample.pose_frame)
        if not vectors:
            raise ConfigError(
                f"estimator.{NAME}.dataset {dataset!r}: every image is flat (no texture)"
            )
        if len(frames) != 1:
            raise ConfigError(
                f"estimator.{NAME}.dataset {dataset!r} mixes pose frames {sorted(frames)}"
            )
        #: N × (width·height) thumbnails, one row per kept dataset image.
        self.thumbnails: np.ndarray = np.stack(vectors)
        #: The dataset's poses (metres, camera→world quaternion), row by row.
        self.poses: list[CameraPose] = poses
        rig = ds.rig
        self.info = ObjectInfo(
            object_id=self.object_id,
            frame=frames.pop(),
            rigs=(rig.name,) if rig is not None else (),
            object_calibration=ds.object_calibration,
            rig=rig.to_dict() if rig is not None else None,
            source=f"dataset {path}",
        )

    def objects(self) -> list[str]:
        """The dataset's object id (one object)."""
        return [self.object_id]

    def object_info(self, object_id: str) -> ObjectInfo:
        """The dataset's pose frame, its rig's name and dict, its object calibration."""
        if object_id != self.object_id:
            raise KeyError(f"{NAME} localizes {self.object_id!r}, not {object_id!r}")
        return self.info

    def select_for_rig(self, rig_name: str | None) -> str:
        """Always the dataset's object (there is only one)."""
        return self.object_id

    def best(self, frame: Frame) -> tuple[int, float] | None:
        """Row of the most similar dataset view and its NCC in [−1, 1]; None when flat."""
        v = thumbnail(frame.image, *self.thumb_size)
        if v is None:
            return None
        scores = self.thumbnails @ v
        i = int(np.argmax(scores))
        return i, float(scores[i])

    def estimate(self, frame: Frame, object_id: str) -> PoseEstimate:
        """The pose of the dataset view most like ``frame`` (metres, in the dataset's
        pose frame), as a coarse ``"regressor"`` estimate that is never confident;
        ``source "none"`` (pose None) for a flat frame. Never raises for a frame."""
        try:
            found = self.best(frame)
        except (cv2.error, ValueError, IndexError):  # an image it cannot read
            found = None
        if found is None:
            return PoseEstimate(None, "none", 0, float("nan"), False)
        return PoseEstimate(self.poses[found[0]], "regressor", 0, float("nan"), False)

    def close(self) -> None:
        """Nothing to release (safe to call twice)."""


@hookimpl
def watchpose_register_estimators() -> list[Registration]:
    return [
        Registration(
            NAME,
            NearestViewEstimator,
            "example plugin: image retrieval, the pose of the most similar dataset view",
        )
    ]
