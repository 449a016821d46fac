"""A full disk stops the session with a clear message and leaves a valid dataset.

Two ways to hit ``ENOSPC`` through the real sink: a 1 MiB tmpfs (needs ``mount``; the
variant is skipped where mounting is not permitted) and an ``OSError(ENOSPC)`` injected
through the sink's documented ``_write_bytes`` seam (on images, on the journal after a
partial write, on the manifest at close). Plus the low-water mark and the ``disk_low``
alert.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from edge.dataset.format import (
    IMAGES_DIR,
    JOURNAL_NAME,
    MANIFEST_NAME,
    TEMP_PREFIX,
    Dataset,
    read_journal,
)
from edge.errors import SessionAbort
from edge.host.hookspecs import PluginContext, hookimpl
from edge.host.loop import TrackingOnly
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.rig import nestmarker
from edge.types import CameraPose, Frame, Intrinsics, Sample
from plugins.dataset.journal import write_all

W, H = 96, 64


def info_for(out: Path) -> SessionInfo:
    return SessionInfo(
        "s1",
        time.time(),
        "sim",
        "aruco",
        ["dataset"],
        Intrinsics.from_fov(W, H, 60.0),
        nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7),
        out,
        {"collect": {"rho": 0.5}},
    )


def sample_frame(i: int, noise: bool = False) -> tuple[Sample, Frame]:
    if noise:  # incompressible: PNG about as big as the raw pixels
        image = np.random.default_rng(i).integers(0, 256, (H, W, 3), dtype=np.uint8)
    else:
        image = np.full((H, W, 3), i % 256, dtype=np.uint8)
    pose = CameraPose(np.array([0.01 * i, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    return Sample(frame_index=i, t_ns=i, pose=pose), Frame(image, i, None, "sim", i)


def open_sink(out: Path, host: PluginHost | None = None, **options):
    host = host or PluginHost(load=["dataset"])
    opts = {"min_free_mb": 0.0, "warn_free_mb": 0.0, **options}
    sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=out), opts)
    sink.open(info_for(out))
    return sink


def assert_valid(out: Path, n: int) -> Dataset:
    """Loads with exactly ``n`` samples, every image decodes, nothing half-written."""
    ds = Dataset.open(out)
    assert [r.index for r in ds] == list(range(n))
    for i in range(n):
        img = ds.load_image(i)
        assert img.shape == (H, W, 3)
    assert not ds.report.torn_tail and not ds.report.missing and not ds.report.temp_files
    assert not ds.report.orphans
    journal = (out / JOURNAL_NAME).read_bytes()
    if n:
        assert journal.endswith(b"\n")  # no torn last line
    else:
        assert journal == b""
    assert not [f for f in os.listdir(out) if f.startswith(TEMP_PREFIX)]
    json.loads((out / MANIFEST_NAME).read_text())
    return ds


class FailAfter:
    """Replacement for ``DatasetSink._write_bytes``: the first ``ok`` calls write, the
    next ones write ``partial`` of the bytes and then raise ``OSError(ENOSPC)``."""

    def __init__(self, ok: int, partial: float = 0.0) -> None:
        self.ok = ok
        self.partial = partial
        self.calls = 0

    def __call__(self, fd: int, data: bytes) -> None:
        self.calls += 1
        if self.calls <= self.ok:
            write_all(fd, data)
            return
        if self.partial:
            write_all(fd, data[: int(len(data) * self.partial)])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_injected_enospc_on_image(tmp_path):
    out = tmp_path / "ds"
    sink = open_sink(out)
    sink._write_bytes = FailAfter(ok=2 * 4, partial=0.5)  # 4 samples = 4 images + 4 lines
    for i in range(4):
        sink.on_sample(*sample_frame(i))
    with pytest.raises(SessionAbort) as err:
        sink.on_sample(*sample_frame(4))
    msg = str(err.value)
    assert msg.startswith("disk full: cannot write image images/000004.png in ")
    assert str(out) in msg and "MB free" in msg and "keeps 4 samples" in msg
    with pytest.raises(SessionAbort, match="disk full"):  # stays stopped
        sink.on_sample(*sample_frame(5))
    sink.close(SessionSummary("s1", end_reason="aborted"))  # manifest write fails: kept
    ds = assert_valid(out, 4)
    assert ds.sessions[0]["end_reason"] is None  # the manifest written at open survived


def test_injected_enospc_on_journal_after_partial_write(tmp_path):
    out = tmp_path / "ds"
    sink = open_sink(out)
    sink._write_bytes = FailAfter(ok=2 * 3 + 1, partial=0.6)  # sample 3's image is written
    for i in range(3):
        sink.on_sample(*sample_frame(i))
    before = (out / JOURNAL_NAME).read_bytes()
    with pytest.raises(SessionAbort, match=r"disk full: cannot write the journal line of sample 3"):
        sink.on_sample(*sample_frame(3))
    # the half-written line was cut back and the unreferenced image removed
    assert (out / JOURNAL_NAME).read_bytes() == before
    assert not (out / IMAGES_DIR / "000003.png").exists()
    del sink._write_bytes  # space is back (the class method again) for the manifest at close
    sink.close(SessionSummary("s1", end_reason="aborted"))
    ds = assert_valid(out, 3)
    assert ds.sessions[0]["end_reason"].startswith("disk full")
    assert ds.sessions[0]["samples"] == 3


def test_low_water_mark_stops_before_writing(tmp_path):
    out = tmp_path / "ds"
    sink = open_sink(out)
    sink.on_sample(*sample_frame(0))
    sink.min_free_mb = sink.free_mb() + 1e6  # the disk is "nearly full" from now on
    with pytest.raises(SessionAbort, match=r"disk full: .*low-water mark min_free_mb") as err:
        sink.on_sample(*sample_frame(1))
    assert str(out) in str(err.value) and "MB free" in str(err.value)
    sink.close(SessionSummary("s1"))
    assert_valid(out, 1)


class AlertCatcher:
    def __init__(self) -> None:
        self.alerts = []
        self.threads = []

    @hookimpl
    def watchpose_warning_raised(self, alert):
        self.alerts.append(alert)
        self.threads.append(threading.current_thread().name)


def test_disk_low_alert_is_returned_not_fired_by_the_sink(tmp_path):
    host = PluginHost(load=["dataset"])
    catcher = AlertCatcher()
    host.register(catcher, name="catcher")
    out = tmp_path / "ds"
    sink = open_sink(out, host=host, warn_free_mb=1e9)
    alerts = sink.on_sample(*sample_frame(0))
    assert [a.code for a in alerts] == ["disk_low"] and "disk nearly full" in alerts[0].message
    assert catcher.alerts == []  # the sink hands alerts back; the loop fires them
    assert sink.on_sample(*sample_frame(1)) == []  # not repeated while it stays low
    sink.close(SessionSummary("s1"))
    assert_valid(out, 2)


def test_the_loop_fires_a_sinks_alert_once_on_the_processing_thread(tmp_path):
    """An alert a sink returns (on its own thread) reaches ``watchpose_warning_raised``
    through the loop, fired on the processing thread as the hook specification says."""
    from edge.host import config as config_mod
    from edge.host.loop import Session
    from edge.host.parts import build_parts

    host = PluginHost(load=["dataset"])
    host.register(NoiseCameraPlugin(), name="noise")
    catcher = AlertCatcher()
    host.register(catcher, name="catcher")
    out = tmp_path / "ds"
    cfg = config_mod.from_dict(
        {
            "session": {"camera": "noise", "sinks": ["dataset"], "out": str(out)},
            "sink": {"dataset": {"min_free_mb": 0.0, "warn_free_mb": 1e9}},
            "camera": {"noise": {"n": 5}},
        }
    )
    session = Session(
        host, cfg, build_parts(host, cfg), processor_factory=lambda info: KeepEveryFrame()
    )
    summary = session.run()
    assert summary.accepted == 5
    assert [a.code for a in catcher.alerts] == ["disk_low"]
    assert catcher.threads == [threading.main_thread().name]
    assert_valid(out, 5)


@pytest.fixture
def tiny_tmpfs(tmp_path):
    mnt = tmp_path / f"tmpfs-{uuid.uuid4().hex[:8]}"
    mnt.mkdir()
    try:
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot run mount: {exc}")
    if done.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False, timeout=10)


@pytest.mark.parametrize("fsync", [True, False])
def test_real_full_tmpfs(tiny_tmpfs, fsync):
    out = tiny_tmpfs / "ds"
    sink = open_sink(out, fsync=fsync)
    written = 0
    with pytest.raises(SessionAbort) as err:
        for i in range(200):  # 200 × ~18 KiB ≫ 1 MiB
            sink.on_sample(*sample_frame(i, noise=True))
            written += 1
    msg = str(err.value)
    assert msg.startswith("disk full: cannot write ") and str(out) in msg and "MB free" in msg
    assert f"keeps {written} samples" in msg and "low-water" not in msg
    assert written > 10
    sink.close(SessionSummary("s1", end_reason=msg))
    ds = assert_valid(out, written)
    scan = read_journal(out / JOURNAL_NAME)
    assert len(scan.objects) == written and not scan.bad_lines
    for k in range(written):
        np.testing.assert_array_equal(ds.load_image(k), sample_frame(k, noise=True)[1].image)


def test_real_tmpfs_low_water_mark(tiny_tmpfs):
    out = tiny_tmpfs / "ds"
    sink = open_sink(out, min_free_mb=0.5)
    written = 0
    with pytest.raises(SessionAbort, match="low-water mark min_free_mb = 0.5 MB"):
        for i in range(200):
            sink.on_sample(*sample_frame(i, noise=True))
            written += 1
    assert sink.free_mb() >= 0.5
    sink.close(SessionSummary("s1"))
    assert_valid(out, written)
    assert 10 < written < 40


class NoiseCamera:
    """An in-process camera: ``n`` frames of incompressible noise, then end of stream."""

    live = False

    def __init__(self, ctx, n: int = 200) -> None:
        self.n = n
        self.i = 0

    def open(self) -> Intrinsics:
        return Intrinsics.from_fov(W, H, 60.0)

    def read(self) -> Frame | None:
        if self.i >= self.n:
            return None
        self.i += 1
        return sample_frame(self.i - 1, noise=True)[1]

    def close(self) -> None:
        pass


class NoiseCameraPlugin:
    @hookimpl
    def watchpose_register_cameras(self):
        from edge.host.hookspecs import Registration

        return [Registration("noise", NoiseCamera, "noise frames (test)")]


class KeepEveryFrame(TrackingOnly):
    """A processor that keeps every frame as a sample (the gates are not under test)."""

    keeps_samples = True

    def process(self, frame, tracking):
        from edge.host.session_info import FrameResult

        return FrameResult(tracking=tracking, sample=sample_frame(frame.index)[0])


def test_full_disk_through_the_frame_loop(tiny_tmpfs):
    """The real loop: the sink's SessionAbort ends the session with the disk-full message
    as its end reason, the sink is closed, and the dataset is valid."""
    from edge.host import config as config_mod
    from edge.host.loop import Session
    from edge.host.parts import build_parts

    out = tiny_tmpfs / "ds"
    host = PluginHost(load=["dataset"])
    host.register(NoiseCameraPlugin(), name="noise")
    cfg = config_mod.from_dict(
        {
            "session": {"camera": "noise", "sinks": ["dataset"], "out": str(out)},
            "sink": {"dataset": {"min_free_mb": 0.0, "warn_free_mb": 0.0}},
        }
    )
    session = Session(
        host, cfg, build_parts(host, cfg), processor_factory=lambda info: KeepEveryFrame()
    )
    summary = session.run()
    assert "disk full" in summary.end_reason and str(out) in summary.end_reason
    ds = Dataset.open(out)
    n = len(ds)
    assert 10 < n < summary.accepted
    assert_valid(out, n)
    assert ds.sessions[0]["session_id"] == summary.session_id
    record = ds.sessions[0]
    if record["end_reason"] is None:
        # the full disk refused the manifest's rewrite at close: the one of open stands
        assert record["samples"] == 0 and record["ended_unix_s"] is None
    else:
        assert record["samples"] == n and "disk full" in record["end_reason"]
