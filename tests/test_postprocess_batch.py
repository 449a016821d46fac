"""The batch engine (issue 11): ``watchpose postprocess`` on a simulated collected dataset,
on both cores, resumable after ``kill -9``, idempotent, and byte-identical on Ray.

About 30 output images (6 samples × (1 + 2 rotations × 2 zooms)); the 2 000-image
throughput measurement is ``bench/bench_postprocess.py``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.dataset import Dataset
from edge.postprocess.engine import PROGRESS_DIR, PROGRESS_NAME, postprocess

ARGS = ["--rotations=-5,5", "--zooms", "2", "--no-progress"]


def files_of(root: Path) -> dict[str, bytes]:
    """Every file that must be identical between runs (all but the manifest's run log)."""
    out = {
        p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "images").iterdir())
    }
    out["samples.jsonl"] = (root / "samples.jsonl").read_bytes()
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["postprocess"].pop("runs")
    out["manifest (without runs)"] = json.dumps(manifest, sort_keys=True).encode()
    return out


@pytest.fixture(scope="module")
def straight(pp_raw, tmp_path_factory):
    raw, _ = pp_raw
    out = tmp_path_factory.mktemp("pp-local") / "out"
    assert (
        main(
            [
                "--log-level",
                "warning",
                "postprocess",
                str(raw),
                "--out",
                str(out),
                "--workers",
                "2",
                *ARGS,
            ]
        )
        == 0
    )
    return out


def test_output_is_a_dataset_with_what_was_done(pp_raw, straight, capsys):
    raw, _ = pp_raw
    src = Dataset.open(raw)
    ds = Dataset.open(straight)
    assert ds.report.clean, ds.report.lines()
    assert ds.object_id == src.object_id == "pump-room"
    pp = ds.manifest["postprocess"]
    assert pp["complete"] and pp["source"]["samples"] == len(src)
    assert pp["settings"]["rotations_deg"] == [-5.0, 5.0] and pp["settings"]["zoom_steps"] == 2
    assert ds.manifest["image"] == {"format": "jpeg", "lossless": False, "jpeg_quality": 90}
    assert pp["runs"][0]["bytes_written"] == sum(
        p.stat().st_size for p in straight.rglob("*") if p.is_file() and p.name != "manifest.json"
    )
    slots = pp["slots_per_sample"]
    assert slots == 5
    by_source: dict[int, list] = {}
    for rec in ds:
        by_source.setdefault(rec.derived["source_index"], []).append(rec)
        assert rec.image.endswith(".jpg")
    assert sorted(by_source) == [r.index for r in src]
    for pos, s in enumerate(src):
        outs = by_source[s.index]
        assert outs[0].index == pos * slots and outs[0].derived["rotation_deg"] == 0.0
        np.testing.assert_allclose(outs[0].sample.pose.position, s.sample.pose.position, atol=1e-9)
        assert len(outs) >= 3  # rotations always fit; zooms when the shell interval allows
        for r in outs[1:]:
            assert r.derived["rotation_deg"] in (-5.0, 5.0)
            if r.derived["zoom"] != 1.0:
                d = np.linalg.norm(r.sample.pose.position) / np.linalg.norm(s.sample.pose.position)
                assert d < 1.0  # moved towards the object
    assert main(["dataset", "check", str(straight)]) == 0
    capsys.readouterr()


def test_second_run_does_nothing_and_changes_nothing(pp_raw, straight, capsys):
    raw, _ = pp_raw
    before = files_of(straight)
    assert main(["postprocess", str(raw), "--out", str(straight), "--workers", "2", *ARGS]) == 0
    assert "0 sample(s) post-processed now" in capsys.readouterr().out
    assert files_of(straight) == before
    # other settings into the same folder: refused with one line, exit 2
    assert (
        main(["postprocess", str(raw), "--out", str(straight), "--zooms", "1", "--no-progress"])
        == 2
    )
    assert (
        "holds the post-processing of another source or with other settings"
        in capsys.readouterr().err
    )


def test_kill_9_mid_way_then_the_rerun_finishes_only_the_rest(pp_raw, straight, tmp_path):
    raw, _ = pp_raw
    out = tmp_path / "out"
    progress = out / PROGRESS_DIR / PROGRESS_NAME
    cmd = [
        sys.executable,
        "-m",
        "edge.cli",
        "--log-level",
        "warning",
        "postprocess",
        str(raw),
        "--out",
        str(out),
        "--workers",
        "2",
        *ARGS,
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 600  # a guard against a hang, not a measurement
    while time.monotonic() < deadline:
        if progress.exists() and progress.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.005)
    # freeze the run and its workers at once, so that the kill lands mid-way however fast
    # the workers go; then SIGKILL the main process alone and let the orphans see it
    os.killpg(proc.pid, signal.SIGSTOP)
    os.kill(proc.pid, signal.SIGKILL)
    os.killpg(proc.pid, signal.SIGCONT)
    # stderr reaches EOF once every process holding it is gone: the pool's workers and
    # fork server too (an idle orphan would wait on its task queue for ever)
    _, err = proc.communicate(timeout=15)
    assert b"Traceback" not in err, err.decode(errors="replace")
    done_at_kill = progress.read_bytes().count(b"\n")
    total = len(Dataset.open(raw))
    assert 1 <= done_at_kill < total, f"the kill landed after {done_at_kill} of {total}"
    assert not (out / "samples.jsonl").exists()
    report = postprocess(raw, out, _settings(raw), workers=2, progress=False)
    assert report.done_before >= done_at_kill and report.done_now == total - report.done_before
    assert files_of(out) == files_of(straight)


def _settings(raw: Path):
    import argparse

    from edge.cli.postprocess import register, settings_from_args

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["postprocess", str(raw), "--out", "x", *ARGS])
    return settings_from_args(args, Dataset.open(raw).manifest)


def test_ray_gives_the_same_bytes(pp_raw, straight, tmp_path):
    ray = pytest.importorskip("ray")
    raw, _ = pp_raw
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        report = postprocess(
            raw, tmp_path / "ray", _settings(raw), engine="ray", workers=2, progress=False
        )
    finally:
        ray.shutdown()
    assert report.engine == "ray" and report.done_now == len(Dataset.open(raw))
    assert files_of(tmp_path / "ray") == files_of(straight)


def test_focal_zoom_records_carry_their_intrinsics(pp_raw, tmp_path):
    raw, _ = pp_raw
    from dataclasses import replace

    settings = replace(_settings(raw), zoom_mode="focal", rotations_deg=())
    postprocess(raw, tmp_path / "f", settings, workers=1, progress=False, limit=None)
    ds = Dataset.open(tmp_path / "f")
    zoomed = [i for i, r in enumerate(ds) if r.derived["zoom"] != 1.0]
    assert zoomed
    for i in zoomed:
        rec, src_k = ds[i], ds.intrinsics
        k = ds.record_intrinsics(i)
        assert rec.intrinsics is not None and k is rec.intrinsics
        np.testing.assert_allclose(k.fx, src_k.fx * rec.derived["zoom"])
        np.testing.assert_allclose(k.K[:2, 2], src_k.K[:2, 2])
        src = Dataset.open(raw)
        s = next(r for r in src if r.index == rec.derived["source_index"])
        np.testing.assert_allclose(rec.sample.pose.position, s.sample.pose.position, atol=1e-9)


@pytest.mark.parametrize(
    "case, message",
    [
        ("not a dataset", "not a WatchPose dataset"),
        ("out holds a dataset", "holds another dataset"),
        ("bad method", "postprocess.inpaint must be one of"),
        ("bad engine", "--engine must be one of"),
        ("out not empty", "not empty and holds no dataset"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(pp_raw, tmp_path, capsys, case, message):
    raw, truth = pp_raw
    src, out, extra = str(raw), str(tmp_path / "out"), []
    if case == "not a dataset":
        src = str(truth)
    elif case == "out holds a dataset":
        out = str(raw.parent / "raw")  # another dataset's folder (here: a raw one)
        src = str(tmp_path / "copy")
        import shutil

        shutil.copytree(raw, src)
    elif case == "bad method":
        extra = ["--inpaint", "csh"]
    elif case == "bad engine":
        extra = ["--engine", "spark"]
    else:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "notes.txt").write_text("mine")
    assert main(["postprocess", src, "--out", out, "--no-progress", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
