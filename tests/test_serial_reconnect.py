"""A serial port that disappears and comes back, and motion sources opened by URL.

The port is opened through a symlink, as udev's ``/dev/serial/by-id/…`` names are: the
device is unplugged (its pty closed), comes back as another pty, and the symlink is
pointed at it, as udev does when the adapter is plugged in again."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from edge import ImuSample
from edge.errors import ConfigError, MotionSourceError
from firmware_bridge.pty_pair import PtyPair, Wt901StreamWriter
from firmware_bridge.url import parse_source_url, reader_for_url
from firmware_bridge.wt901 import GYRO_FULL_SCALE, Wt901Encoder, wt901_reader


def _samples(k0: int, n: int) -> list[ImuSample]:
    return [
        ImuSample(
            (k0 + k) * 5_000_000, np.array([0.01 * (k0 + k), 0.0, 0.1]), np.array([0, -9.8, 0.0])
        )
        for k in range(n)
    ]


def _wait(cond, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_port_unplugged_and_plugged_in_again(tmp_path: Path) -> None:
    link = tmp_path / "usb-WitMotion-if00"
    enc = Wt901Encoder(np.eye(3), with_time=True)
    first = PtyPair()
    os.symlink(first.port, link)
    reader = wt901_reader(
        str(link), baudrate=230400, R_cam_dev=np.eye(3), timestamps="device", reconnect_s=5.0
    )
    reader.open()
    first.release_slave()
    w = Wt901StreamWriter(first, _samples(0, 100), 200.0, enc, realtime=False).start()
    got = []
    while len(got) < 100:
        s = reader.read(2.0)
        assert s is not None
        got.append(s)
    w.join(2.0)
    first.unplug()  # the cable is pulled …
    assert _wait(lambda: reader.state == "reconnecting")
    assert reader.read(0.2) is None  # … the source says nothing, it does not fail
    second = PtyPair()  # … and plugged in again: a new tty, the same by-id name
    link.unlink()
    os.symlink(second.port, link)
    assert _wait(lambda: reader.state == "streaming")
    second.release_slave()
    w = Wt901StreamWriter(second, _samples(100, 100), 200.0, enc, realtime=False).start()
    while len(got) < 200:
        s = reader.read(2.0)
        assert s is not None
        got.append(s)
    codes = [a.code for a in reader.take_alerts()]
    reader.close()
    w.stop()
    first.close()
    second.close()
    assert codes == ["motion-source-lost", "motion-source-back"]
    assert reader.disconnects == 1 and reader.reconnects == 1
    assert [s.t_ns for s in got] == [k * 5_000_000 for k in range(200)]  # nothing lost
    assert np.allclose(got[150].gyro, [1.5, 0, 0.1], atol=GYRO_FULL_SCALE / 32768)


def test_port_that_does_not_come_back_fails_once_with_its_name(tmp_path: Path) -> None:
    link = tmp_path / "ttyIMU"
    pty = PtyPair()
    os.symlink(pty.port, link)
    reader = wt901_reader(str(link), baudrate=115200, reconnect_s=0.5)
    reader.open()
    pty.release_slave()
    pty.unplug()
    link.unlink()
    t0 = time.monotonic()
    with pytest.raises(MotionSourceError, match=rf"WT901 on {link}: gone for 0.5 s, gave up"):
        while time.monotonic() - t0 < 60.0:  # a guard against a hang, not a measurement
            reader.read(0.1)
    assert [a.code for a in reader.take_alerts()] == ["motion-source-lost", "motion-source-failed"]
    reader.close()


def test_source_urls_in_serial_for_url_style() -> None:
    assert parse_source_url("wt901:/dev/ttyUSB0?baudrate=115200&mount=z,-x,-y") == (
        "wt901",
        "/dev/ttyUSB0",
        {"baudrate": 115200, "mount": "z,-x,-y"},
    )
    # query keys the protocol does not know stay with the device for pyserial
    assert parse_source_url("simplebgc:loop://?logging=debug&version=1") == (
        "simplebgc",
        "loop://?logging=debug",
        {"version": 1},
    )
    assert parse_source_url("dualshock:hid://054c:09cc")[:2] == ("dualshock", "hid://054c:09cc")
    with pytest.raises(ConfigError, match="PROTOCOL:DEVICE"):
        parse_source_url("/dev/ttyUSB0")
    with pytest.raises(ConfigError, match="baudrate='fast' is not a int"):
        parse_source_url("wpimu:/dev/ttyACM0?baudrate=fast")


def test_loop_url_through_pyserial() -> None:
    """pyserial's loop:// echoes what is written: the SimpleBGC reader's stream request
    comes back to it as a frame (the real port path, no device at all)."""
    r = reader_for_url("simplebgc:loop://?version=2&interval_ms=10")
    r.open()
    assert _wait(lambda: r.codec.frames >= 1, 2.0)
    r.close()
    assert r.codec.checksum_errors == 0 and r.codec.bad_bytes == 0
    with pytest.raises(MotionSourceError, match="cannot open the serial port"):
        reader_for_url("wt901:/dev/no-such-imu").open()


def test_connection_alerts_reach_the_session_through_the_motion_feed(tmp_path: Path) -> None:
    """The loop's motion feed hands the reader's lost / back alerts to the motion monitor,
    from which the collection processor raises them through the event hooks."""
    from edge.collection.motion import MotionMonitor
    from edge.host.motion_feed import MotionFeed
    from plugins.wt901 import Wt901Source

    link = tmp_path / "imu"
    first = PtyPair()
    os.symlink(first.port, link)
    src = Wt901Source(None, port=str(link), baudrate=230400, reconnect_s=5.0)
    mon = MotionMonitor(800.0, 0.01)
    feed = MotionFeed("wt901", src, mon)
    assert feed.start()
    first.unplug()
    assert _wait(lambda: src.reader.state == "reconnecting")
    second = PtyPair()
    link.unlink()
    os.symlink(second.port, link)
    assert _wait(lambda: src.reader.state == "streaming")
    assert _wait(lambda: len(mon._notes) >= 2)
    feed.stop()
    first.close()
    second.close()
    assert [a.code for a in mon.take_notes()] == ["motion-source-lost", "motion-source-back"]
