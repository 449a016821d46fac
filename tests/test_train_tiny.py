"""End to end on a tiny simulated dataset: ``watchpose sim render`` → ``watchpose train``
(small CNN, seconds) → ONNX with the contract → torch and onnxruntime agree within 1e-4 →
``watchpose eval`` beats the mean-pose baseline and reproduces its numbers from the saved
predictions; ``--resume`` continues the checkpoint; without torch ``train`` is one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from edge.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIZE = ["--width", "192", "--height", "108"]
NET = ["--backbone", "small", "--width", "96", "--height", "54", "--batch", "16", "--lr", "3e-3",
       "--threads", "1", "--no-progress"]  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny")
    for name, n, seed in (("train", 100, 11), ("val", 30, 12)):
        assert main(["sim", "render", "--trajectory", "random", "--frames", str(n), "--seed",
                     str(seed), *SIZE, "--out", str(root / name)]) == 0  # fmt: skip
    out = root / "model"
    assert main(["train", str(root / "train"), "--val", str(root / "val"), "--out", str(out),
                 "--epochs", "5", *NET]) == 0  # fmt: skip
    return {"root": root, "train": root / "train", "val": root / "val", "model": out}


def test_training_exports_a_model_that_meets_the_contract(tiny) -> None:
    from plugins.onnx_pose.model import OnnxPoseModel

    m = OnnxPoseModel(tiny["model"] / "model.onnx")
    c = m.contract
    assert (c.object_id, c.output.frame, c.output.position_unit) == ("pump-room", "mcs", "mm")
    assert (c.input.width, c.input.height) == (96, 54)
    assert c.command.startswith("watchpose train ") and len(c.training_data_sha256) == 64
    assert c.intrinsics is not None and c.intrinsics.size == (96, 54)
    card = json.loads((tiny["model"] / "card.json").read_text())
    assert card["training_data_sha256"] == c.training_data_sha256
    assert card["rigs"] == ["nestmarker"]
    hist = json.loads((tiny["model"] / "training.json").read_text())["history"]
    assert [h["epoch"] for h in hist] == list(range(1, 6)) and "val_mean_mm" in hist[-1]


def test_torch_and_onnxruntime_agree_within_1e_4(tiny) -> None:
    """Same inputs (the validation images) through the checkpointed torch model and the
    exported graph: positions in metres and quaternions within 1e-4."""
    from edge.localization import open_labelled
    from models.data import from_labelled
    from models.export import parity
    from models.nets import NetConfig, PoseRegressor, input_spec

    ck = torch.load(tiny["model"] / "checkpoint.pt", weights_only=False)
    net = NetConfig(**ck["config"]["net"])
    model = PoseRegressor(net)
    model.load_state_dict(ck["model"])
    data = from_labelled([open_labelled(tiny["val"])], input_spec(net))
    d = parity(model, tiny["model"] / "model.onnx", data.images)
    assert d["max_abs_position_mm"] / 1000.0 < 1e-4
    assert d["max_abs_quaternion"] < 1e-4 and d["max_rel_position"] < 1e-4


def test_the_tiny_model_beats_the_mean_pose_baseline_and_eval_reproduces(tiny, capsys) -> None:
    out = tiny["root"] / "eval"
    assert main(["eval", str(tiny["model"] / "model.onnx"), str(tiny["val"]), "--out", str(out),
                 "--json"]) == 0  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    model, base = report["model"], report["mean_pose_baseline"]
    assert model["position_mm"]["mean"] < base["position_mm"]["mean"]
    assert model["rotation_deg"]["mean"] < base["rotation_deg"]["mean"]
    assert main(["eval", "--predictions", str(out / "predictions.jsonl"), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["model"] == model and again["mean_pose_baseline"] == base
    rows = (out / "predictions.jsonl").read_text().splitlines()
    assert len(rows) == 31 and json.loads(rows[0])["format"] == "watchpose-predictions/1"


def test_resume_continues_the_checkpoint(tiny) -> None:
    out = tiny["model"]
    assert main(["train", str(tiny["train"]), "--val", str(tiny["val"]), "--out", str(out),
                 "--epochs", "6", "--resume", *NET]) == 0  # fmt: skip
    hist = json.loads((out / "training.json").read_text())["history"]
    assert [h["epoch"] for h in hist] == list(range(1, 7))
    # another data set cannot continue this checkpoint
    assert main(["train", str(tiny["val"]), "--out", str(out), "--epochs", "7", "--resume",
                 "--val-share", "0.2", *NET]) == 2  # fmt: skip


def test_train_without_torch_is_one_line_and_exit_2(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from edge.cli import main\n"
        f"sys.exit(main(['train', {str(tmp_path)!r}, '--out', {str(tmp_path / 'o')!r}]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert (
        proc.stderr.strip()
        .splitlines()[-1]
        .startswith("watchpose: error: watchpose train needs torch")
    )


def test_the_host_knows_the_checkpoint_the_train_command_writes() -> None:
    """``edge.cli.train.CHECKPOINT`` (what new-object resumes) is models.train's."""
    pytest.importorskip("torch")
    from edge.cli import train as host_side
    from models import train

    assert host_side.CHECKPOINT == train.CHECKPOINT
