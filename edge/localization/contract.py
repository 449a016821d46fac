"""The ONNX pose-model contract (``docs/conventions.md``, "ONNX pose models"), both sides.

A pose model is an ONNX file whose ``metadata_props`` say how to feed it and how to read
it, so that any tool can run it without this project's code:

* ``watchpose.format`` = ``watchpose-pose-model/1``;
* ``watchpose.input`` = JSON ``{"name", "layout": "NCHW", "width", "height",
  "color": "RGB"|"BGR", "scale", "mean": [3], "std": [3], "crop": "none"|"centre"}``: the
  frame is centre-cropped to the input's aspect ratio when ``crop`` is ``centre``, resized
  with area interpolation, then ``(pixel·scale − mean)/std`` per channel;
* ``watchpose.output`` = JSON ``{"name", "vector": ["x","y","z","qw","qx","qy","qz"],
  "position_unit": "mm"|"m", "frame": "object"|"mcs", "orientation": "camera-to-world"}``:
  the dataset's 7-D pose (quaternion normalised by the consumer);
* ``watchpose.object``, ``watchpose.intrinsics`` (``Intrinsics.to_dict()`` of the training
  images after crop/resize), ``watchpose.training_data_sha256``, ``watchpose.command``.

This project adds one optional key: ``watchpose.training_mean_pose`` (JSON 7-vector in the
output's unit: the trivial baseline that :mod:`edge.localization.evaluation` compares with).

:func:`parse_contract` reads the metadata and checks it against the graph's declared input
and output shapes; every refusal is one line naming what was expected. :func:`crop_resize`
and :func:`normalise` are the preprocessing, shared by training (``models/``) and inference
(the ``onnx`` estimator plugin) so the two can never drift apart.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, TypeVar, get_type_hints

import cv2
import numpy as np

from edge.errors import InputError
from edge.types import Intrinsics

if TYPE_CHECKING:
    from edge.types import CameraPose

FORMAT = "watchpose-pose-model/1"
KEY_FORMAT = "watchpose.format"
KEY_INPUT = "watchpose.input"
KEY_OUTPUT = "watchpose.output"
KEY_OBJECT = "watchpose.object"
KEY_INTRINSICS = "watchpose.intrinsics"
KEY_DATA_SHA256 = "watchpose.training_data_sha256"
KEY_COMMAND = "watchpose.command"
KEY_MEAN_POSE = "watchpose.training_mean_pose"
REQUIRED_KEYS = (KEY_FORMAT, KEY_INPUT, KEY_OUTPUT, KEY_OBJECT)
POSE_VECTOR = ("x", "y", "z", "qw", "qx", "qy", "qz")
POSITION_UNITS = {"mm": 1000.0, "m": 1.0}  # units per metre
FRAMES = ("object", "mcs")
COLORS = ("RGB", "BGR")
CROPS = ("none", "centre")


@dataclass(frozen=True)
class InputSpec:
    """How a frame becomes the model's input tensor (``1×3×height×width`` float32)."""

    name: str = "image"
    width: int = 224
    height: int = 126
    color: str = "RGB"
    scale: float = 1.0 / 255.0
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.5, 0.5, 0.5)
    crop: str = "centre"
    layout: str = "NCHW"

    def to_json(self) -> str:
        return _spec_json(self)

    @classmethod
    def from_json(cls, text: str, where: str = "model") -> InputSpec:
        # a key a model's metadata lacks means the contract's neutral value, not our default
        absent = {"color": "RGB", "scale": 1.0, "mean": (0.0, 0.0, 0.0),
                  "std": (1.0, 1.0, 1.0), "crop": "none", "layout": "NCHW"}  # fmt: skip
        needs = "name, width, height (and color, scale, mean[3], std[3], crop)"
        return _spec_from_json(cls, text, KEY_INPUT, where, absent, needs)

    def check(self, where: str = "model") -> None:
        """Raise one :class:`InputError` for the first value outside the contract."""
        if self.layout != "NCHW":
            raise InputError(f"{where}: input layout {self.layout!r}; expected 'NCHW'")
        if self.color not in COLORS:
            raise InputError(f"{where}: input color {self.color!r}; expected one of {COLORS}")
        if self.crop not in CROPS:
            raise InputError(f"{where}: input crop {self.crop!r}; expected one of {CROPS}")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise InputError(f"{where}: input mean and std need 3 values each, std > 0")
        if self.width < 8 or self.height < 8:
            raise InputError(f"{where}: input size {self.width}×{self.height} is below 8×8 px")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (1, 3, self.height, self.width)


@dataclass(frozen=True)
class OutputSpec:
    """What the model's output vector means (the dataset's 7-D pose)."""

    name: str = "pose"
    position_unit: str = "mm"
    frame: str = "mcs"
    vector: tuple[str, ...] = POSE_VECTOR
    orientation: str = "camera-to-world"

    def to_json(self) -> str:
        return _spec_json(self)

    @classmethod
    def from_json(cls, text: str, where: str = "model") -> OutputSpec:
        needs = "name, vector, position_unit, frame and orientation"
        return _spec_from_json(cls, text, KEY_OUTPUT, where, {}, needs)

    def check(self, where: str = "model") -> None:
        if self.position_unit not in POSITION_UNITS:
            raise InputError(
                f"{where}: unknown position unit {self.position_unit!r}; expected 'mm' or 'm'"
            )
        if self.frame not in FRAMES:
            raise InputError(f"{where}: unknown pose frame {self.frame!r}; expected {FRAMES}")
        if tuple(self.vector) != POSE_VECTOR:
            raise InputError(
                f"{where}: output vector {list(self.vector)}; expected {list(POSE_VECTOR)}"
            )
        if self.orientation != "camera-to-world":
            raise InputError(
                f"{where}: orientation {self.orientation!r}; expected 'camera-to-world'"
            )


@dataclass(frozen=True)
class PoseModelContract:
    """Everything the metadata of one pose model says."""

    input: InputSpec
    output: OutputSpec
    object_id: str
    intrinsics: Intrinsics | None = None
    training_data_sha256: str = ""
    command: str = ""
    mean_pose: np.ndarray | None = None  # 7-vector in the output's unit, or None
    extra: dict[str, str] = field(default_factory=dict)

    def metadata(self) -> dict[str, str]:
        """The ``metadata_props`` to write into the ONNX file."""
        out = {
            KEY_FORMAT: FORMAT,
            KEY_INPUT: self.input.to_json(),
            KEY_OUTPUT: self.output.to_json(),
            KEY_OBJECT: self.object_id,
            KEY_DATA_SHA256: self.training_data_sha256,
            KEY_COMMAND: self.command,
        }
        if self.intrinsics is not None:
            out[KEY_INTRINSICS] = json.dumps(self.intrinsics.to_dict())
        if self.mean_pose is not None:
            out[KEY_MEAN_POSE] = json.dumps([float(v) for v in np.asarray(self.mean_pose)])
        out.update(self.extra)
        return out

    def pose_from_vector(self, vec: np.ndarray) -> CameraPose:
        """The model's 7-vector as a :class:`edge.types.CameraPose` (metres, unit
        quaternion with ``w ≥ 0``) in the model's frame."""
        from edge.geometry import canonical_quat
        from edge.types import CameraPose

        v = np.asarray(vec, dtype=np.float64).reshape(7)
        q = v[3:]
        if not np.all(np.isfinite(v)) or np.linalg.norm(q) < 1e-9:
            raise InputError(f"model for {self.object_id!r} returned a degenerate pose {v}")
        return CameraPose(
            position=v[:3] / POSITION_UNITS[self.output.position_unit],
            quaternion=canonical_quat(q),
        )


Spec = TypeVar("Spec", InputSpec, OutputSpec)


def _spec_json(spec: InputSpec | OutputSpec) -> str:
    """A spec as its metadata value: every field, keys sorted (tuples as JSON lists)."""
    return json.dumps(asdict(spec), sort_keys=True)


def _spec_from_json(
    cls: type[Spec], text: str, key: str, where: str, absent: dict[str, Any], needs: str
) -> Spec:
    """A spec from its metadata value, checked: each field converted to its annotated type;
    a field in ``absent`` may be missing (that value is taken), any other is required."""
    d = _json_object(text, key, where)
    hints = get_type_hints(cls)
    try:
        spec = cls(
            **{
                f.name: _field_value(
                    d[f.name] if f.name in d else absent[f.name], hints[f.name], f.name
                )
                for f in fields(cls)
            }
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: {key} needs {needs}: {type(exc).__name__}: {exc}") from exc
    spec.check(where)
    return spec


def _field_value(value: Any, annotation: Any, name: str) -> Any:
    """``value`` as a spec field of type ``annotation`` (str, int, float, 3 floats, strs)."""
    if annotation == tuple[float, float, float]:
        return _triple(value, name)
    if annotation == tuple[str, ...]:
        return tuple(str(v) for v in value)
    return annotation(value)


def _triple(values: Any, what: str) -> tuple[float, float, float]:
    v = [float(x) for x in values]
    if len(v) != 3:
        raise ValueError(f"{what} needs 3 values, got {len(v)}")
    return (v[0], v[1], v[2])


def _json_object(text: str, key: str, where: str) -> dict[str, Any]:
    try:
        d = json.loads(text)
    except (TypeError, json.JSONDecodeError) as exc:
        raise InputError(f"{where}: {key} is not valid JSON: {exc}") from exc
    if not isinstance(d, dict):
        raise InputError(f"{where}: {key} must be a JSON object, got {type(d).__name__}")
    return d


def parse_contract(
    metadata: dict[str, str],
    inputs: list[tuple[str, list[Any]]],
    outputs: list[tuple[str, list[Any]]],
    where: str = "model",
) -> PoseModelContract:
    """Read and check the contract of a model.

    ``metadata`` is the ONNX ``metadata_props``; ``inputs`` / ``outputs`` are the graph's
    ``(name, shape)`` pairs (a dimension may be a string or None when symbolic). Raises one
    :class:`InputError` naming what was expected: the format, a missing key, the input's
    rank or size, a missing output, an unknown unit or frame.
    """
    fmt = metadata.get(KEY_FORMAT)
    if fmt is None:
        raise InputError(
            f"{where}: not a WatchPose pose model (no {KEY_FORMAT!r} in its metadata; "
            f"expected {FORMAT!r})"
        )
    if fmt != FORMAT:
        raise InputError(f"{where}: model format {fmt!r}; expected {FORMAT!r}")
    missing = [k for k in REQUIRED_KEYS if k not in metadata]
    if missing:
        raise InputError(f"{where}: metadata lacks {', '.join(missing)}")
    spec_in = InputSpec.from_json(metadata[KEY_INPUT], where)
    spec_out = OutputSpec.from_json(metadata[KEY_OUTPUT], where)
    by_name = dict(inputs)
    if spec_in.name not in by_name:
        raise InputError(
            f"{where}: no graph input named {spec_in.name!r}; the graph has "
            f"{', '.join(n for n, _ in inputs) or 'none'}"
        )
    shape = list(by_name[spec_in.name])
    shown = "[" + ", ".join("?" if d is None else str(d) for d in shape) + "]"
    expected = f"[N, 3, {spec_in.height}, {spec_in.width}] (NCHW float32)"
    if len(shape) != 4:
        raise InputError(
            f"{where}: input {spec_in.name!r} has rank {len(shape)}; expected {expected}"
        )
    for got, want in zip(shape[1:], (3, spec_in.height, spec_in.width)):
        if isinstance(got, int) and got != want:
            raise InputError(
                f"{where}: input {spec_in.name!r} has shape {shown}; expected {expected}"
            )
    out_by_name = dict(outputs)
    if spec_out.name not in out_by_name:
        raise InputError(
            f"{where}: missing output {spec_out.name!r} (7-vector x, y, z, qw, qx, qy, qz); "
            f"the graph has {', '.join(n for n, _ in outputs) or 'none'}"
        )
    oshape = list(out_by_name[spec_out.name])
    if len(oshape) != 2 or (isinstance(oshape[1], int) and oshape[1] != 7):
        raise InputError(f"{where}: output {spec_out.name!r} has shape {oshape}; expected [N, 7]")
    intr = None
    if KEY_INTRINSICS in metadata:
        try:
            intr = Intrinsics.from_dict(json.loads(metadata[KEY_INTRINSICS]))
        except (ValueError, json.JSONDecodeError) as exc:
            raise InputError(f"{where}: {KEY_INTRINSICS} is not valid intrinsics: {exc}") from exc
    mean_pose = None
    if KEY_MEAN_POSE in metadata:
        mean_pose = np.asarray(json.loads(metadata[KEY_MEAN_POSE]), dtype=np.float64)
        if mean_pose.shape != (7,):
            raise InputError(f"{where}: {KEY_MEAN_POSE} must be 7 numbers")
    known = {*REQUIRED_KEYS, KEY_INTRINSICS, KEY_DATA_SHA256, KEY_COMMAND, KEY_MEAN_POSE}
    return PoseModelContract(
        input=spec_in,
        output=spec_out,
        object_id=metadata[KEY_OBJECT],
        intrinsics=intr,
        training_data_sha256=metadata.get(KEY_DATA_SHA256, ""),
        command=metadata.get(KEY_COMMAND, ""),
        mean_pose=mean_pose,
        extra={k: v for k, v in metadata.items() if k not in known},
    )


# -- preprocessing (training and inference share it) ---------------------------------


def crop_box(width: int, height: int, spec: InputSpec) -> tuple[int, int, int, int]:
    """``(x0, y0, w, h)`` of the region of a ``width×height`` frame that is resized to the
    input: the whole frame, or with ``crop = "centre"`` the largest centred region with the
    input's aspect ratio (rounded to whole pixels)."""
    if spec.crop == "none":
        return 0, 0, width, height
    target = spec.width / spec.height
    if width / height > target:  # too wide: cut the sides
        w = min(width, round(height * target))
        return (width - w) // 2, 0, w, height
    h = min(height, round(width / target))
    return 0, (height - h) // 2, width, h


def area_resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` resized to ``size = (width, height)`` with area interpolation.

    While the image is at least twice the target in both axes and its sides are even it
    is halved first (OpenCV's exact 2×2 box path), then area-resized the rest of the way.
    Still a box average over the same footprint, but the halved blocks that straddle an
    output pixel's edge widen the kernel slightly: on a rendered 1280×720 frame it differs
    from one non-integer ``INTER_AREA`` step by 0.6 grey levels on average (1.8 on
    full-contrast blob texture), and it is 4× faster (5.1 → 1.2 ms to 224×126 on one
    core). Training and inference share it, so a model sees what it was trained on."""
    tw, th = size
    h, w = image.shape[:2]
    while w >= 2 * tw and h >= 2 * th and w % 2 == 0 and h % 2 == 0:
        w, h = w // 2, h // 2
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    if (w, h) != (tw, th):
        image = cv2.resize(image, (tw, th), interpolation=cv2.INTER_AREA)
    return image


def crop_resize(image: np.ndarray, spec: InputSpec) -> np.ndarray:
    """A BGR (or grey) uint8 frame → ``height×width×3`` uint8 in the input's colour order:
    centre crop (if asked), area resize (:func:`area_resize`), channel order.
    Normalisation is :func:`normalise`."""
    img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    x0, y0, cw, ch = crop_box(w, h, spec)
    img = area_resize(img[y0 : y0 + ch, x0 : x0 + cw], (spec.width, spec.height))
    if spec.color == "RGB":
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(img)


def normalise(images: np.ndarray, spec: InputSpec) -> np.ndarray:
    """``N×H×W×3`` (or ``H×W×3``) uint8 from :func:`crop_resize` → ``N×3×H×W`` float32,
    ``(pixel·scale − mean)/std`` per channel (as one multiply-add per channel, written
    straight into the NCHW array: 5× faster than the transposed expression)."""
    x = np.asarray(images)
    if x.ndim == 3:
        x = x[None]
    std = np.asarray(spec.std, dtype=np.float32)
    gain = np.float32(spec.scale) / std
    offset = -np.asarray(spec.mean, dtype=np.float32) / std
    out = np.empty((x.shape[0], 3, x.shape[1], x.shape[2]), dtype=np.float32)
    for c in range(3):
        np.multiply(x[..., c], gain[c], out=out[:, c])
        out[:, c] += offset[c]
    return out


def input_intrinsics(intrinsics: Intrinsics, spec: InputSpec) -> Intrinsics:
    """The intrinsics of the model's input image made from frames with ``intrinsics``
    (the crop shifts the principal point, the resize scales; OpenCV pixel centres)."""
    x0, y0, cw, ch = crop_box(intrinsics.width, intrinsics.height, spec)
    K = intrinsics.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    cropped = Intrinsics(K=K, dist=intrinsics.dist.copy(), size=(cw, ch))
    return cropped.scaled(spec.width, spec.height)
