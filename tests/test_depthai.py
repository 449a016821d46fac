"""The DepthAI backend on host-only pipelines (``dai.Pipeline(False)``): no OAK here.

Recordings are made the way DepthAI makes them (``RecordVideo`` with ``setFps``,
``RecordMetadataOnly``), from host-built ``ImgFrame`` / ``IMUData`` messages sent through
*blocking* input queues (a non-blocking one drops what the node has not taken yet), then
played through the ``depthai`` camera and the ``depthai-imu`` source: ``ReplayVideo`` and
``ReplayMetadataOnly`` feed the same output-queue, conversion and timestamp code a
device feeds. A ``CalibrationHandler`` written to and loaded from JSON gives the
intrinsics."""

from __future__ import annotations

import datetime as dt
import time
from pathlib import Path

import numpy as np
import pytest

dai = pytest.importorskip("depthai")

from edge.errors import CameraError  # noqa: E402
from edge.host.hookspecs import PluginContext  # noqa: E402
from edge.host.registry import PluginHost  # noqa: E402
from plugins import depthai as depthai_plugin  # noqa: E402


def _finish(pipeline, node_input, paths: list[Path], timeout_s: float = 10.0) -> None:
    """Let the recorder take every queued message, then stop the pipeline: the files are
    written out when it stops."""
    deadline = time.monotonic() + timeout_s
    while node_input.getSize() > 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.2)  # the last message taken is being written
    pipeline.stop()
    pipeline.wait()
    assert all(p.exists() and p.stat().st_size > 0 for p in paths), paths


def record_video(folder: Path, images: list[np.ndarray], t0_s: float, fps: float) -> Path:
    video, meta = folder / "cam.avi", folder / "cam.mcap"
    p = dai.Pipeline(False)
    rec = p.create(dai.node.RecordVideo)
    rec.setRecordVideoFile(video)
    rec.setRecordMetadataFile(meta)
    rec.setFps(round(fps))  # RecordVideo needs the rate (an int)
    q = rec.input.createInputQueue(maxSize=8, blocking=True)
    p.start()
    for k, img in enumerate(images):
        f = dai.ImgFrame()
        f.setCvFrame(img, dai.ImgFrame.Type.BGR888i)
        ts = dt.timedelta(seconds=t0_s + k / fps)
        f.setTimestamp(ts)
        f.setTimestampDevice(ts)
        f.setSequenceNum(k)
        q.send(f)
    _finish(p, rec.input, [video, meta])
    return video


def record_imu(path: Path, samples: list[tuple[float, np.ndarray, np.ndarray]]) -> Path:
    p = dai.Pipeline(False)
    rec = p.create(dai.node.RecordMetadataOnly)
    rec.setRecordFile(path)
    q = rec.input.createInputQueue(maxSize=16, blocking=True)
    p.start()
    for k, (t_s, gyro, acc) in enumerate(samples):
        d = dai.IMUData()
        pk = dai.IMUPacket()
        a = dai.IMUReportAccelerometer()
        a.x, a.y, a.z = (float(v) for v in acc)
        g = dai.IMUReportGyroscope()
        g.x, g.y, g.z = (float(v) for v in gyro)
        ts = dt.timedelta(seconds=t_s)
        d.setTimestamp(ts)
        d.setTimestampDevice(ts)
        d.setSequenceNum(k)
        pk.acceleroMeter, pk.gyroscope = a, g
        d.packets = [pk]
        q.send(d)
    _finish(p, rec.input, [path])
    return path


def write_calibration(path: Path, R_cam_imu: np.ndarray) -> None:
    """An OAK-like factory calibration of CAM_A at 1920×1080 (OpenCV 14-coefficient
    model) with the IMU's extrinsics, through DepthAI's own writer."""
    c = dai.CalibrationHandler()
    K = [[1500.0, 0.0, 960.0], [0.0, 1500.0, 540.0], [0.0, 0.0, 1.0]]
    c.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, K, dai.Size2f(1920, 1080))
    c.setDistortionCoefficients(dai.CameraBoardSocket.CAM_A, [0.1, -0.05] + [0.0] * 12)
    c.setCameraType(dai.CameraBoardSocket.CAM_A, dai.CameraModel.Perspective)
    c.setImuExtrinsics(dai.CameraBoardSocket.CAM_A, R_cam_imu.tolist(), [0.0, 0.0, 0.0])
    assert c.eepromToJsonFile(path)


def _host() -> PluginHost:
    host = PluginHost(entry_points=False)
    host.register(depthai_plugin, name="depthai-under-test")
    return host


def test_replayed_recording_through_the_camera(tmp_path: Path) -> None:
    images = [np.full((180, 320, 3), (10 * k, 255 - 10 * k, 128), np.uint8) for k in range(12)]
    video = record_video(tmp_path, images, t0_s=100.0, fps=20.0)
    calib = tmp_path / "calib.json"
    write_calibration(calib, np.eye(3))
    host = _host()
    cam = host.create(
        "camera",
        "depthai",
        PluginContext(host=host),
        {"replay": str(video), "calibration": str(calib), "width": 320, "height": 180, "fps": 20.0},
    )
    assert cam.live is False
    intr = cam.open()
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    cam.close()
    assert len(frames) == 12 and [f.index for f in frames] == list(range(12))
    # the recorded timestamps (DepthAI's host-synced clock), 50 ms apart, in ns
    assert [f.t_ns for f in frames] == [round((100.0 + k / 20.0) * 1e9) for k in range(12)]
    for f, img in zip(frames, images):
        assert f.image.shape == (180, 320, 3) and f.image.dtype == np.uint8
        assert np.abs(f.image.astype(int) - img).mean() < 6  # the recorder's compression
    # factory intrinsics scaled to the output: 1920×1080 → 320×180 is 1/6
    assert cam.intrinsics_source == "factory calibration"
    assert (
        intr.size == (320, 180)
        and np.isclose(intr.fx, 250.0)
        and np.isclose(intr.K[1, 2], 90.0, atol=0.5)
    )
    assert np.allclose(intr.dist[:2], [0.1, -0.05]) and len(intr.dist) == 14
    assert frames[0].intrinsics is intr


def test_replayed_imu_through_the_motion_source(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    truth = [
        (5.0 + k * 0.005, rng.normal(0, 1, 3), rng.normal(0, 2, 3) + [0, 0, 9.8]) for k in range(60)
    ]
    mcap = record_imu(tmp_path / "imu.mcap", truth)
    host = _host()
    src = host.create(
        "motion_source",
        "depthai-imu",
        PluginContext(host=host),
        {"replay": str(mcap), "mount": "z,-x,-y"},
    )
    src.open()
    got = []
    while (s := src.read(0.5)) is not None:
        got.append(s)
    src.close()
    R = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float)  # z,-x,-y: device x → camera z …
    assert len(got) == 60
    for (t, g, a), s in zip(truth, got):
        assert s.t_ns == round(t * 1e9)
        assert np.allclose(s.gyro, R @ g, atol=1e-6) and np.allclose(s.accel, R @ a, atol=1e-5)


def test_imu_axes_from_the_calibration(tmp_path: Path) -> None:
    from plugins.depthai.convert import imu_rotation

    R = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # an OAK-D's IMU mount
    path = tmp_path / "calib.json"
    write_calibration(path, R)
    calib = dai.CalibrationHandler(path)
    assert np.allclose(imu_rotation(calib, dai.CameraBoardSocket.CAM_A), R)


def test_no_oak_here_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    host = _host()
    cam = host.create("camera", "depthai", PluginContext(host=host), {})
    searches: list[str] = []
    real_device, real_pipeline = dai.Device, dai.Pipeline

    class Device:  # only the listing may run: a Device(...) waits out DepthAI's 10 s search
        getAllAvailableDevices = staticmethod(real_device.getAllAvailableDevices)

        def __init__(self, *args, **kwargs) -> None:
            searches.append("Device")
            raise RuntimeError("searched for a device")

    def pipeline(*args, **kwargs):
        if args[:1] != (False,) and kwargs.get("createImplicitDevice", True):
            searches.append("Pipeline")  # an implicit device: the same search
        return real_pipeline(*args, **kwargs)

    monkeypatch.setattr(dai, "Device", Device)
    monkeypatch.setattr(dai, "Pipeline", pipeline)
    with pytest.raises(CameraError, match="no OAK device found"):
        cam.open()
    assert searches == []  # refused from the listing, before any search


def test_the_replay_camera_plays_depthai_recordings(tmp_path: Path) -> None:
    """A RecordVideo recording (video + .mcap) and the same as a holistic .tar."""
    import tarfile

    from plugins import replay

    images = [np.full((120, 160, 3), 20 * k, np.uint8) for k in range(6)]
    rec = tmp_path / "rec"
    rec.mkdir()
    video = record_video(rec, images, t0_s=7.0, fps=10.0)
    tar = tmp_path / "holistic.tar"
    with tarfile.open(tar, "w") as t:
        t.add(video, arcname="CAM_A/cam.avi")
        t.add(video.with_suffix(".mcap"), arcname="CAM_A/cam.mcap")
    host = PluginHost(entry_points=False)
    host.register(replay, name="replay-under-test")
    for path, opts in ((video, {}), (tar, {"stream": "cam"})):
        cam = host.create("camera", "replay", PluginContext(host=host), {"path": str(path), **opts})
        cam.open()
        frames = []
        while (f := cam.read()) is not None:
            frames.append(f)
        cam.close()
        # the recorded timestamps from the .mcap, not frame index / fps
        assert [f.t_ns for f in frames] == [round((7.0 + k / 10.0) * 1e9) for k in range(6)]
