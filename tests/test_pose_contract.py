"""The ONNX pose-model contract: a model that meets it runs through the ``onnx`` estimator
with exact, checkable numbers; one that does not is refused in one line naming what was
expected (graphs built by hand with ``onnx.helper``: no torch needed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from edge import ConfigError, Frame, Intrinsics  # noqa: E402
from edge.host.registry import PluginContext, PluginHost  # noqa: E402
from edge.localization import (  # noqa: E402
    InputSpec,
    OutputSpec,
    PoseModelContract,
    area_resize,
    crop_box,
    crop_resize,
    input_intrinsics,
    normalise,
)

ROOT = Path(__file__).resolve().parents[1]
SPEC = InputSpec(width=64, height=36)
BIAS = np.array([100.0, -250.0, 1200.0, 0.9, 0.1, -0.3, 0.2], dtype=np.float32)  # mm, raw q


def make_model(
    path: Path,
    *,
    shape: list | None = None,
    output_name: str = "pose",
    meta_overrides: dict | None = None,
    metadata: bool = True,
    gain: float = 0.0,
) -> Path:
    """A graph ``pose = channel_means(image)·W + BIAS`` (W maps the 3 channel means to
    the position, scaled by ``gain``) with the contract in its metadata."""
    shape = shape or ["N", 3, SPEC.height, SPEC.width]
    W = np.zeros((3, 7), np.float32)
    W[0, 0] = W[1, 1] = W[2, 2] = gain
    nodes = [  # channel means of N×3×H×W (or 3×H×W) → N×3
        helper.make_node("ReduceMean", ["image"], ["pooled"], axes=[-2, -1], keepdims=0),
        helper.make_node("Reshape", ["pooled", "S"], ["flat"]),
        helper.make_node("MatMul", ["flat", "W"], ["mm"]),
        helper.make_node("Add", ["mm", "B"], [output_name]),
    ]
    graph = helper.make_graph(
        nodes,
        "toy-pose",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, shape)],
        [helper.make_tensor_value_info(output_name, TensorProto.FLOAT, ["N", 7])],
        [
            numpy_helper.from_array(W, "W"),
            numpy_helper.from_array(BIAS, "B"),
            numpy_helper.from_array(np.array([-1, 3], np.int64), "S"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        contract = PoseModelContract(
            input=SPEC,
            output=OutputSpec(),
            object_id="toy",
            intrinsics=input_intrinsics(Intrinsics.from_fov(640, 360, 65.0), SPEC),
            training_data_sha256="0" * 64,
            command="tests/test_pose_contract.py",
            mean_pose=np.array([0.0, 0.0, 1000.0, 1.0, 0.0, 0.0, 0.0]),
        )
        meta = contract.metadata()
        meta.update(meta_overrides or {})
        for k, v in meta.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = k, v
    onnx.save(model, str(path))
    return path


def estimator(model: Path):
    host = PluginHost()
    return host.create("estimator", "onnx", PluginContext(host=host), {"model": str(model)})


def frame(img: np.ndarray, intr: Intrinsics | None = None) -> Frame:
    return Frame(image=img, t_ns=0, intrinsics=intr, source="test", index=0)


def test_a_model_that_meets_the_contract_gives_its_pose_in_metres(tmp_path: Path) -> None:
    est = estimator(make_model(tmp_path / "ok.onnx"))
    got = est.estimate(frame(np.zeros((360, 640, 3), np.uint8)), "toy")
    assert got.source == "regressor" and not got.confident  # a regressor cannot check itself
    pose = got.pose
    np.testing.assert_allclose(pose.position, BIAS[:3] / 1000.0, rtol=1e-6)
    q = BIAS[3:] / np.linalg.norm(BIAS[3:])
    np.testing.assert_allclose(pose.quaternion, q, atol=1e-6)
    assert est.objects() == ["toy"] and est.object_info("toy").frame == "mcs"


def test_the_preprocessing_is_the_contract_s(tmp_path: Path) -> None:
    """Channel order, centre crop, area resize and (pixel·scale − mean)/std: a frame whose
    left and right thirds differ only outside the 16:9 crop gives the same input; the
    model sees mean(R), mean(G), mean(B) of the normalised input as its position."""
    est = estimator(make_model(tmp_path / "gain.onnx", gain=1000.0))
    img = np.zeros((480, 640, 3), np.uint8)  # 4:3 → 640×360 crop, rows 60…419
    img[:, :, 0] = 10  # B
    img[:, :, 1] = 128  # G
    img[:, :, 2] = 250  # R
    img[:60] = 0
    img[420:] = 255  # outside the crop: ignored
    assert crop_box(640, 480, SPEC) == (0, 60, 640, 360)
    pose = est.estimate(frame(img), "toy").pose
    rgb = (np.array([250, 128, 10]) / 255.0 - 0.5) / 0.5
    np.testing.assert_allclose(pose.position, (rgb * 1000.0 + BIAS[:3]) / 1000.0, atol=1e-6)
    x = normalise(crop_resize(img, SPEC), SPEC)
    assert x.shape == (1, 3, 36, 64) and x.dtype == np.float32


@pytest.mark.parametrize("size", [(1280, 720), (1281, 721), (640, 360), (300, 170)])
def test_area_resize_is_the_one_step_area_average(size: tuple[int, int]) -> None:
    """Halving first (even sides, ≥ 2× the target) then area: still a box average, exact on
    a flat image; on blob texture (σ = 4 px, full contrast) within 2.5 grey levels of the
    one-step area resize on average (the halved blocks that straddle an output pixel's
    edge widen the kernel slightly); odd sides go in one step, bit for bit."""
    w, h = size
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    textured = cv2.normalize(cv2.GaussianBlur(noise, (0, 0), 4), None, 0, 255, cv2.NORM_MINMAX)
    direct = cv2.resize(textured, (224, 126), interpolation=cv2.INTER_AREA)
    got = area_resize(textured, (224, 126))
    assert got.shape == direct.shape and got.dtype == np.uint8
    assert np.abs(got.astype(float) - direct).mean() < 2.5
    flat = np.full((h, w, 3), 77, np.uint8)
    assert np.all(area_resize(flat, (224, 126)) == 77)
    if w % 2:  # no halving step for odd sides: the one-step result itself
        assert np.array_equal(got, direct)


def test_normalise_is_the_contract_s_formula() -> None:
    spec = InputSpec(width=8, height=4, scale=1 / 255, mean=(0.485, 0.456, 0.406),
                     std=(0.229, 0.224, 0.225))  # fmt: skip
    img = np.random.default_rng(0).integers(0, 256, (2, 4, 8, 3), dtype=np.uint8)
    want = (img.transpose(0, 3, 1, 2) / 255.0 - np.array(spec.mean)[:, None, None]) / np.array(
        spec.std
    )[:, None, None]
    got = normalise(img, spec)
    assert got.dtype == np.float32 and got.shape == (2, 3, 4, 8) and got.flags.c_contiguous
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_the_training_camera_is_checked(tmp_path: Path, caplog) -> None:
    est = estimator(make_model(tmp_path / "ok.onnx"))
    model = est.model()
    assert model.check_intrinsics(Intrinsics.from_fov(1280, 720, 65.0)) < 1e-3
    with caplog.at_level("WARNING"):
        diff = model.check_intrinsics(Intrinsics.from_fov(1280, 720, 90.0))
    assert diff > 0.3 and "focal length" in caplog.text


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"shape": ["N", 3, 64, 64]}, "has shape [N, 3, 64, 64]; expected [N, 3, 36, 64]"),
        ({"shape": [3, 36, 64]}, "rank 3; expected [N, 3, 36, 64]"),
        ({"output_name": "xyzq"}, "missing output 'pose'"),
        (
            {"meta_overrides": {"watchpose.output": json.dumps({**json.loads(OutputSpec().to_json()), "position_unit": "cm"})}},
            "unknown position unit 'cm'; expected 'mm' or 'm'",
        ),
        (
            {"meta_overrides": {"watchpose.output": json.dumps({**json.loads(OutputSpec().to_json()), "frame": "world"})}},
            "unknown pose frame 'world'",
        ),
        ({"metadata": False}, "not a WatchPose pose model"),
        ({"meta_overrides": {"watchpose.format": "other/2"}}, "model format 'other/2'"),
    ],
)  # fmt: skip
def test_a_model_outside_the_contract_is_refused_in_one_line(
    tmp_path: Path, kwargs: dict, expected: str
) -> None:
    path = make_model(tmp_path / "bad.onnx", **kwargs)
    with pytest.raises(ConfigError) as err:
        estimator(path)
    assert expected in str(err.value) and "\n" not in str(err.value)


def test_the_cli_refuses_a_wrong_input_shape_with_exit_code_2(tmp_path: Path) -> None:
    path = make_model(tmp_path / "bad.onnx", shape=["N", 3, 224, 224])
    proc = subprocess.run(
        [sys.executable, "-m", "edge.cli", "localize", "--camera", "sim", "--model", str(path),
         "--max-frames", "1"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("watchpose: error: pose model ") and "expected [N, 3, 36, 64]" in last
    assert "Traceback" not in proc.stderr


def test_a_registry_switches_models_by_the_rig_in_view(tmp_path: Path) -> None:
    reg = tmp_path / "registry"
    for oid, rig in (("toy", "rig-a"), ("other", "rig-b")):
        (reg / oid).mkdir(parents=True)
        make_model(reg / oid / "model.onnx", meta_overrides={"watchpose.object": oid})
        card = {"format": "watchpose-model-card/1", "object_id": oid, "model": "model.onnx",
                "rigs": [rig], "frame": "mcs"}  # fmt: skip
        (reg / oid / "card.json").write_text(json.dumps(card))
    host = PluginHost()
    est = host.create("estimator", "onnx", PluginContext(host=host), {"registry": str(reg)})
    assert est.objects() == ["other", "toy"]
    assert est.object_info("toy").rigs == ("rig-a",)
    assert est.select_for_rig("rig-a") == "toy"
    assert est.select_for_rig(None) == "toy"  # marker out of view: keep the last object
    assert est.select_for_rig("rig-b") == "other"
    with pytest.raises(ConfigError, match="no such object in the registry; objects: other, toy"):
        host.create("estimator", "onnx", PluginContext(host=host),
                    {"registry": str(reg), "model": "nope"})  # fmt: skip
