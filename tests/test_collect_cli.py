"""Issue 9: ``watchpose collect`` as a first user types it — what it picks for them, what
it refuses before the session starts, and how it ends (replayed frames: cheap and real)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.cli import main
from edge.cli.app import build_parser
from edge.dataset.format import MANIFEST_NAME, Dataset
from edge.errors import ConfigError
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext, hookimpl
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import Frame, Intrinsics, Tracking

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plain_frames(tmp_path_factory) -> Path:
    """25 smooth frames without a marker (cheap to track: nothing that looks like one)."""
    folder = tmp_path_factory.mktemp("plain")
    ramp = np.tile(np.linspace(40, 200, 160, dtype=np.uint8), (120, 1))
    for i in range(25):
        cv2.imwrite(str(folder / f"{i:06d}.png"), np.dstack([np.roll(ramp, i, axis=1)] * 3))
    return folder


@pytest.fixture
def replay(plain_frames: Path, tmp_path: Path) -> list[str]:
    """``collect`` arguments replaying the 25 frames (no marker in them) with intrinsics."""
    intr = tmp_path / "intr.json"
    Intrinsics.from_fov(160, 120, 60.0).save(intr)
    return ["collect", "--camera", "replay", "--set", f"camera.replay.path={plain_frames}",
            "--tracker", "aruco", "--intrinsics", str(intr)]  # fmt: skip


def test_out_alone_writes_a_dataset_and_an_empty_one_does_not_block_the_rerun(
    replay, tmp_path, capsys
):
    """``--out DIR`` without ``--sink dataset`` writes the dataset (it kept nothing here:
    no marker in the frames) and the rerun on the same folder is not refused. What was
    chosen for the user is said once the session has opened, before what opening did."""
    out = tmp_path / "ds"
    argv = [*replay, "--out", str(out), "--max-frames", "3"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    said = err.index(f"--out {out}: the dataset sink writes the kept samples there")
    assert said < err.index(f"dataset {out}: created at sample index 0")
    assert (out / MANIFEST_NAME).is_file() and len(Dataset.open(out)) == 0
    assert main(argv) == 0
    assert "already holds a dataset" not in capsys.readouterr().err
    assert len(Dataset.open(out).sessions) == 1  # started anew: the empty one is replaced


def test_no_tracker_takes_the_cameras_marker_or_asks_for_one(frames_dir):
    host = PluginHost(load=["sim", "replay", "aruco", "apriltag"])
    for rig, tracker in (("", "aruco"), ("apriltag", "apriltag")):
        cfg = config_mod.from_dict({"session": {"camera": "sim"}, "camera": {"sim": {"rig": rig}}})
        parts = build_parts(host, cfg, need_tracker=True)
        assert parts.tracker_name == cfg.session.tracker == tracker
        assert parts.tracker is not None
    cfg = config_mod.from_dict(
        {"session": {"camera": "replay"}, "camera": {"replay": {"path": str(frames_dir)}}}
    )
    with pytest.raises(ConfigError, match=r"no tracker: give --tracker NAME \(installed: "):
        build_parts(host, cfg, need_tracker=True)
    assert build_parts(host, cfg).tracker is None  # only collect asks for one


class CtrlC:
    """Presses Ctrl-C on the third frame: the KeyboardInterrupt comes on the processing
    thread (the main thread, where a SIGINT lands) while the session runs."""

    @hookimpl
    def watchpose_frame_tracked(self, frame, tracking):
        if frame.index == 2:
            raise KeyboardInterrupt


def run_with(host: PluginHost, argv: list[str]) -> int:
    args = build_parser(host).parse_args(argv)
    args.host = host
    return args.func(args)


def test_ctrl_c_exits_130_after_the_summary(replay, tmp_path, capsys):
    host = PluginHost()
    host.register(CtrlC(), "ctrl-c")
    summary = tmp_path / "s.json"
    assert run_with(host, [*replay, "--summary-json", str(summary)]) == 130
    out = capsys.readouterr().out
    assert "ended: interrupted (Ctrl-C)" in out  # the summary is printed first
    s = json.loads(summary.read_text())
    assert s["processed"] == 3 and s["captured"] == s["processed"] + s["dropped"]


def test_log_level_after_the_command_and_debug_tells_each_frame(replay, capsys):
    assert main([*replay, "--max-frames", "3", "--log-level", "debug"]) == 0
    err = capsys.readouterr().err
    for i in range(3):
        assert f"frame {i}: 0 marker(s), no rig pose; rejected: not_tracked" in err
    assert "plugin 'replay' loaded from plugins.replay" in err
    assert main([*replay, "--max-frames", "3", "--log-level", "warning"]) == 0
    assert capsys.readouterr().err == ""


def test_status_line_names_the_total(replay, capsys):
    argv = [*replay, "--set", "session.status_interval_s=0.001", "--max-frames", "20"]
    assert main(argv) == 0
    lines = [line.split("watchpose.loop: ", 1)[1] for line in capsys.readouterr().err.splitlines()
             if "watchpose.loop: frames " in line]  # fmt: skip
    assert lines and all(line.split()[1].endswith("/20") for line in lines), lines
    assert all(", ETA " in line for line in lines)


@pytest.fixture(scope="module")
def live_view_recording(tmp_path_factory) -> Path:
    """A video written by the ``live-view`` sink itself (MJPEG AVI, 30 frames of 320×240)
    with no intrinsics beside it: what issue 9's segfault replayed."""
    folder = tmp_path_factory.mktemp("recording")
    host = PluginHost(load=["live-view"])
    sink = host.create("sink", "live-view", PluginContext(host=host, out_dir=folder), {})
    sink.open(SessionInfo("rec", 0.0, "sim", "aruco", ["live-view"], None, None, folder, {}))
    for i in range(30):
        image = np.full((240, 320, 3), 90, np.uint8)
        cv2.rectangle(image, (20 + 5 * i, 60), (80 + 5 * i, 120), (255, 255, 255), -1)
        frame = Frame(image, i * 100_000_000, None, "sim", i)
        sink.on_frame(frame, FrameResult(tracking=Tracking()))
    sink.close(SessionSummary("rec"))
    return folder / "live_view.avi"


def test_a_live_view_recording_is_refused_without_intrinsics(live_view_recording, tmp_path, capfd):
    """The issue's reproduction (it exited 139 after ten tracker errors): refused before
    the session starts, one line naming --intrinsics (stderr read at the file descriptor:
    OpenCV's own output would show), nothing created."""
    out = tmp_path / "X"
    argv = ["collect", "--camera", "replay", "--set", f"camera.replay.path={live_view_recording}",
            "--tracker", "aruco", "--sink", "dataset", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert capfd.readouterr().err.splitlines() == [
        "watchpose: error: camera 'replay' gives no intrinsics: pass --intrinsics FILE (JSON "
        "or OpenCV YAML, see the README; `watchpose calibrate-camera` makes one)"
    ]
    assert not out.exists()


def test_a_live_view_recording_with_intrinsics_runs_to_its_end(live_view_recording, tmp_path):
    intr = tmp_path / "intr.json"
    Intrinsics.from_fov(320, 240, 65.0).save(intr)
    summary = tmp_path / "not-yet" / "s.json"  # its folder is made (as --out's would be)
    argv = ["--log-level", "warning", "collect", "--camera", "replay", "--set",
            f"camera.replay.path={live_view_recording}", "--tracker", "aruco", "--sink",
            "dataset", "--out", str(tmp_path / "X"), "--intrinsics", str(intr),
            "--summary-json", str(summary)]  # fmt: skip
    assert main(argv) == 0
    s = json.loads(summary.read_text())
    assert s["end_reason"] == "end of stream" and s["processed"] == 30
    assert s["plugin_errors"] == {}


def test_intrinsics_of_another_size_are_scaled_or_refused(plain_frames, tmp_path, capsys):
    """``--intrinsics`` calibrated at another resolution is scaled to the 160×120 frames
    when the aspect ratio is the same, and refused (exit 2, one line) when it is not."""
    argv = ["collect", "--camera", "replay", "--set", f"camera.replay.path={plain_frames}",
            "--tracker", "aruco", "--max-frames", "2", "--intrinsics"]  # fmt: skip
    Intrinsics.from_fov(320, 240, 60.0).save(tmp_path / "double.json")
    assert main([*argv, str(tmp_path / "double.json")]) == 0
    assert "intrinsics of 320×240 scaled to the camera's 160×120 frames" in capsys.readouterr().err
    Intrinsics.from_fov(200, 100, 60.0).save(tmp_path / "wide.json")
    assert main(["--log-level", "warning", *argv, str(tmp_path / "wide.json")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "watchpose: error: the intrinsics are for 200×100 images, camera 'replay' gives "
        "160×120 (another aspect ratio): pass --intrinsics FILE calibrated at 160×120"
    ]
