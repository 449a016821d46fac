"""Training data in memory: images preprocessed once, labels, what they are and their hash.

Images go through the contract's own preprocessing (:func:`edge.localization.crop_resize`:
centre crop, area resize, channel order) exactly as the ``onnx`` estimator does at run
time, and are kept as uint8; :func:`edge.localization.normalise` turns a batch into the
float input. No torch here.

``sha256`` (the model's ``watchpose.training_data_sha256``) is the SHA-256 of what the
network was trained on, independent of where it came from: for every sample in order, the
preprocessed image bytes (``H×W×3`` uint8, C order) then the label as 7 little-endian
float64 ``[x, y, z (mm), qw, qx, qy, qz]``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from edge import InputError, Intrinsics
from edge.localization import InputSpec, LabelledImages, crop_resize, input_intrinsics


def data_sha256(images: np.ndarray, poses: np.ndarray) -> str:
    """The training-data hash defined in the module doc."""
    h = hashlib.sha256()
    for img, pose in zip(images, poses):
        h.update(np.ascontiguousarray(img, dtype=np.uint8).tobytes())
        h.update(np.asarray(pose, dtype="<f8").tobytes())
    return h.hexdigest()


@dataclass
class TrainData:
    """Preprocessed images (N×H×W×3 uint8, model colour order) and poses (N×7, mm)."""

    images: np.ndarray
    poses: np.ndarray
    object_id: str
    frame: str
    intrinsics: Intrinsics | None = None  # of the model's input images
    rig_names: list[str] = field(default_factory=list)
    sources: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def sha256(self) -> str:
        return data_sha256(self.images, self.poses)

    def subset(self, idx: np.ndarray) -> TrainData:
        return TrainData(
            self.images[idx],
            self.poses[idx],
            self.object_id,
            self.frame,
            self.intrinsics,
            list(self.rig_names),
            list(self.sources),
        )

    def summary(self) -> dict[str, Any]:
        """What the model was trained on: counts, sources, pose ranges (mm), hash."""
        p = self.poses[:, :3]
        centre = p.mean(axis=0)
        dist = np.linalg.norm(p - centre, axis=1)
        return {
            "samples": len(self),
            "object_id": self.object_id,
            "frame": self.frame,
            "sources": self.sources,
            "position_mm": {
                "min": p.min(axis=0).round(1).tolist(),
                "max": p.max(axis=0).round(1).tolist(),
                "mean": centre.round(1).tolist(),
            },
            "distance_from_mean_mm": {"min": float(dist.min()), "max": float(dist.max())},
            "sha256": self.sha256,
        }


def from_arrays(
    images_bgr: Iterable[np.ndarray],
    poses_mm: np.ndarray,
    spec: InputSpec,
    *,
    object_id: str,
    frame: str,
    intrinsics: Intrinsics | None,
    rig_names: Sequence[str] = (),
    source: dict[str, Any] | None = None,
) -> TrainData:
    """Preprocess BGR frames (all of one camera with ``intrinsics``) into :class:`TrainData`."""
    imgs = np.stack([crop_resize(im, spec) for im in images_bgr])
    poses = np.asarray(poses_mm, dtype=np.float64).reshape(-1, 7)
    if len(imgs) != len(poses):
        raise InputError(f"{len(imgs)} images but {len(poses)} poses")
    return TrainData(
        images=imgs,
        poses=poses,
        object_id=object_id,
        frame=frame,
        intrinsics=None if intrinsics is None else input_intrinsics(intrinsics, spec),
        rig_names=list(rig_names),
        sources=[source or {}],
    )


def from_labelled(
    sets: Sequence[LabelledImages], spec: InputSpec, progress: bool = False
) -> TrainData:
    """Load and preprocess labelled sets (:func:`edge.localization.open_labelled`) of one
    object and pose frame into one :class:`TrainData`."""
    from tqdm import tqdm

    if not sets:
        raise InputError("no training data given")
    objects = {s.object_id for s in sets}
    frames = {s.frame for s in sets}
    if len(objects) != 1 or len(frames) != 1:
        raise InputError(
            f"one model is for one object in one pose frame; got objects {sorted(objects)} "
            f"and frames {sorted(frames)}"
        )
    parts = []
    total = sum(len(s) for s in sets)
    with tqdm(total=total, desc="load", unit="img", disable=not progress) as bar:
        for s in sets:

            def images(s: LabelledImages = s) -> Iterator[np.ndarray]:
                for i in range(len(s)):
                    bar.update(1)
                    yield s.load(i)

            parts.append(
                from_arrays(
                    images(),
                    s.poses_mm,
                    spec,
                    object_id=s.object_id,
                    frame=s.frame,
                    intrinsics=s.intrinsics,
                    rig_names=s.rig_names,
                    source={"path": s.source, "kind": s.kind, "samples": len(s)},
                )
            )
    return concat(parts)


def concat(parts: Sequence[TrainData]) -> TrainData:
    """One :class:`TrainData` of several of the same object and frame (the first one's
    intrinsics; a set whose input intrinsics differ by more than 1 % in focal is refused)."""
    first = parts[0]
    for p in parts[1:]:
        if (p.object_id, p.frame) != (first.object_id, first.frame):
            raise InputError("cannot join training data of different objects or frames")
        if (
            first.intrinsics is not None
            and p.intrinsics is not None
            and abs(p.intrinsics.fx / first.intrinsics.fx - 1) > 0.01
        ):
            raise InputError(
                "training sets of different cameras (focal length after resize "
                f"{first.intrinsics.fx:.1f} vs {p.intrinsics.fx:.1f} px)"
            )
    rigs = list(dict.fromkeys(r for p in parts for r in p.rig_names))
    return TrainData(
        images=np.concatenate([p.images for p in parts]),
        poses=np.concatenate([p.poses for p in parts]),
        object_id=first.object_id,
        frame=first.frame,
        intrinsics=first.intrinsics,
        rig_names=rigs,
        sources=[s for p in parts for s in p.sources],
    )
