"""The ``v4l2`` camera without a camera: device listing on a fake sysfs tree, and the
backend's frame handling and reconnect logic over a stand-in for ``cv2.VideoCapture``
that plays simulator renders, fails (the camera is unplugged) and comes back.

OpenCV's own V4L2 path (``cv2.VideoCapture(path, cv2.CAP_V4L2)``) cannot run here: there
is no /dev/video* and no kernel module on these machines (docs/hardware.md)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import save_camera_intrinsics
from edge.cli.collect import make_processor_factory
from edge.dataset.format import Dataset
from edge.errors import CameraError, ConfigError
from edge.host import config as edge_config
from edge.host.hookspecs import Registration, hookimpl
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from plugins.v4l2 import formats
from plugins.v4l2.camera import V4l2Camera
from plugins.v4l2.listing import find_device, list_devices

USB = "devices/pci0000:00/0000:00:14.0/usb1/1-2"


def fake_sysfs(root: Path) -> Path:
    """A sysfs tree as a Logitech C920 on USB port 1-2 (serial 1A2B3C4D) makes it, with its
    metadata node, plus a platform camera with no USB parent."""

    def node(devdir: Path, name: str, index: int, iface: Path | None) -> None:
        d = devdir / "video4linux" / name
        d.mkdir(parents=True)
        (d / "name").write_text("HD Pro Webcam C920\n" if iface else "platform-cam\n")
        (d / "index").write_text(f"{index}\n")
        if iface is not None:
            os.symlink(os.path.relpath(iface, d), d / "device")
        cls = root / "class" / "video4linux"
        cls.mkdir(parents=True, exist_ok=True)
        os.symlink(os.path.relpath(d, cls), cls / name)

    usb = root / USB
    iface = usb / "1-2:1.0"
    iface.mkdir(parents=True)
    for f, v in {
        "idVendor": "046d",
        "idProduct": "082d",
        "serial": "1A2B3C4D",
        "product": "HD Pro Webcam C920",
    }.items():
        (usb / f).write_text(v + "\n")
    node(iface, "video0", 0, iface)
    node(iface, "video1", 1, iface)
    node(root / "devices/platform/cam", "video2", 0, None)
    return root / "class" / "video4linux"


def test_listing_on_a_fake_sysfs_tree(tmp_path: Path) -> None:
    cls = fake_sysfs(tmp_path)
    devs = list_devices(cls)
    assert [d.node for d in devs] == ["video0", "video2", "video1"]  # capture nodes first
    c920 = devs[0]
    assert (c920.name, c920.vendor_id, c920.product_id, c920.serial) == (
        "HD Pro Webcam C920",
        "046d",
        "082d",
        "1A2B3C4D",
    )
    assert c920.usb_port == "1-2" and c920.key == "usb-046d-082d-1A2B3C4D"
    assert devs[1].key == "v4l2-platform-cam" and not devs[2].capture
    assert find_device("0", devs) is c920 and find_device("/dev/video2", devs) is devs[1]
    assert find_device("c920", devs) is c920 and find_device("usb-046d-082d-1A2B3C4D", devs) is c920
    assert find_device("nothing", devs) is None
    assert list_devices(tmp_path / "no-sysfs") == []


def test_fmtdesc_layout() -> None:
    """``struct v4l2_fmtdesc`` as the kernel fills it (64 bytes, FOURCC at byte 44)."""
    assert formats.FMTDESC.size == 64
    buf = formats.FMTDESC.pack(0, 1, 1, b"Motion-JPEG", cv2.VideoWriter_fourcc(*"MJPG"), 0, 0, 0, 0)
    assert formats.unpack_fmtdesc(buf) == ("MJPG", "Motion-JPEG")
    assert formats.list_formats("/dev/video-none") == []


class FrameSource:
    """Renders of the sim camera, shared by every (re)opened capture."""

    def __init__(self, n: int, tmp: Path) -> None:
        from test_motion_session import PATH_TOML

        from edge.host.hookspecs import PluginContext
        from plugins.sim.camera import SimCamera

        path = tmp / "orbit.toml"
        path.write_text(PATH_TOML)  # a walk with the Nestmarker in view
        self.cam = SimCamera(
            PluginContext(host=PluginHost()),
            scene="pump-room",
            trajectory="scripted",
            path=str(path),
            frames=n,
            width=320,
            height=240,
            fps=10.0,
            noise=False,
            exposure_s=0.002,
        )
        self.intrinsics = self.cam.open()
        self.served = 0
        self.t_ns = 0  # the simulated exposure time of the last frame served

    def next(self) -> np.ndarray | None:
        f = self.cam.read()
        if f is None:
            return None
        self.served += 1
        self.t_ns = f.t_ns
        return f.image


class PlainSource:
    """Plain 320×240 frames, for the tests that need no marker."""

    intrinsics = None

    def __init__(self) -> None:
        self.served = 0

    def next(self) -> np.ndarray:
        self.served += 1
        return np.full((240, 320, 3), self.served % 256, np.uint8)


class FlakyCapture:
    """Stands in for ``cv2.VideoCapture``: the V4L2 properties it is given, frames from
    ``source``; ``fail_after`` reads, it fails (unplugged)."""

    def __init__(self, source: FrameSource, fail_after: int | None) -> None:
        self.source = source
        self.fail_after = fail_after
        self.props: dict[int, float] = {}
        self.reads = 0
        self.calls: list[int] = []
        self.opened = True

    def isOpened(self) -> bool:
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        self.calls.append(prop)
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        # the driver delivers the size it has (the sim's 320x240), whatever was asked, and
        # the buffer time of the last frame (ms): the simulator's, so that the session's
        # speed gates see the walk's real speeds whatever this machine's pace
        size = {cv2.CAP_PROP_FRAME_WIDTH: 320.0, cv2.CAP_PROP_FRAME_HEIGHT: 240.0}
        if prop == cv2.CAP_PROP_POS_MSEC:
            return getattr(self.source, "t_ns", 0) / 1e6
        return size.get(prop, self.props.get(prop, 0.0))

    def read(self):
        self.reads += 1
        if self.fail_after is not None and self.reads > self.fail_after:
            return False, None
        img = self.source.next()
        return (img is not None), img

    def release(self) -> None:
        self.opened = False


class FlakyV4l2(V4l2Camera):
    """The real backend; only the OpenCV capture is a stand-in. Unplugged after 12 frames;
    the first two reopen attempts find nothing, the third finds the camera again."""

    plan: list = []
    source: FrameSource | PlainSource

    def clock_ns(self) -> int:  # type: ignore[override]
        """The simulator's clock: frame times follow the walk, not this machine's pace."""
        return int(getattr(self.source, "t_ns", 0))

    def _open_capture(self, path: str):
        step = self.plan.pop(0) if self.plan else "ok"
        if step == "absent":
            cap = FlakyCapture(self.source, None)
            cap.opened = False
            return cap
        return FlakyCapture(self.source, step if isinstance(step, int) else None)


def test_configuration_order_and_exposure(tmp_path: Path) -> None:
    src = PlainSource()
    cam = FlakyV4l2(
        None, device="0", sysfs=str(fake_sysfs(tmp_path)), exposure_s=0.004, focus=30, fourcc="YUYV"
    )
    cam.source = src
    FlakyV4l2.plan = ["ok"]
    cam.open()
    calls = cam._cap.calls
    assert calls.index(cv2.CAP_PROP_FOURCC) < calls.index(cv2.CAP_PROP_FRAME_WIDTH)  # FOURCC first
    p = cam._cap.props
    assert p[cv2.CAP_PROP_AUTO_EXPOSURE] == 1 and p[cv2.CAP_PROP_EXPOSURE] == pytest.approx(
        40
    )  # 100 µs units
    assert p[cv2.CAP_PROP_AUTOFOCUS] == 0 and p[cv2.CAP_PROP_FOCUS] == 30
    assert p[cv2.CAP_PROP_BUFFERSIZE] == 1
    f = cam.read()
    assert f.exposure_s == 0.004 and f.source == "v4l2:video0" and f.index == 0
    cam.close()
    with pytest.raises(CameraError, match="no camera matches 'Brio'"):
        FlakyV4l2(None, device="Brio", sysfs=str(tmp_path / "class/video4linux")).open()
    with pytest.raises(ConfigError, match="must be > 0"):
        V4l2Camera(None, width=0)


def test_unplugged_camera_reconnects_and_the_session_keeps_every_sample(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("WATCHPOSE_CAMERAS", str(tmp_path / "store"))
    sysfs = fake_sysfs(tmp_path / "sys")
    source = FrameSource(26, tmp_path)
    # calibrated earlier (calibrate-camera): picked up by the camera key when it opens
    save_camera_intrinsics("usb-046d-082d-1A2B3C4D", source.intrinsics, rms_px=0.2)

    class Plugin:
        @hookimpl
        def watchpose_register_cameras(self):
            return [Registration("flaky-v4l2", FlakyV4l2, "test")]

    FlakyV4l2.source = source
    FlakyV4l2.plan = [10, "absent", "absent", "ok"]
    host = PluginHost()
    host.register(Plugin(), name="flaky")
    out = tmp_path / "ds"
    cfg = edge_config.load(
        overrides=[
            f"camera.flaky-v4l2.sysfs={sysfs}",
            "camera.flaky-v4l2.reconnect_s=10",
            "camera.flaky-v4l2.width=320",
            "camera.flaky-v4l2.height=240",
            "collect.lambdas=[0.0]",
            "collect.rho=1.0",
        ],
        **{
            "session.camera": "flaky-v4l2",
            "session.tracker": "aruco",
            "session.sinks": ["dataset"],
            "session.out": str(out),
            "session.max_frames": 24,
            "session.queue_size": 64,
        },
    )
    parts = build_parts(host, cfg)
    summary = Session(host, cfg, parts, processor_factory=make_processor_factory(cfg, False)).run()
    cam = parts.camera
    assert cam.intrinsics_source == "camera store (usb-046d-082d-1A2B3C4D)"
    assert cam.disconnects == 1 and cam.reconnects == 1 and FlakyV4l2.plan == []
    assert summary.end_reason.startswith("max_frames") and summary.captured == 24
    assert summary.accepted > 10  # samples from before and after the unplug
    ds = Dataset.open(out, check_images=True)
    assert len(ds.samples()) == summary.accepted  # nothing kept was lost


def test_camera_that_does_not_come_back_fails_with_its_path(tmp_path: Path) -> None:
    cam = FlakyV4l2(None, device="0", sysfs=str(fake_sysfs(tmp_path)), reconnect_s=0.5)
    cam.source = PlainSource()
    FlakyV4l2.plan = [1, "absent", "absent", "absent", "absent"]
    cam.open()
    assert cam.read() is not None
    with pytest.raises(CameraError, match=r"v4l2 /dev/video0: gone for 0.5 s"):
        cam.read()
