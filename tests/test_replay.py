"""The replay camera: folders, videos, timestamps, intrinsics, pacing."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from conftest import write_frames

from edge.errors import CameraError, ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.types import Intrinsics


def make(**opts):
    host = PluginHost(load=["replay"])
    return host.create("camera", "replay", PluginContext(host), opts)


def test_folder_with_timestamps_and_intrinsics(tmp_path):
    write_frames(tmp_path / "frames", 5, size=(80, 60))
    Intrinsics.from_fov(160, 120, 60).save(tmp_path / "intrinsics.json")
    (tmp_path / "timestamps.txt").write_text("# ns\n100\n200\n350\n400\n1000\n")
    cam = make(path=str(tmp_path))
    intr = cam.open()
    assert intr.size == (160, 120)
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    assert [f.t_ns for f in frames] == [100, 200, 350, 400, 1000]
    assert frames[0].intrinsics.size == (80, 60)  # scaled to the images' size
    assert frames[0].intrinsics.fx == pytest.approx(intr.fx / 2)


def test_bad_timestamp_line_names_file_and_line(tmp_path):
    write_frames(tmp_path, 2)
    (tmp_path / "timestamps.txt").write_text("100\nabc\n")
    with pytest.raises(ConfigError, match=r"timestamps.txt:2: expected an integer timestamp"):
        make(path=str(tmp_path)).open()


def test_video_file_and_realtime_pacing(tmp_path):
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20, (64, 48))
    for i in range(6):
        vw.write(np.full((48, 64, 3), i * 40, np.uint8))
    vw.release()
    cam = make(path=str(path), fps=20.0, realtime=True)
    assert cam.live
    cam.open()
    t0 = time.monotonic()
    n = 0
    while cam.read() is not None:
        n += 1
    assert n == 6
    assert time.monotonic() - t0 >= 5 / 20 * 0.9  # paced at 20 fps


def test_missing_path_and_skip_corrupt(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        make(path=str(tmp_path / "nope"))
    write_frames(tmp_path, 3)
    (tmp_path / "000001.png").write_bytes(b"not a png")
    cam = make(path=str(tmp_path), on_corrupt="skip")
    cam.open()
    got = [f.source for f in iter(cam.read, None)]
    assert got == ["replay:000000.png", "replay:000002.png"] and cam.skipped == 1
    cam = make(path=str(tmp_path))
    cam.open()
    cam.read()
    with pytest.raises(CameraError, match=r"000001.png \(corrupt or not an image\)"):
        cam.read()
