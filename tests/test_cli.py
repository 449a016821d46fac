"""The ``watchpose`` CLI as a user runs it: real processes, real entry points."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from edge.cli.app import build_parser, subcommands
from edge.types import Intrinsics

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "watchpose-camera-example"


def watchpose(*args: str, env: dict | None = None, cwd: Path | None = None):
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "edge.cli", *args],
        capture_output=True,
        text=True,
        env=full_env,
        cwd=cwd,
        timeout=120,
    )


def test_help_lists_commands():
    """``watchpose --help`` (the real entry point) lists every sub-command, host and
    plugin ones, each with its one-line help."""
    r = watchpose("--help")
    assert r.returncode == 0
    listed = re.findall(r"^    (\S+)  +\S", r.stdout, flags=re.MULTILINE)
    top = [name for name, _ in subcommands(build_parser()) if " " not in name]
    assert listed == top
    assert {"plugins", "config", "collect", "coverage", "calibrate-object", "track"} <= set(top)
    assert {"sim", "artoolkit"} <= set(top)  # commands plugins register


def test_plugins_json_lists_builtins():
    r = watchpose("plugins", "--json")
    assert r.returncode == 0, r.stderr
    entries = {e["name"]: e for e in json.loads(r.stdout)}
    replay = entries["replay"]
    assert replay["distribution"] == "watchpose"
    assert replay["kinds"] == ["camera", "motion_source"]  # replay-imu
    assert "watchpose_register_cameras" in replay["hooks"]


def test_allow_list_env_limits_plugins():
    r = watchpose("plugins", "--json", env={"WATCHPOSE_LOAD_PLUGINS": "replay"})
    assert [e["name"] for e in json.loads(r.stdout)] == ["replay"]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (
            ["--set", "session.camra=replay"],
            "unknown key 'session.camra'; valid keys in [session]:",
        ),
        (
            ["--set", "session.queue_size=big"],
            "session.queue_size: expected an integer, got str 'big'",
        ),
        (["--camera", "no-such-cam"], "no camera plugin named 'no-such-cam'; installed: "),
        (
            ["--set", "camera.replay.speed=2"],
            "unknown key 'camera.replay.speed'; valid keys for camera 'replay': ",
        ),
    ],
)
def test_bad_config_exits_2_with_one_line(args, expected, tmp_path):
    r = watchpose("collect", "--camera", "replay", "--set", f"camera.replay.path={tmp_path}", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.splitlines()  # the real process prints that one line and nothing else
    assert len(lines) == 1 and lines[0].startswith("watchpose: error:"), r.stderr
    assert expected in lines[0], r.stderr


def test_config_show_prints_effective_toml(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[session]\ncamera = "replay"\nmax_frames = 5\n[camera.replay]\nfps = 12.5\n')
    r = watchpose("config", "show", "--config", str(cfg), "--set", "session.queue_size=3")
    assert r.returncode == 0, r.stderr
    import tomllib

    data = tomllib.loads(r.stdout)
    assert data["session"]["max_frames"] == 5 and data["session"]["queue_size"] == 3
    assert data["camera"]["replay"]["fps"] == 12.5
    assert data["camera"]["replay"]["on_corrupt"] == "stop"  # plugin default filled in


def replay_session(frames_dir: Path, tmp_path: Path) -> list[str]:
    """``collect`` arguments replaying ``frames_dir`` through a tracker (apriltag: the
    cheapest on these noisy frames), with an intrinsics file (the folder has none)."""
    intr = tmp_path / "intrinsics.json"
    Intrinsics.from_fov(160, 120, 60.0).save(intr)
    return ["collect", "--camera", "replay", "--set", f"camera.replay.path={frames_dir}",
            "--tracker", "apriltag", "--intrinsics", str(intr)]  # fmt: skip


def test_collect_replay_summary(frames_dir, tmp_path):
    out = tmp_path / "summary.json"
    r = watchpose(*replay_session(frames_dir, tmp_path), "--summary-json", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_text().endswith("}\n")  # the file's last line ends like every line
    s = json.loads(out.read_text())
    assert s["end_reason"] == "end of stream"
    assert s["captured"] == 25 == s["processed"] + s["dropped"]
    assert "frames: captured 25, processed 25, dropped 0" in r.stdout


def test_corrupt_image_is_one_clear_error(frames_dir, tmp_path):
    (frames_dir / "000010.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "s.json"
    r = watchpose(*replay_session(frames_dir, tmp_path), "--summary-json", str(out))
    assert r.returncode == 1
    s = json.loads(out.read_text())
    assert "000010.png (corrupt or not an image)" in s["end_reason"]
    assert s["processed"] == 10  # everything before the bad frame went through


@pytest.fixture(scope="module")
def example_site(tmp_path_factory) -> Path:
    """The example plugin really installed (wheel build + install) into a private folder."""
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert list(target.glob("watchpose_camera_example-*.dist-info/entry_points.txt"))
    return target


def test_example_plugin_is_listed_and_swaps_the_camera(example_site, frames_dir, tmp_path):
    env = {"PYTHONPATH": os.pathsep.join([str(example_site), str(REPO)])}
    r = watchpose("plugins", "--json", env=env)
    entries = {e["name"]: e for e in json.loads(r.stdout)}
    ex = entries["example-camera"]
    assert ex["distribution"] == "watchpose-camera-example" and ex["version"] == "1.0.0"
    assert ex["kinds"] == ["camera"]
    out = tmp_path / "s.json"
    r = watchpose(
        "collect",
        "--camera",
        "example-camera",
        "--set",
        f"camera.example-camera.folder={frames_dir}",
        "--tracker",
        "apriltag",
        "--summary-json",
        str(out),
        env=env,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(out.read_text())
    assert s["end_reason"] == "end of stream" and s["captured"] == 25
    assert s["captured"] == s["processed"] + s["dropped"]


def test_version_is_the_package_metadata() -> None:
    """``--version`` and ``edge.__version__`` are pyproject.toml's version, read from the
    installed metadata (not a copy kept by hand)."""
    import tomllib

    import edge

    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert edge.__version__ == version
    r = watchpose("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"watchpose {version}"
