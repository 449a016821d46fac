"""The live view: the AR overlay of a real sim session, recorded by the ``live-view`` sink."""

from __future__ import annotations

import json

import cv2
import numpy as np

from edge.cli import main
from edge.dataset.format import Dataset


def test_live_view_records_the_overlay(tmp_path):
    """Started as a first user types it (issue 9): no --tracker (the sim camera's marker
    picks aruco), no --sink dataset (--out means it)."""
    out = tmp_path / "run"
    summary = tmp_path / "s.json"
    rc = main(
        [
            "--log-level",
            "warning",
            "collect",
            "--camera",
            "sim",
            "--live-view",
            "--out",
            str(out),
            "--max-frames",
            "12",
            "--set",
            "camera.sim.trajectory=random",
            "--set",
            "camera.sim.width=640",
            "--set",
            "camera.sim.height=480",
            "--summary-json",
            str(summary),
        ]
    )
    assert rc == 0
    s = json.loads(summary.read_text())
    dataset = Dataset.open(out)  # the dataset sink came with --out, the tracker with the sim
    assert dataset.sessions[0]["tracker"] == "aruco" and s["tracked"] > 0
    assert len(dataset) == s["accepted"] > 0
    cap = cv2.VideoCapture(str(out / "live_view.avi"))
    n = 0
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n += 1
        frames.append(img)
    assert n + s["sink_frames_dropped"]["live-view"] == s["processed"] == 12
    still = cv2.imread(str(out / "live_view.jpg"))
    assert still is not None and still.shape == (480, 640, 3)
    # the overlay's status panel (dark box, bottom left) is drawn on every recorded frame
    for img in frames:
        panel = img[-30:, :200].astype(float)
        assert np.median(panel) < 80, "no status panel: the overlay was not drawn"
    assert np.std(frames[0].astype(float)) > 10


def test_no_live_view_flag_removes_it(tmp_path):
    out = tmp_path / "run"
    rc = main(
        [
            "--log-level",
            "warning",
            "collect",
            "--camera",
            "sim",
            "--tracker",
            "aruco",
            "--sink",
            "live-view",
            "--no-live-view",
            "--out",
            str(out),
            "--max-frames",
            "2",
            "--set",
            "camera.sim.trajectory=random",
            "--set",
            "camera.sim.width=320",
            "--set",
            "camera.sim.height=240",
        ]
    )
    assert rc == 0
    assert not (out / "live_view.avi").exists()
