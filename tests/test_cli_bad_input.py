"""Issue 9: every sub-command takes bad input the same way — one line on stderr, exit code
2, no traceback, nothing written.

The commands are walked from the built parser (host and plugin ones): every flag that
converts its value gets one it cannot convert, every flag with choices one outside them,
every command an unknown flag; then :data:`CASES` gives each command the bad values a
person types (negative counts, missing and unreadable files, unknown names, a folder that
is taken). A command without a case fails :func:`test_every_command_has_bad_value_cases`,
so a new one cannot slip through. Everything runs in-process through
:func:`edge.cli.main` with the current folder in a scratch directory that must stay as it
was.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import write_tiny_dataset

from edge.cli import main
from edge.cli.app import UsageError, build_parser, subcommands
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.types import Intrinsics

PARSER = build_parser()  # the command line as main() builds it (host and plugin commands)


def leaf_commands() -> list[tuple[str, argparse.ArgumentParser]]:
    """Every sub-command that runs something (``config show``, not ``config``)."""
    return [(n, p) for n, p in subcommands(PARSER) if p.get_default("func") is not None]


def all_commands() -> list[str]:
    return [n for n, _ in subcommands(PARSER)]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A scratch folder with what the cases point at: a regular file (``a-file``, so
    ``a-file/x`` can never be created), malformed JSON, an image without markers, a
    folder of frames without intrinsics, an intrinsics file and a dataset with samples."""
    root = tmp_path_factory.mktemp("bad-input")
    (root / "a-file").write_text("not a folder\n")
    (root / "bad.json").write_text("{not json\n")
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    cv2.imwrite(str(root / "photo.png"), image)
    square = np.full((200, 200), 255, np.uint8)  # an ARToolKit-style marker to learn
    square[40:160, 40:160] = 0
    square[70:130, 70:130] = 255
    square[75:95, 75:95] = 0
    cv2.imwrite(str(root / "square.png"), square)
    (root / "frames").mkdir()
    cv2.imwrite(str(root / "frames" / "000000.png"), image)
    Intrinsics.from_fov(160, 120, 60.0).save(root / "intr.json")
    (root / "board.charuco.json").write_text(
        '{"format": "watchpose-charuco/1", "squares": [5, 4], "square_mm": 30.0, '
        '"marker_mm": 22.0, "dictionary": "DICT_5X5_100", "legacy": false}\n'
    )
    write_tiny_dataset(root / "ds")
    return root


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
    }


def refuses(argv: list[str], inputs: Path, capfd, monkeypatch) -> str:
    """Run ``watchpose ARGV`` in ``inputs``; assert exit 2, exactly one stderr line (the
    error), nothing on stdout (a driver's chatter neither), no traceback, nothing
    written; return that line."""
    monkeypatch.chdir(inputs)
    before = snapshot(inputs)
    capfd.readouterr()
    rc = main(argv)  # at the default log level: what a person sees
    out, err = capfd.readouterr()
    assert "Traceback" not in err, err
    assert rc == 2, (argv, rc, err)
    assert out == "", out
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("watchpose: error: "), err
    assert snapshot(inputs) == before, f"{argv} wrote into the folder"
    return lines[0]


# -- walked from the parser ------------------------------------------------------------


def _converting(action: argparse.Action) -> bool:
    """A flag whose value is converted by a ``type`` that refuses ``"abc"``."""
    if not action.option_strings or action.type is None or action.nargs == 0:
        return False
    try:
        action.type("abc")
    except (TypeError, ValueError):
        return True
    return False


def parser_cases() -> list[tuple[str, list[str]]]:
    """Per command: an unknown flag, the first flag that converts its value given one it
    cannot convert, the first flag with choices given another (argparse's errors all take
    the one path of :class:`edge.cli.app.Parser`)."""
    out = []
    for name, parser in leaf_commands():
        path = name.split()
        out.append((name, [*path, "--no-such-flag"]))
        converting = [a for a in parser._actions if _converting(a)]
        if converting:
            out.append((name, [*path, converting[0].option_strings[0], "abc"]))
        choosing = [a for a in parser._actions
                    if a.option_strings and a.choices and a.dest != "log_level"]  # fmt: skip
        if choosing:
            out.append((name, [*path, choosing[0].option_strings[0], "no-such-choice"]))
    return out


PARSER_CASES = parser_cases()


@pytest.mark.parametrize(
    ("command", "argv"), PARSER_CASES, ids=[" ".join(argv) for _, argv in PARSER_CASES]
)
def test_unparsable_values_are_one_line(command, argv):
    """Parsed by the built parser (cheap: no plugin host per case); that main() prints a
    parse error as its one line, exit 2, the cases below and
    :func:`test_a_missing_sub_command_is_one_line` show."""
    with pytest.raises(UsageError) as refused:
        PARSER.parse_args(argv)
    line = str(refused.value)
    assert "\n" not in line and line.startswith(f"{command}: "), line
    assert line.endswith(f"(see `watchpose {command} --help`)"), line


@pytest.mark.parametrize("argv", [[], ["config"], ["marker"], ["sim"]], ids=str)
def test_a_missing_sub_command_is_one_line(argv, inputs, capfd, monkeypatch):
    assert "the following arguments are required: " in refuses(argv, inputs, capfd, monkeypatch)


# -- what a person types ----------------------------------------------------------------

REPLAY = ["--camera", "replay", "--set", "camera.replay.path=frames"]
SESSION = [*REPLAY, "--tracker", "aruco", "--intrinsics", "intr.json"]
PTY = ["sim", "imu-pty", "--duration", "0.05"]  # a case that fails to fail ends soon
BOARD = ["calibrate-camera", "--board", "board.charuco.json", "--images", "photo.png"]
SERVE = ["serve", "--once", "--port", "0"]  # any free port, if a case got the page up

CASES: list[tuple[list[str], str]] = [
    (["plugins", "extra"], "plugins: unrecognized arguments: extra"),
    (["config", "show", "--set", "camera.replay.speed=2"], "unknown key 'camera.replay.speed'"),
    (["config", "show", "--set", "tracker.nosuch.x=1"], "tracker 'nosuch', which is not installed"),
    (["config", "show", "--set", "session.max_frames=-5"], "session.max_frames (--max-frames)"),
    (["config", "show", "--config", "missing.toml"], "missing.toml: cannot read"),
    (["config", "show", "--camera", "nosuch"], "no camera plugin named 'nosuch'"),
    (["collect", "--lambda", "abc"], "--lambda: expected comma-separated numbers, got 'abc'"),
    (["collect", "--shells=abc"], "--shells: expected comma-separated numbers, got 'abc'"),
    (["collect", "--shells", ","], "--shells: expected comma-separated numbers"),
    (["collect", "--max-frames", "-5"], "must be ≥ 0 (0 = no limit), got -5"),
    (["collect", "--duration", "-3"], "session.duration_s (--duration) must be ≥ 0"),
    (["collect", "--rho", "2"], "collect.rho (--rho) is a blur value in (0, 1]"),
    (["collect", "--set", "camera.sim.width=abc"], "camera.sim.width: expected an integer"),
    (["collect", "--set", "camera.sim.nope=1"], "unknown key 'camera.sim.nope'; valid keys for"),
    (["collect", "--set", "=1"], "override key '' needs a table and a key, e.g. session.max_"),
    (["collect", "--hfov", "60"], "unrecognized arguments: --hfov 60"),  # a track-only flag
    (["collect", "--camera", "nosuch"], "no camera plugin named 'nosuch'"),
    (["collect", "--tracker", "nosuch"], "no tracker plugin named 'nosuch'"),
    (["collect", "--sink", "nosuch"], "no sink plugin named 'nosuch'"),
    (["collect", "--motion-source", "nosuch"], "no motion_source plugin named 'nosuch'"),
    (["collect", "--scene", "nosuch"], "nosuch"),
    (["collect", "--intrinsics", "missing.json"], "--intrinsics: missing.json: no such file"),
    (["collect", "--intrinsics", "bad.json"], "--intrinsics: bad.json: cannot read"),
    (["collect", "--rig", "missing.json"], "rig file missing.json: cannot read"),
    (
        ["collect", "--summary-json", "a-file/s.json"],
        "--summary-json a-file/s.json: cannot create it",
    ),
    (["collect", "--camera", "replay"], "camera.replay.path is required"),
    (["collect", *REPLAY, "--tracker", "aruco"], "gives no intrinsics: pass --intrinsics FILE"),
    (["collect", *REPLAY, "--intrinsics", "intr.json"], "no tracker: give --tracker NAME"),
    (["collect", *SESSION, "--sink", "dataset"], "needs an output folder: pass --out DIR"),
    (["collect", *SESSION, "--out", "a-file/ds"], "a-file/ds: cannot create"),
    (["collect", *SESSION, "--out", "a-file"], "--out a-file: is a file, not a folder"),
    (["collect", *SESSION, "--out", "ds"], "ds already holds a dataset (2 samples)"),
    (["collect", *SESSION, "--out", "no-ds", "--resume"], "--resume: no-ds holds no dataset"),
    (["coverage"], "coverage needs a DATASET folder"),
    (["coverage", "no-ds"], "no-ds: not a WatchPose dataset"),
    (["coverage", "ds", "--shells", "abc"], "--shells must be comma-separated metres"),
    (["coverage", "ds", "--size", "10"], "--size must be at least 64 pixels"),
    (["coverage", "ds", "--reach", "-1"], "reach"),
    (["coverage", "ds", "--out", "a-file/c.png"], "--out a-file/c.png: no folder a-file"),
    (["coverage", "ds", "--out", "c.nosuch"], "--out c.nosuch: cannot write the picture"),
    (["coverage", "ds", "--out", "c.png", "--json", "a-file/c.json"], "--json a-file/c.json"),
    (["calibrate-object", "--views", "missing.json"], "views file missing.json: cannot read"),
    (["calibrate-object", "--views", "bad.json"], "views file bad.json: not valid JSON"),
    (["calibrate-object", "--n-views", "1"], "--n-views must be at least 2, got 1"),
    (["calibrate-object", "--output", "a-file/o.json"], "--output a-file/o.json: no folder"),
    (["calibrate-object", "--from-sim", "nosuch"], "nosuch"),
    (["calibrate-object", "--from-sim", "pump-room", "--click-noise-px", "-1"], "click_noise"),
    (["calibrate-object", *REPLAY], "calibrate-object needs --tracker"),
    (["track", "missing.png"], "missing.png: no such file"),
    (["track", "photo.png", "--hfov", "-5"], "--hfov is a horizontal field of view in 1–170°"),
    (["track", "photo.png", "--hfov", "500"], "--hfov is a horizontal field of view"),
    (["track", "photo.png", "--intrinsics", "missing.json"], "--intrinsics: missing.json"),
    (["track", "photo.png", "--rig", "missing.json"], "rig file missing.json: cannot read"),
    (["track", "photo.png", "--tracker", "nosuch"], "no tracker plugin named 'nosuch'"),
    (["track", "photo.png", "-o", "x"], "--option 'x': expected KEY=VALUE"),
    (["track", "photo.png", "-o", "nosuch=1"], "unknown key 'tracker.aruco.nosuch'"),
    (["marker", "make", "--dpi", "-1", "--out", "m"], "dpi"),
    (["marker", "make", "--format", "foo", "--out", "m"], "foo"),
    (["marker", "make", "--family", "nosuch:x", "--out", "m"], "nosuch"),
    (["marker", "make", "--rig", "missing.json", "--out", "m"], "rig file missing.json"),
    (["marker", "make", "--family", "aruco:DICT_4X4_50", "--size-mm", "-5", "--out", "m"], "-5"),
    (["marker", "make", "--family", "aruco:DICT_4X4_50", "--id", "abc", "--out", "m"], "abc"),
    (["marker", "make", "--out", "a-file/m"], "a-file/m"),
    (["marker", "rig", "--family", "nosuch:x", "--size-mm", "80", "--out", "r.json"], "nosuch"),
    (
        ["marker", "rig", "--family", "aruco:DICT_4X4_50", "--size-mm", "-5", "--out", "r.json"],
        "--size-mm must be positive",
    ),
    (
        [
            "marker",
            "rig",
            "--family",
            "artoolkit:missing.patt",
            "--size-mm",
            "80",
            "--out",
            "r.json",
        ],
        "missing.patt",
    ),
    (
        ["marker", "rig", "--family", "aruco:DICT_4X4_50", "--size-mm", "80", "--out", "a-file/r"],
        "a-file/r",
    ),
    (["sim", "render", "--out", "r", "--scene", "nosuch"], "nosuch"),
    (["sim", "render", "--out", "r", "--frames", "-1"], "frames"),
    (["sim", "render", "--out", "r", "--trajectory", "nosuch"], "nosuch"),
    (["sim", "render", "--out", "r", "--width", "5"], "width"),
    (["sim", "render", "--out", "a-file/r"], "a-file/r"),
    ([*PTY, "--scene", "nosuch"], "nosuch"),
    ([*PTY, "--trajectory", "nosuch"], "nosuch"),
    ([*PTY, "--rate", "-5"], "rate"),
    ([*PTY, "--mount", "x"], "mount"),
    ([*PTY, "--baud", "-1"], "--baud must be > 0"),
    (["sim", "imu-pty", "--duration", "-1"], "duration"),
    (["artoolkit", "learn", "missing.png", "--out", "x.patt"], "missing.png: no such file"),
    (["artoolkit", "learn", "photo.png", "--out", "x.patt"], "no dark square marker found"),
    (["artoolkit", "learn", "square.png", "--out", "a-file/x.patt"], "a-file/x.patt"),
    (["artoolkit", "learn", "square.png", "--out", "x.patt", "--size", "-1"], "--size"),
    (["artoolkit", "learn", "square.png", "--out", "x.patt", "--threshold", "x"], "threshold"),
    (["artoolkit", "rig", "--out", "a-file/r.json"], "a-file/r.json"),
    (["artoolkit", "camparam", "missing.dat", "--out", "i.json"], "missing.dat"),
    (["artoolkit", "camparam", "bad.json", "--out", "i.json", "--size", "big"], "--size 'big'"),
    (["calibrate-camera", "--board", "missing.json", "--images", "photo.png"], "missing.json"),
    (["calibrate-camera", "--board", "bad.json", "--images", "photo.png"], "not valid JSON"),
    ([*BOARD[:3], "--images", "missing.png"], "missing.png"),
    ([*BOARD, "--views", "-1"], "--views must be ≥ 3, got -1"),
    ([*BOARD, "--min-corners", "-1"], "--min-corners must be ≥ 6"),
    ([*BOARD, "--every", "-1"], "--every must be ≥ 0 seconds"),
    ([*BOARD, "--out", "a-file/i.json"], "--out a-file/i.json: cannot create it"),
    ([*BOARD, "--yaml", "a-file/i.yml"], "--yaml a-file/i.yml: no folder a-file"),
    (["doctor", "--listen", "-1"], "--listen must be > 0 seconds, got -1"),
    (["doctor", "--min-free-gb", "-1"], "--min-free-gb must be ≥ 0"),
    (["doctor", "--camera", "nosuch"], "no camera plugin named 'nosuch'"),
    (["doctor", "--motion-source", "nosuch"], "no motion_source plugin named 'nosuch'"),
    (
        ["doctor", "--motion-source", "sim-imu", "--set", "motion_source.sim-imu.nope=1"],
        "unknown key 'motion_source.sim-imu.nope'",
    ),
    ([*SERVE, "--start", "nosuch"], "--start 'nosuch': no such run mode; modes: collect"),
    ([*SERVE, "--view", "nosuch"], "no sink plugin named 'nosuch'"),
    ([*SERVE, "--max-frames", "-5"], "session.max_frames (--max-frames) must be ≥ 0"),
    (["serve", "--once", "--port", "-1"], "port must be in 0 … 65535, got -1"),
    (["map", "no-ds", "--out", "m"], "no-ds: no such dataset folder"),
    (["map", "frames", "--out", "m"], "frames: not a WatchPose dataset"),
    (["map", "ds", "--out", "a-file"], "--out a-file: is a file"),
    (["map", "ds", "--out", "a-file/m"], "a-file/m: cannot create it"),
    (["map", "ds", "--out", "m", "--features", "5"], "--features must be"),
    (["map", "ds", "--out", "m", "--pairs", "0"], "--pairs must be"),
    (["map", "ds", "--out", "m", "--prior-rotation-deg", "-1"], "--prior-rotation-deg"),
    (["map", "ds", "--out", "m", "--json", "a-file/r.json"], "a-file/r.json"),
    (["postprocess", "no-ds", "--out", "pp"], "no-ds: not a WatchPose dataset"),
    (["postprocess", "ds", "--out", "ds"], "--out ds is the source dataset"),
    (["postprocess", "ds", "--out", "a-file/pp"], "a-file/pp"),
    (["postprocess", "ds", "--out", "pp", "--rotations", "abc"], "--rotations must be"),
    (["postprocess", "ds", "--out", "pp", "--zooms", "abc"], "--zooms"),
    (["postprocess", "ds", "--out", "pp", "--max-zoom", "-1"], "--max-zoom must be >= 1"),
    (["postprocess", "ds", "--out", "pp", "--workers", "-1"], "--workers must be >= 0"),
    (["postprocess", "ds", "--out", "pp", "--engine", "nosuch"], "--engine must be one of"),
    (["postprocess", "ds", "--out", "pp", "--inpaint", "nosuch"], "inpaint must be one of"),
    (
        ["postprocess", "ds", "--out", "pp", "--jpeg-quality", "500"],
        "--jpeg-quality must be 1..100",
    ),
    (
        ["postprocess", "ds", "--out", "pp", "--margin-mm", "-5"],
        "--margin-mm and --margin-px must be >= 0",
    ),
    (["export", "no-ds", "--format", "cambridge", "--out", "e"], "no-ds: not a WatchPose dataset"),
    (["export", "ds", "--format", "nosuch", "--out", "e"], "--format must be one of"),
    (["export", "ds", "--format", "cambridge", "--out", "a-file/e"], "a-file/e"),
    (
        ["export", "ds", "--format", "cambridge", "--out", "e", "--split", "nosuch"],
        "--split must be",
    ),
    (["export", "ds", "--format", "cambridge", "--out", "e", "--unit", "nosuch"], "--unit must be"),
    (["dataset", "review", "no-ds"], "no-ds: not a WatchPose dataset"),
    (["dataset", "review", "ds", "--cols", "-1"], "--cols must be >= 1"),
    (["dataset", "review", "ds", "--width", "-5"], "--width >= 64"),
    (["dataset", "review", "ds", "--out", "a-file/x.jpg"], "a-file/x.jpg"),
    (["dataset", "check", "no-ds"], "no-ds: not a WatchPose dataset"),
    (["dataset", "check", "a-file"], "a-file: not a WatchPose dataset"),
    (["dataset", "flag", "ds", "abc"], "indices must be like 3,7,10-12"),
    (["dataset", "flag", "ds", "99"], "no sample with index 99 (have 2 samples)"),
    (["dataset", "flag", "no-ds", "0"], "no-ds: not a WatchPose dataset"),
    (["dataset", "unflag", "ds", "abc"], "indices must be like"),
    (["dataset", "unflag", "ds", "99"], "no sample with index 99 (have 2 samples)"),
    (["dataset", "remove", "ds", "99"], "no sample with index 99"),
    (["dataset", "remove", "ds", "abc"], "indices must be like"),
    (["dataset", "remove", "ds"], "give at least one sample index"),
    (["dataset", "merge", "ds", "no-ds", "--out", "m"], "no-ds: not a WatchPose dataset"),
    (["dataset", "merge", "ds", "--out", "ds"], "needs at least two datasets"),
    (["dataset", "merge", "ds", "ds", "--out", "a-file/m"], "a-file/m"),
    (["dataset", "pack", "no-ds", "--out", "p.tar"], "no-ds: not a WatchPose dataset"),
    (["dataset", "pack", "ds", "--out", "a-file/p.tar"], "a-file/"),
    (["dataset", "unpack", "missing.tar", "--out", "u"], "missing.tar: no such file"),
    (["dataset", "unpack", "bad.json", "--out", "u"], "bad.json: not a dataset archive"),
    (["train", "ds", "--out", "t", "--epochs", "-1"], "--epochs and --batch must be ≥ 1"),
    (["train", "ds", "--out", "t", "--batch", "0"], "--epochs and --batch must be ≥ 1"),
    (["train", "ds", "--out", "t", "--lr", "-1"], "--lr > 0, got 30, 32, -1"),
    (["train", "ds", "--out", "t", "--val-share", "2"], "--val-share must be in [0, 0.9)"),
    (["train", "ds", "--out", "t", "--width", "5"], "--width and --height must be ≥ 32 px"),
    (["train", "ds", "--out", "a-file/t"], "--out a-file/t: cannot create it"),
    (["train", "ds", "--out", "t", "--threads", "0"], "--threads must be ≥ 1, got 0"),
    (["eval", "missing.onnx", "ds"], "pose model missing.onnx: no such file"),
    (["eval", "--predictions", "missing.json"], "predictions missing.json: cannot read"),
    (["eval"], "give MODEL and DATASET, or --predictions FILE"),
    (["eval", "missing.onnx", "ds", "--threads", "0"], "threads must be ≥ 1, got 0"),
    (["localize", "--model", "nosuch", "--max-frames", "3"], "model 'nosuch': not a file"),
    (["localize", "--smoothing", "-1", "--max-frames", "3"], "smoothing_s must be ≥ 0"),
    (["localize", "--threads", "0", "--max-frames", "3"], "threads must be ≥ 1, got 0"),
    (["localize", "--max-frames", "-5"], "session.max_frames (--max-frames) must be ≥ 0"),
    (["new-object", "no spaces!"], "NAME must be 1-64 characters of letters, digits"),
    (["new-object", "n", "--camera", "nosuch"], "no camera plugin named 'nosuch'"),
    (["new-object", "n", "--tracker", "nosuch"], "no tracker plugin named 'nosuch'"),
    (["new-object", "n", "--goal-coverage", "2"], "--goal-coverage must be in (0, 1], got 2.0"),
    (["new-object", "n", "--max-collect-frames", "0"], "--max-collect-frames and --live-fra"),
    (["new-object", "n", "--stall-frames", "-1"], "--heldout-views and --stall-frames must"),
    (["new-object", "n", "--live-size", "big"], "--live-size must be WIDTHxHEIGHT, e.g. 1"),
    (["new-object", "n", "--camera", "replay", "--scene", "pump-room"], "--scene is for --cam"),
    (["new-object", "n", "--object-calibration", "missing.json"], "missing.json: no such file"),
    (["new-object", "n", "--work", "a-file/w"], "--work a-file/w: cannot create it"),
    (["new-object", "n", "--registry", "a-file/r"], "--registry a-file/r: cannot create it"),
    (["new-object", "n", "--train-args", "--epochs x"], "train: argument --epochs: invalid int"),
    (["new-object", "n", "--postprocess-args=--nope"], "unrecognized arguments: --nope"),
    # the collection's values, checked before stage 1 as collect checks them
    (["new-object", "n", "--lambda", "3"], "collect.lambdas (--lambda) are chords on the unit"),
    (["new-object", "n", "--lambda", "x"], "--lambda: expected comma-separated numbers, got 'x'"),
    (["new-object", "n", "--set", "collect.nope=1"], "unknown key 'collect.nope'; valid keys"),
    (["new-object", "n", "--set", "collect.rho=2"], "collect.rho (--rho) is a blur value in (0"),
    (["new-object", "n", "--set", "camera.sim.nope=1"], "unknown key 'camera.sim.nope'"),
    (["new-object", "n", "--set", "localize.nope=1"], "unknown key 'localize.nope'"),
    (["new-object", "pump-room"], "models/registry already has pump-room/ not made by new-obje"),
    (["models", "--registry", "missing"], "model registry missing: no such folder"),
    (["map", "missing-dataset", "--out", "m"], "missing-dataset: no such dataset folder"),
    (["map", "ds", "--out", "m", "--features", "3"], "--features must be ≥ 100, got 3"),
    (["models", "remove", "pump-room"], "pump-room is a shipped model: read-only, not removed"),
    (["models", "remove", "nope"], "no model 'nope' in "),
    (
        ["localize", "--estimator", "nosuch", "--max-frames", "3"],
        "no estimator plugin named 'nosuch'",
    ),
    (
        ["localize", "--summary-json", "a-file/s.json", "--max-frames", "3"],
        "--summary-json a-file/s.json: cannot create it",
    ),
    (["apriltag-rig", "--out", "a-file/r.json"], "a-file/r.json"),
    (["apriltag-rig", "--out", "r.json", "--size-mm", "-5"], "-5"),
    (["apriltag-rig", "--out", "r.json", "--families", "nosuch", "nosuch"], "nosuch"),
    (["apriltag-rig", "--out", "r.json", "--png", "a-file/x.png"], "a-file/x.png"),
    (["apriltag-rig", "--out", "r.json", "--png", "x.png", "--dpi", "-1"], "dpi"),
]


@pytest.mark.parametrize(("argv", "says"), CASES, ids=[" ".join(argv) for argv, _ in CASES])
def test_bad_values_are_one_line_exit_2_nothing_written(argv, says, inputs, capfd, monkeypatch):
    assert says in refuses(argv, inputs, capfd, monkeypatch)


def test_every_command_has_bad_value_cases():
    """Each sub-command (host or plugin) is exercised by :data:`CASES`."""
    names = all_commands()
    covered = {" ".join(argv[: len(name.split())]) for argv, _ in CASES for name in names}
    missing = [name for name, _ in leaf_commands() if name not in covered]
    assert not missing, f"add bad-value cases for: {missing}"


def test_a_second_writer_is_one_line(inputs, capfd, monkeypatch):
    """The folder is being written by another session (its lock held)."""
    host = PluginHost(load=["dataset"])
    out = inputs / "ds"
    sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=out), {})
    sink.open(SessionInfo("other", 0.0, "sim", "aruco", [], None, None, out, {}, resume=True))
    try:
        before = snapshot(inputs)
        monkeypatch.chdir(inputs)
        rc = main(["collect", *SESSION, "--out", "ds", "--resume"])
        err = capfd.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "being written by another session" in err
        assert snapshot(inputs) == before
    finally:
        sink.close(SessionSummary("other"))


def test_unknown_plugin_in_the_allow_list_is_one_line(inputs, capfd, monkeypatch):
    monkeypatch.setenv("WATCHPOSE_LOAD_PLUGINS", "sim,nosuch")
    line = refuses(["plugins"], inputs, capfd, monkeypatch)
    assert "WATCHPOSE_LOAD_PLUGINS: no plugin named 'nosuch'; installed entry points: " in line
    assert "replay" in line and "sim" in line
    monkeypatch.delenv("WATCHPOSE_LOAD_PLUGINS")
    line = refuses(["config", "show", "--set", 'plugins.load=["nosuch"]'], inputs, capfd,
                   monkeypatch)  # fmt: skip
    assert "plugins.load: no plugin named 'nosuch'" in line
