"""One ONNX pose model run with onnxruntime on the CPU.

The file must meet the contract of :mod:`edge.localization.contract` (``metadata_props``):
:class:`OnnxPoseModel` refuses any other in one line naming what was expected (the input's
rank or size, a missing output, an unknown unit or frame), before the first frame.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from edge import CameraPose, InputError, Intrinsics
from edge.localization import (
    PoseModelContract,
    crop_resize,
    input_intrinsics,
    normalise,
    parse_contract,
)

log = logging.getLogger("watchpose.onnx_pose")

# A frame whose focal length (after crop/resize, in input pixels) differs from the model's
# training images by more than this share gets one warning: the pose would be biased.
FOCAL_TOLERANCE = 0.02


def _dims(shape: list[Any]) -> list[int | str | None]:
    """onnxruntime's shape: ints, symbolic names (str) or None."""
    return [d if isinstance(d, int | str) else None for d in shape]


class OnnxPoseModel:
    """An ONNX pose model: ``estimate(image)`` → :class:`CameraPose` in the model's frame.

    ``threads`` is onnxruntime's intra-op thread count (1 = one core, the device's budget).
    """

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"pose model {self.path}: no such file")
        if threads < 1:
            raise InputError(f"pose model threads must be ≥ 1, got {threads}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(
                str(self.path), sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own exception types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(
                f"pose model {self.path}: onnxruntime cannot load it: {first}"
            ) from exc
        meta = dict(self.session.get_modelmeta().custom_metadata_map)
        self.contract: PoseModelContract = parse_contract(
            meta,
            [(i.name, _dims(i.shape)) for i in self.session.get_inputs()],
            [(o.name, _dims(o.shape)) for o in self.session.get_outputs()],
            where=f"pose model {self.path}",
        )
        self.threads = int(threads)
        self._checked: set[tuple[int, int, float]] = set()

    @property
    def object_id(self) -> str:
        return self.contract.object_id

    @property
    def frame(self) -> str:
        return self.contract.output.frame

    def prepare(self, images: list[np.ndarray] | np.ndarray) -> np.ndarray:
        """BGR frames → the model's N×3×H×W float32 input."""
        if isinstance(images, np.ndarray) and images.ndim in (2, 3):
            images = [images]
        spec = self.contract.input
        return normalise(np.stack([crop_resize(im, spec) for im in images]), spec)

    def run(self, x: np.ndarray) -> np.ndarray:
        """The raw N×7 output for a prepared batch (position in the output's unit,
        quaternion as the graph gives it)."""
        spec = self.contract
        out = self.session.run([spec.output.name], {spec.input.name: x})[0]
        return np.asarray(out, dtype=np.float64).reshape(-1, 7)

    def predict(self, images: list[np.ndarray] | np.ndarray, batch: int = 16) -> np.ndarray:
        """N×7 poses for BGR frames, quaternions normalised (``w ≥ 0``), positions in the
        output's unit."""
        if isinstance(images, np.ndarray) and images.ndim in (2, 3):
            images = [images]
        outs = [self.run(self.prepare(images[i : i + batch])) for i in range(0, len(images), batch)]
        v = np.concatenate(outs) if outs else np.zeros((0, 7))
        q = v[:, 3:] / np.linalg.norm(v[:, 3:], axis=1, keepdims=True)
        q[q[:, 0] < 0] *= -1
        return np.concatenate([v[:, :3], q], axis=1)

    def estimate(self, image: np.ndarray, intrinsics: Intrinsics | None = None) -> CameraPose:
        """The camera pose (metres, model frame) regressed from one BGR frame; with the
        frame's ``intrinsics`` the camera is checked (once per camera) against the
        model's training camera."""
        if intrinsics is not None:
            self.check_intrinsics(intrinsics)
        return self.contract.pose_from_vector(self.run(self.prepare(image))[0])

    def check_intrinsics(self, intrinsics: Intrinsics) -> float | None:
        """Relative focal-length difference (input pixels) between frames with
        ``intrinsics`` and the training images; warns once per frame size above
        :data:`FOCAL_TOLERANCE` (once per camera). None when the model does not record its intrinsics."""
        trained = self.contract.intrinsics
        if trained is None:
            return None
        mine = input_intrinsics(intrinsics, self.contract.input)
        diff = abs(mine.fx / trained.fx - 1.0)
        key = (*intrinsics.size, round(intrinsics.fx, 3))
        if diff > FOCAL_TOLERANCE and key not in self._checked:
            log.warning(
                "pose model %s: frames of %d×%d px have a focal length %.1f %% off the "
                "training images' (%.1f vs %.1f input px); poses will be biased",
                self.path.name,
                intrinsics.width,
                intrinsics.height,
                100 * diff,
                mine.fx,
                trained.fx,
            )
        self._checked.add(key)
        return diff
