"""Issue 27: outputs are atomic, and a full disk is one line for every command that writes.

A full disk is an ``OSError(ENOSPC)`` raised through :func:`edge.files._write` — the one
seam every byte a command writes passes (``collect`` has its own, tested in
``test_dataset_fulldisk.py``). For each writing command: exit 1, one line naming the
path and the space free and needed, no temporary left, earlier outputs intact. A real
``kill -9`` in the middle of ``export`` leaves no half output that blocks the rerun; a
model and its card are replaced as one unit; the session summary says what the dataset
stored, not what the gates passed.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import write_tiny_dataset

import edge.files
from edge.cli import main
from edge.dataset.tools import verify
from edge.files import TEMP_PREFIX, WriteError, staged_files, write_bytes_atomic

ROOT = Path(__file__).resolve().parents[1]
REAL_WRITE = edge.files._write


class FullDisk:
    """Replacement for :func:`edge.files._write`: ``ok`` writes (to files ``match``
    accepts) succeed, then every write to such a file raises ``ENOSPC``."""

    def __init__(self, ok: int = 0, match: Callable[[str], bool] = lambda name: True) -> None:
        self.ok, self.match, self.calls = ok, match, 0
        self.real = REAL_WRITE

    def __call__(self, fh, data) -> int:
        if self.match(str(fh.name)):
            self.calls += 1
            if self.calls > self.ok:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.real(fh, data)


def full_disk(monkeypatch, **kw) -> FullDisk:
    fake = FullDisk(**kw)
    monkeypatch.setattr(edge.files, "_write", fake)
    return fake


def fails_one_line(argv: list[str], capfd) -> str:
    """``watchpose ARGV`` ends with exit 1 and one line saying the disk is full."""
    capfd.readouterr()
    rc = main(argv)
    out, err = capfd.readouterr()
    assert "Traceback" not in err, err
    assert rc == 1, (argv, rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("watchpose: error: disk full: cannot write "), (
        err
    )
    assert " free, " in lines[0] and " needed)" in lines[0], lines[0]
    return out


def no_temporaries(root: Path) -> None:
    left = [p for p in root.rglob("*") if p.name.startswith(TEMP_PREFIX) or p.suffix == ".tmp"]
    assert not left, left


def snapshot(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}  # fmt: skip


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    write_tiny_dataset(tmp_path / "ds", n=3)
    return tmp_path / "ds"


def test_export_full_disk_leaves_nothing(ds, tmp_path, monkeypatch, capfd) -> None:
    full_disk(monkeypatch, ok=2)
    fails_one_line(["export", str(ds), "--format", "7scenes", "--out", str(tmp_path / "e")], capfd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_merge_full_disk_leaves_nothing(ds, tmp_path, monkeypatch, capfd) -> None:
    full_disk(monkeypatch)
    fails_one_line(["dataset", "merge", str(ds), str(ds), "--out", str(tmp_path / "m")], capfd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_pack_and_unpack_full_disk(ds, tmp_path, monkeypatch, capfd) -> None:
    tar = tmp_path / "p.tar"
    assert main(["dataset", "pack", str(ds), "--out", str(tar)]) == 0
    fake = full_disk(monkeypatch)
    fails_one_line(["dataset", "pack", str(ds), "--out", str(tmp_path / "q.tar")], capfd)
    fake.ok = fake.calls + 2  # unpack: the first two files arrive, then the disk is full
    fails_one_line(["dataset", "unpack", str(tar), "--out", str(tmp_path / "u")], capfd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "p.tar"]


def test_review_claims_no_sheet_it_did_not_write(ds, tmp_path, monkeypatch, capfd) -> None:
    out = tmp_path / "r"
    assert main(["dataset", "review", str(ds), "--out", str(out)]) == 0
    before = snapshot(out)
    full_disk(monkeypatch)
    printed = fails_one_line(["dataset", "review", str(ds), "--out", str(out)], capfd)
    assert printed == ""  # no sheet listed
    assert snapshot(out) == before  # the earlier sheet intact
    no_temporaries(out)


def test_eval_full_disk(tmp_path, monkeypatch, capfd) -> None:
    import numpy as np

    from edge.localization.evaluation import Evaluation, save_predictions

    truth = np.tile([0.0, 0.0, 1000.0, 1.0, 0.0, 0.0, 0.0], (4, 1))
    pred = truth + [[1.0, 0, 0, 0, 0, 0, 0]]
    save_predictions(tmp_path / "p.jsonl", Evaluation(truth=truth, pred=pred), {})
    full_disk(monkeypatch)
    out = tmp_path / "ev"
    fails_one_line(["eval", "--predictions", str(tmp_path / "p.jsonl"), "--out", str(out)], capfd)
    assert list(out.iterdir()) == []


def test_postprocess_full_disk_then_resumes(ds, tmp_path, monkeypatch, capfd) -> None:
    out = tmp_path / "pp"
    argv = ["postprocess", str(ds), "--out", str(out), "--rotations=", "--zooms", "0",
            "--workers", "1", "--no-progress"]  # fmt: skip
    full_disk(monkeypatch, ok=3)  # the manifest, the first image and its progress line
    fails_one_line(argv, capfd)
    no_temporaries(out)
    done = (out / ".postprocess" / "done.jsonl").read_text().splitlines()
    assert len(done) == 1 and json.loads(done[0])["position"] == 0  # kept, whole
    monkeypatch.setattr(edge.files, "_write", REAL_WRITE)  # space is back
    assert main(argv) == 0
    assert verify(out) == []


def test_a_killed_export_is_started_again_cleanly(ds, tmp_path) -> None:
    """``kill -9`` half-way through a file of the export (a real SIGKILL, at a fixed
    write, not at a time); the rerun exports and equals an uninterrupted export."""
    out = tmp_path / "e"
    script = (
        "import os, signal, sys\n"
        "import edge.files as f\n"
        "real, n = f._write, [0]\n"
        "def w(fh, data):\n"
        "    n[0] += 1\n"
        "    if n[0] == 4:\n"
        "        real(fh, bytes(data)[: len(data) // 2])\n"
        "        os.kill(os.getpid(), signal.SIGKILL)\n"
        "    return real(fh, data)\n"
        "f._write = w\n"
        "from edge.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    argv = ["export", str(ds), "--format", "7scenes", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-c", script, *argv], cwd=ROOT, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    partial = tmp_path / f"{TEMP_PREFIX}e"
    assert partial.is_dir() and not out.exists()  # the kill left only the temporary
    assert any(p.name.startswith(TEMP_PREFIX) for p in partial.rglob("*"))  # a cut file
    assert main(argv) == 0
    assert not partial.exists()
    clean = tmp_path / "clean"
    assert main([*argv[:-1], str(clean)]) == 0
    got, want = snapshot(out), snapshot(clean)
    assert got.keys() == want.keys()
    assert {k: v for k, v in got.items() if k != "watchpose_export.json"} == {
        k: v for k, v in want.items() if k != "watchpose_export.json"
    }


def test_a_model_and_its_card_are_replaced_as_one_unit(tmp_path, monkeypatch) -> None:
    """Interrupted after the model moved in: the old card is already gone, so no card
    ever describes another model; a failure before the move leaves the old pair."""
    folder = tmp_path / "entry"
    folder.mkdir()
    write_bytes_atomic(folder / "model.onnx", b"old model")
    write_bytes_atomic(folder / "card.json", b'{"model_sha256": "old"}')

    def stage_new(stage: Path) -> None:
        write_bytes_atomic(stage / "model.onnx", b"new model")
        write_bytes_atomic(stage / "card.json", b'{"model_sha256": "new"}')

    # the disk fills while staging: nothing changes
    with pytest.raises(WriteError), staged_files(folder, "card.json") as stage:
        write_bytes_atomic(stage / "model.onnx", b"new model")
        full_disk(monkeypatch)
        write_bytes_atomic(stage / "card.json", b'{"model_sha256": "new"}')
    monkeypatch.setattr(edge.files, "_write", REAL_WRITE)
    assert snapshot(folder) == {"model.onnx": b"old model", "card.json": b'{"model_sha256": "old"}'}

    real_replace, moved = os.replace, []

    def interrupted(src, dst):  # the process dies right after the first file moved in
        if Path(dst).parent == folder:
            if moved:
                raise KeyboardInterrupt
            moved.append(dst)
        real_replace(src, dst)

    monkeypatch.setattr(edge.files.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt), staged_files(folder, "card.json") as stage:
        stage_new(stage)
    monkeypatch.setattr(edge.files.os, "replace", real_replace)
    assert snapshot(folder) == {"model.onnx": b"new model"}  # no card beside it
    with staged_files(folder, "card.json") as stage:
        stage_new(stage)
    assert snapshot(folder) == {"model.onnx": b"new model", "card.json": b'{"model_sha256": "new"}'}


def test_the_summary_says_what_the_dataset_stored(tmp_path, monkeypatch) -> None:
    """The loop passed 6 samples; the disk filled after the dataset stored 2: the summary
    said "kept 6" (issue 27's "kept 4 when 2 were stored")."""
    from test_dataset_fulldisk import FailAfter, KeepEveryFrame, NoiseCameraPlugin

    from edge.host import config as config_mod
    from edge.host.loop import Session
    from edge.host.parts import build_parts
    from edge.host.registry import PluginHost
    from plugins.dataset.writer import DatasetSink

    monkeypatch.setattr(DatasetSink, "_write_bytes", FailAfter(ok=1 + 2 * 2))  # manifest + 2
    host = PluginHost(load=["dataset"])
    host.register(NoiseCameraPlugin(), name="noise")
    cfg = config_mod.from_dict(
        {
            "session": {
                "camera": "noise",
                "sinks": ["dataset"],
                "out": str(tmp_path / "d"),
                "max_frames": 6,
            },
            "sink": {"dataset": {"min_free_mb": 0.0, "warn_free_mb": 0.0}},
        }
    )
    session = Session(host, cfg, build_parts(host, cfg),
                      processor_factory=lambda info: KeepEveryFrame())  # fmt: skip
    summary = session.run()
    assert summary.accepted == 6 and summary.sink_samples_stored == {"dataset": 2}
    assert "  tracked 0, kept 2 (6 passed the gates; sink 'dataset' stored 2)" in summary.lines()


# -- train (needs torch) ----------------------------------------------------------------

NET = ["--backbone", "small", "--width", "64", "--height", "36", "--batch", "8", "--epochs",
       "1", "--threads", "1", "--no-progress", "--no-pretrained"]  # fmt: skip


def test_train_full_disk_keeps_the_old_model_and_card(tmp_path, monkeypatch, capfd) -> None:
    pytest.importorskip("torch")
    render = tmp_path / "render"
    assert main(["sim", "render", "--trajectory", "random", "--frames", "12", "--seed", "3",
                 "--width", "128", "--height", "72", "--out", str(render)]) == 0  # fmt: skip
    out = tmp_path / "model"
    argv = ["--log-level", "warning", "train", str(render), "--out", str(out), *NET]
    assert main(argv) == 0
    before = snapshot(out)
    card = json.loads(before["card.json"])
    import hashlib

    assert card["model_sha256"] == hashlib.sha256(before["model.onnx"]).hexdigest()
    full_disk(monkeypatch, match=lambda name: name.endswith("model.onnx"))
    fails_one_line(argv, capfd)  # the checkpoint is written; the new model is not
    after = snapshot(out)
    assert {k: after[k] for k in ("model.onnx", "card.json", "training.json")} == {
        k: before[k] for k in ("model.onnx", "card.json", "training.json")
    }
    no_temporaries(out)
    full_disk(monkeypatch, match=lambda name: name.endswith("checkpoint.pt"))
    fails_one_line([*argv, "--resume", "--epochs", "2"], capfd)  # not torch's RuntimeError
    no_temporaries(out)
    assert snapshot(out)["checkpoint.pt"] == after["checkpoint.pt"]


# -- new-object (its stages' own writes) -------------------------------------------------


def test_new_object_on_a_full_disk_is_one_line_and_resumable(tmp_path, monkeypatch, capfd):
    """The first stage's output cannot be written: exit 1, one line, no temporaries, and
    the state file says the stage is to be resumed (the rerun continues there)."""
    import json

    work = tmp_path / "w"
    full_disk(monkeypatch, match=lambda name: name.endswith("object_calibration.json"))
    fails_one_line(["new-object", "n", "--work", str(work), "--no-regressor",
                    "--config", str(ROOT / "configs" / "demo.toml"),
                    "--set", "camera.sim.width=320", "--set", "camera.sim.height=240"], capfd)  # fmt: skip
    state = json.loads((work / "state.json").read_text())
    assert state["stages"]["calibrate"]["status"] == "running"
    no_temporaries(work)
