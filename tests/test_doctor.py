"""``watchpose doctor`` on this machine (no camera, no OAK, no IMU): it names each missing
device with its fix, and it reports what is there (a fake sysfs camera without stored
intrinsics, a WT901 answering on a pty)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from test_v4l2 import fake_sysfs

from edge.cli import build_parser, main
from edge.host.registry import PluginHost
from edge.types import ImuSample
from firmware_bridge.pty_pair import PtyPair, Wt901StreamWriter
from firmware_bridge.wt901 import Wt901Encoder


def test_doctor_names_every_missing_device(capsys: pytest.CaptureFixture) -> None:
    assert main(["doctor", "--registry", "no-models-here"]) == 1
    out = capsys.readouterr().out
    fails = [ln for ln in out.splitlines() if ln.startswith("[FAIL]")]
    assert any("camera v4l2: no V4L2 capture device" in f for f in fails)
    assert any("camera depthai: no OAK device found" in f for f in fails)
    assert any("motion source dualshock: no DualShock 4 / DualSense" in f for f in fails)
    assert any("motion source wt901: no USB serial port found" in f for f in fails)
    assert "fix: plug in a USB (UVC) camera" in out and "[ok  ] disk" in out
    assert "[FAIL] registry (given): no-models-here: no such folder" in out
    assert "[warn] models: no pose model on the registry path" in out
    assert "pip install" not in out  # every extra is installed here: no install advice


def test_doctor_shows_the_registry_path_and_a_tampered_entry(
    watchpose_home: Path, capsys: pytest.CaptureFixture
) -> None:
    import shutil

    from edge.localization import shipped_registry

    main(["doctor", "--camera", "v4l2"])
    out = capsys.readouterr().out
    assert f"[ok  ] registry (user): {watchpose_home / 'models'}: no entry yet" in out
    assert f"[ok  ] registry (shipped): {shipped_registry()}: 1 model(s): pump-room" in out
    entry = watchpose_home / "models" / "pump-copy"
    shutil.copytree(shipped_registry() / "pump-room", entry)
    card = entry / "card.json"
    card.write_text(card.read_text().replace('"pump-room"', '"pump-copy"', 1))
    with open(entry / "model.onnx", "r+b") as fh:  # one byte changed
        fh.seek(1000)
        b = fh.read(1)
        fh.seek(1000)
        fh.write(bytes([b[0] ^ 1]))
    main(["doctor", "--camera", "v4l2"])
    out = capsys.readouterr().out
    assert "[FAIL] registry (user)" in out and "model.onnx does not match its SHA-256" in out


def test_doctor_reports_a_camera_without_intrinsics_and_a_source_that_answers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    import plugins.v4l2.camera as v4l2_camera

    sysfs = fake_sysfs(tmp_path / "sys")
    monkeypatch.setattr(v4l2_camera, "SYSFS", sysfs)
    monkeypatch.setattr(
        v4l2_camera.V4l2Camera, "probe", staticmethod(lambda: v4l2_camera.probe_devices(sysfs))
    )
    monkeypatch.setenv("WATCHPOSE_CAMERAS", str(tmp_path / "store"))
    samples = [ImuSample(k * 5_000_000, np.zeros(3), np.array([0, -9.8, 0.0])) for k in range(400)]
    with PtyPair() as pty:
        writer = Wt901StreamWriter(pty, samples, 200.0, Wt901Encoder(with_time=True), realtime=True)
        host = PluginHost()
        argv = ["doctor", "--camera", "v4l2", "--motion-source", "wt901", "--listen", "4.0"]
        argv += [
            "--set",
            f"motion_source.wt901.port={pty.port}",
            "--set",
            "motion_source.wt901.baudrate=115200",
        ]
        argv += ["--set", "motion_source.wt901.timestamps=device"]
        args = build_parser(host).parse_args(argv)
        args.host = host
        # the writer's 2 s of samples start 0.3 s in and end inside the 4 s of listening,
        # however slowly this machine runs them: the rate is read on the device's clock
        threading.Timer(0.3, writer.start).start()
        args.func(args)
        writer.stop()
    out = capsys.readouterr().out
    assert "[ok  ] camera v4l2: /dev/video0 (HD Pro Webcam C920, usb-046d-082d-1A2B3C4D" in out
    assert "[FAIL] intrinsics usb-046d-082d-1A2B3C4D: this camera was never calibrated" in out
    assert "watchpose calibrate-camera --board" in out and "--set camera.v4l2.device=0" in out
    line = next(ln for ln in out.splitlines() if "motion source wt901:" in ln and "samples" in ln)
    assert line.startswith("[ok  ]") and "(200 Hz on its clock)" in line
