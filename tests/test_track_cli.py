"""watchpose track: photos through the plugin host, text and JSON output, bad files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from edge import geometry
from edge.cli import track
from edge.host.registry import PluginHost
from edge.markers.synth import look_at_pose, render_elements
from edge.rig import nestmarker
from edge.types import Intrinsics


def _args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    track.register(sub)
    a = p.parse_args(["track", *argv])
    a.host = PluginHost(load=["aruco"])
    return a


def _photo(tmp_path: Path, host: PluginHost) -> tuple[Path, Path, np.ndarray, np.ndarray]:
    intr = Intrinsics.from_fov(800, 600, 60.0)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 3)
    R, t = look_at_pose(0.45, 30.0, azimuth_deg=50.0)
    img = render_elements(
        rig.elements, lambda e, k: host.marker_family(e.family).artwork(e, k), R, t, intr
    )
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), img)
    ipath = tmp_path / "intr.json"
    intr.save(ipath)
    return path, ipath, R, t


def test_json_output_with_intrinsics_and_a_corrupt_file(tmp_path: Path, capsys) -> None:
    host = PluginHost(load=["aruco"])
    photo, intr, R, t = _photo(tmp_path, host)
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    args = _args([str(bad), str(photo), "--intrinsics", str(intr), "-o", "marker_id=3", "--json"])
    assert args.func(args) == 2  # bad input: one image failed, the other was processed
    captured = capsys.readouterr()
    assert "broken.png: unreadable or corrupt image" in captured.err
    doc = json.loads(captured.out)
    good = doc["images"][1]
    assert good["intrinsics"]["note"] == "from file"
    assert sorted(o["element"] for o in good["observations"]) == ["big", "small"]
    rp = good["rig_pose"]
    x_true = -R.T @ t
    assert geometry.translation_error(rp["camera_position_m"], x_true) < 0.005
    assert all(o["reliability"] > 0.5 for o in good["observations"])


def test_text_output_says_intrinsics_are_assumed(tmp_path: Path, capsys) -> None:
    host = PluginHost(load=["aruco"])
    photo, _, _, _ = _photo(tmp_path, host)
    args = _args([str(photo), "-o", "marker_id=3", "--hfov", "60"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "assumed: ideal pinhole, hfov 60°" in out
    assert "element small" in out and "element big" in out and "rig nestmarker" in out


def test_missing_file_exit_code(tmp_path: Path, capsys) -> None:
    args = _args([str(tmp_path / "nope.jpg")])
    assert args.func(args) == 2
    assert "nope.jpg: no such file" in capsys.readouterr().err
