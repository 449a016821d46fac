"""Export a trained :class:`models.nets.PoseRegressor` to ONNX with the contract in its
metadata, check it against torch, and write its model card (a registry entry).

:func:`export_onnx` writes opset 18 with torch's TorchScript exporter (``dynamo=False``:
5× faster than the dynamo exporter on the small net, 4.7 s against 25.8 s, the same
graph for these plain convolutional nets), batch size symbolic, input ``image`` (N×3×H×W float32) and output ``pose`` (N×7), then sets the
``metadata_props`` of :class:`edge.localization.PoseModelContract`. :func:`parity` runs
the same inputs through torch and onnxruntime and returns the largest differences.
"""

from __future__ import annotations

import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from edge.files import write_bytes_atomic, write_text_atomic, writing
from edge.localization import (
    CARD_FORMAT,
    CARD_NAME,
    OutputSpec,
    PoseModelContract,
    card_files,
    mean_pose,
    normalise,
    sha256_file,
)
from models.data import TrainData
from models.nets import PoseRegressor, input_spec

log = logging.getLogger("watchpose.export")
OPSET = 18


def contract_for(
    model: PoseRegressor, train: TrainData, command: str, extra: dict[str, str] | None = None
) -> PoseModelContract:
    """The contract of ``model`` trained on ``train`` (object, frame, input intrinsics,
    data hash, the command that made it, the training set's mean pose in mm)."""
    return PoseModelContract(
        input=input_spec(model.cfg),
        output=OutputSpec(name="pose", position_unit="mm", frame=train.frame),
        object_id=train.object_id,
        intrinsics=train.intrinsics,
        training_data_sha256=train.sha256,
        command=command,
        mean_pose=mean_pose(train.poses),
        extra=extra or {},
    )


def export_onnx(model: PoseRegressor, contract: PoseModelContract, path: str | Path) -> Path:
    """Write ``model`` as ONNX (opset :data:`OPSET`) with ``contract``'s metadata to
    ``path``, atomically (:func:`edge.files.write_bytes_atomic`: a full disk is one
    :class:`edge.files.WriteError`, no half-written model)."""
    path = Path(path)
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    model.eval()
    spec = contract.input
    x = torch.zeros(2, 3, spec.height, spec.width)
    quiet = [logging.getLogger(n) for n in ("onnx_ir", "onnxscript", "torch.onnx")]
    levels = [q.level for q in quiet]
    for q in quiet:  # the exporter's passes log every step at INFO
        q.setLevel(logging.WARNING)
    try:
        proto = export_module(model, x, spec.name, contract.output.name)
    finally:
        for q, lvl in zip(quiet, levels):
            q.setLevel(lvl)
    del proto.metadata_props[:]
    for k, v in contract.metadata().items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(proto)
    write_bytes_atomic(path, proto.SerializeToString())
    return path


def export_module(
    model: torch.nn.Module,
    x: torch.Tensor,
    input_name: str,
    output_name: str,
    path: Path | None = None,
) -> onnx.ModelProto:
    """Export ``model`` (in eval mode; one input, one output, the batch axis symbolic)
    in memory and return the graph (the caller may add metadata and save it); with
    ``path`` also write it there (atomically)."""
    import contextlib
    import warnings

    with contextlib.redirect_stdout(io.StringIO()), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation notes
        buf = io.BytesIO()
        torch.onnx.export(
            model,
            (x,),
            buf,  # type: ignore[arg-type]  # the TorchScript exporter writes to file objects
            input_names=[input_name],
            output_names=[output_name],
            opset_version=OPSET,
            dynamo=False,
            dynamic_axes={input_name: {0: "N"}, output_name: {0: "N"}},
            verbose=False,
        )
    data = buf.getvalue()
    if path is not None:
        write_bytes_atomic(path, data)
    return onnx.load_model_from_string(data)


def parity(model: PoseRegressor, onnx_path: str | Path, images: np.ndarray) -> dict[str, float]:
    """Largest |torch − onnxruntime| over ``images`` (uint8 from ``crop_resize``): position
    (mm), quaternion components, and relative to the output's magnitude."""
    import onnxruntime as ort

    spec = input_spec(model.cfg)
    x = normalise(images, spec)
    model.eval()
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).double().numpy()
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = np.asarray(sess.run(None, {spec.name: x})[0], dtype=np.float64)
    d = np.abs(got - ref)
    return {
        "max_abs_position_mm": float(d[:, :3].max()),
        "max_abs_quaternion": float(d[:, 3:].max()),
        "max_rel_position": float((d[:, :3] / np.maximum(np.abs(ref[:, :3]), 1.0)).max()),
    }


def write_card(folder: str | Path, onnx_path: str | Path, contract: PoseModelContract,
               train: TrainData, info: dict[str, Any]) -> Path:  # fmt: skip
    """Write ``folder/card.json`` (atomically) for the model at ``onnx_path`` (same folder
    or below), with the model's SHA-256 and size. To replace a model and its card as one
    unit, write both into an :func:`edge.files.staged_files` stage (``watchpose train``)."""
    folder = Path(folder)
    onnx_path = Path(onnx_path)
    model_rel = onnx_path.resolve().relative_to(folder.resolve()).as_posix()
    card = {
        "format": CARD_FORMAT,
        "object_id": contract.object_id,
        "model": model_rel,
        "model_sha256": sha256_file(onnx_path),
        "model_bytes": onnx_path.stat().st_size,
        "files": card_files(folder, [model_rel]),
        "rigs": list(train.rig_names),
        "frame": contract.output.frame,
        "object_calibration": None,
        "input": json.loads(contract.input.to_json()),
        "output": json.loads(contract.output.to_json()),
        "training_data_sha256": contract.training_data_sha256,
        "command": contract.command,
        **info,
    }
    path = folder / CARD_NAME
    write_text_atomic(path, json.dumps(card, indent=2) + "\n")
    return path
