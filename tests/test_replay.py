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


RACE = r"""
import random, sys, threading, time
import cv2, numpy as np
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
path = sys.argv[1]
host = PluginHost(load=["replay"])
errors = []
for k in range(30):
    cam = host.create("camera", "replay", PluginContext(host), {"path": path})
    cam.open()
    def reader():
        try:
            while cam.read() is not None:
                pass
        except Exception as exc:
            errors.append(repr(exc))
    t = threading.Thread(target=reader)
    t.start()
    time.sleep(random.random() * 0.01)
    cam.close()  # what the loop does while the capture thread may be inside read()
    t.join(5)
    assert not t.is_alive()
    assert cam.read() is None
print("ok", len(errors), errors[:1])
"""


def test_close_while_reading_a_video_is_safe(tmp_path):
    """The loop closes the camera while the capture thread may be in read(); releasing
    the VideoCapture under a running read crashed the process. Run in a subprocess so a
    crash is a failure, not the end of the test run."""
    import subprocess
    import sys

    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(300):
        vw.write(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    vw.release()
    r = subprocess.run(
        [sys.executable, "-c", RACE, str(path)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, f"rc {r.returncode}: {r.stderr[-800:]}"
    assert r.stdout.startswith("ok 0"), r.stdout
