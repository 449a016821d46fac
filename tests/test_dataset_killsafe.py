"""``kill -9`` at random moments: every sample reported durable survives, and the dataset
loads. A child process writes samples through the real sink (``plugins.dataset`` built by
``PluginHost``) and prints ``durable N`` after each ``on_sample`` returns; the parent
SIGKILLs it after a random delay, opens the dataset, checks it, and starts the next child
with ``--resume`` semantics on the same folder."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from edge import geometry
from edge.dataset.format import JOURNAL_NAME, Dataset, read_journal

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import sys, time
from pathlib import Path
import numpy as np
from edge import geometry
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.rig import nestmarker
from edge.host.session_info import SessionInfo
from edge.types import CameraPose, Frame, Intrinsics, Sample

out, session, fsync = Path(sys.argv[1]), sys.argv[2], sys.argv[3] == "1"
W, H = 128, 96

def image(i):
    yy, xx = np.mgrid[0:H, 0:W]
    return np.dstack([(xx + i) % 256, (yy * 3 + i) % 256, np.full_like(xx, i % 251)]).astype(np.uint8)

def pose(i):
    return CameraPose(np.array([0.001 * i, 0.5, 1.0]), geometry.quat_from_matrix(
        geometry.rodrigues(np.array([0.0, 0.0, 0.01 * i]))))

host = PluginHost(load=["dataset"])
sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=out),
                   {"fsync": fsync, "min_free_mb": 0.0, "warn_free_mb": 0.0})
resume = (out / "manifest.json").exists()
sink.open(SessionInfo(session, time.time(), "sim", "aruco", ["dataset"],
                      Intrinsics.from_fov(W, H, 60.0),
                      nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7), out,
                      {"collect": {"rho": 0.5}}, resume=resume))
print("open", sink.next_index, flush=True)
while True:
    i = sink.next_index
    s = Sample(frame_index=i, t_ns=i * 1000, pose=pose(i), shell_m=1.0,
               viewpoint=np.array([0.0, 0.0, 1.0]), tracker="aruco", elements=("big",))
    sink.on_sample(s, Frame(image(i), i * 1000, None, "sim", i))
    print("durable", s.index, flush=True)
"""


def expected_image(i: int, w: int = 128, h: int = 96) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    return np.dstack([(xx + i) % 256, (yy * 3 + i) % 256, np.full_like(xx, i % 251)]).astype(
        np.uint8
    )


def run_and_kill(out: Path, session: str, fsync: bool, delay_s: float, after_open: bool):
    """Start a child, SIGKILL it ``delay_s`` after it opened the dataset (or after spawn),
    return (opened, durable indices printed before the kill)."""
    env = dict(os.environ)
    env.pop("WATCHPOSE_LOAD_PLUGINS", None)
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out), session, "1" if fsync else "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=REPO,
        env=env,
        text=True,
    )
    lines: list[str] = []
    opened = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.strip())
            if line.startswith("open"):
                opened.set()

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    if after_open:
        assert opened.wait(30), f"child never opened the dataset: {proc.stderr.read()}"
    time.sleep(delay_s)
    if proc.poll() is not None:
        pytest.fail(f"child exited on its own ({proc.returncode}): {proc.stderr.read()[-2000:]}")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    t.join(10)
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    durable = [int(x.split()[1]) for x in lines if x.startswith("durable ")]
    return any(x.startswith("open") for x in lines), durable


def check_dataset(out: Path, reported: set[int]) -> Dataset:
    ds = Dataset.open(out)
    indices = [r.index for r in ds]
    assert indices == list(range(len(ds))), "indices are contiguous from 0"
    assert reported <= set(indices), f"lost durable samples: {sorted(reported - set(indices))}"
    assert not ds.report.missing and not ds.report.bad_lines and not ds.report.duplicates
    assert len(ds.report.orphans) <= 1 and len(ds.report.temp_files) <= 1
    # the raw journal, independently of the reader: every complete line names a real image
    scan = read_journal(out / JOURNAL_NAME)
    assert len(scan.objects) == len(ds)
    for obj in scan.objects:
        assert (out / obj["image"]).is_file()
    poses = ds.poses("mm")
    for k, rec in enumerate(ds):
        np.testing.assert_array_equal(ds.load_image(k), expected_image(rec.index))
        np.testing.assert_allclose(poses[k, :3], [rec.index, 500.0, 1000.0], atol=1e-9)
        want_q = geometry.quat_from_matrix(geometry.rodrigues(np.array([0, 0, 0.01 * rec.index])))
        np.testing.assert_allclose(poses[k, 3:], want_q, atol=1e-12)
    return ds


@pytest.mark.slow
def test_sigkill_at_random_moments_loses_nothing_durable(tmp_path):
    out = tmp_path / "ds"
    rnd = random.Random(20261213)
    reported: set[int] = set()
    opened_sessions = 0
    stats = {"torn_tail": 0, "orphan": 0, "temp": 0}
    # one kill during start-up (imports / open), then kills at random moments of writing,
    # with and without fsync
    plan = [(False, 0.3, False)] + [(i % 3 != 2, rnd.uniform(0.0, 0.25), True) for i in range(7)]
    for k, (fsync, delay, after_open) in enumerate(plan):
        opened, durable = run_and_kill(out, f"kill{k}", fsync, delay, after_open)
        opened_sessions += opened
        reported.update(durable)
        if not (out / "manifest.json").exists():
            assert not opened and not durable
            continue
        ds = check_dataset(out, reported)
        stats["torn_tail"] += ds.report.torn_tail
        stats["orphan"] += bool(ds.report.orphans)
        stats["temp"] += bool(ds.report.temp_files)
        assert len(ds.sessions) == opened_sessions
    assert len(reported) > 10, "the children wrote samples before being killed"
    print(f"kills: {len(plan)}, durable samples reported: {len(reported)}, leftovers: {stats}")

    # a last, clean session (in this process) continues the dataset and leaves it tidy:
    # the torn tail is cut, temp files removed, an orphan's index reused
    from edge.host.hookspecs import PluginContext
    from edge.host.registry import PluginHost
    from edge.host.session_info import SessionInfo, SessionSummary
    from edge.rig import nestmarker
    from edge.types import CameraPose, Frame, Intrinsics, Sample

    host = PluginHost(load=["dataset"])
    sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=out), {})
    rig = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7)
    info = SessionInfo(
        "final",
        time.time(),
        "sim",
        "aruco",
        ["dataset"],
        Intrinsics.from_fov(128, 96, 60.0),
        rig,
        out,
        {"collect": {"rho": 0.5}},
        resume=True,
    )
    sink.open(info)
    n0 = sink.next_index
    assert n0 == len(Dataset.open(out))
    for i in range(n0, n0 + 3):
        q = geometry.quat_from_matrix(geometry.rodrigues(np.array([0, 0, 0.01 * i])))
        s = Sample(frame_index=i, t_ns=i, pose=CameraPose(np.array([0.001 * i, 0.5, 1.0]), q))
        sink.on_sample(s, Frame(expected_image(i), i, None, "sim", i))
    sink.close(SessionSummary("final", end_reason="done"))
    ds = check_dataset(out, reported | {n0, n0 + 1, n0 + 2})
    assert ds.report.clean, ds.report.lines()
    assert ds.sessions[-1]["session_id"] == "final" and ds.sessions[-1]["samples"] == 3
