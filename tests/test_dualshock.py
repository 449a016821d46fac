"""DualShock 4 / DualSense over HID: a recorded report stream of a real controller, the
calibration report, the report layouts of the kernel driver, and a device that goes away."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from edge.errors import ConfigError, MotionSourceError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from firmware_bridge import dualshock as ds
from firmware_bridge.recorded import RecordedHidDevice, read_recording, write_recording
from firmware_bridge.transport import hid_device
from plugins import dualshock as dualshock_plugin

DATA = Path(__file__).parent / "data"
REC = DATA / "ds4-clone-usb.hidrec.jsonl"


def _plugin_source(options: dict):
    host = PluginHost(entry_points=False)
    host.register(dualshock_plugin, name="dualshock-under-test")
    return host.create("motion_source", "dualshock", PluginContext(host=host), options)


def test_recorded_ds4_stream_through_the_plugin() -> None:
    src = _plugin_source({"recording": str(REC), "realtime": False, "reconnect_s": 0.0})
    src.open()
    got = []
    with pytest.raises(MotionSourceError, match=r"DualShock 4 on hid://054c:05c4: read failed"):
        while True:  # the recording ends: the device disappears
            s = src.read(1.0)
            assert s is not None
            got.append(s)
    stats = src.stats()
    src.close()
    assert len(got) == 16 and stats["calibration"] == "report 0x02" and stats["bad_bytes"] == 0
    # a controller lying still: gravity alone, within 1.2 % (9.75 … 9.92 m/s²) as this
    # clone's calibration report scales it
    g = np.linalg.norm([s.accel for s in got], axis=1)
    assert np.all(np.abs(g - 9.80665) < 0.012 * 9.80665)
    # face up on the rig (mount x,-y,-z): gravity's reaction is camera up, −y
    assert all(s.accel[1] < -9.5 for s in got)
    # the sensor clock: 748 ticks of 16/3 µs between reports (250 Hz)
    assert np.diff([s.t_ns for s in got]).tolist() == [pytest.approx(3_989_333, abs=1)] * 15
    assert max(np.linalg.norm(s.gyro) for s in got) < math.radians(3.0)  # at rest


def test_calibration_report_of_the_recording_by_hand() -> None:
    header, reports = read_recording(REC)
    cal_bytes = bytes.fromhex(header["feature_reports"]["2"])
    cal = ds.Calibration.from_report(cal_bytes, "ds4")
    # biases 0, pitch/yaw/roll plus 0x227D = 8829, minus 0xDDDC = −8740, speed plus and
    # minus 0x021C = 540, acc plus 0x2000 = 8192, minus 0xE000 = −8192 (bytes 1 … 34)
    assert struct.unpack_from("<17h", cal_bytes, 1)[3:5] == (8829, -8740)
    assert np.allclose(np.degrees(cal.gyro_scale), 1080 / (8829 + 8740))
    assert np.allclose(cal.accel_scale, 2 * 9.80665 / 16384) and np.allclose(cal.accel_bias, 0)
    # the first report by hand: gyro at 13 (−16, −7, −18), accel at 19 (234, 8040, 1294)
    m = ds.ControllerDecoder("ds4").feed(reports[0][1])[0]
    assert m.gyro == (-16, -7, -18) and m.accel == (234, 8040, 1294) and m.timestamp == 3110
    with pytest.raises(ConfigError, match="expected id 0x02 of 37 bytes"):
        ds.Calibration.from_report(b"\x05" + bytes(40), "ds4")


def test_bluetooth_and_dualsense_layouts_of_the_kernel_driver() -> None:
    for (model, rid), lay in ds.LAYOUTS.items():
        rep = ds.encode_report(lay, 123456, (1, -2, 3), (-4, 5, -6), counter=9)
        assert rep[0] == rid and len(rep) == lay.size
        (m,) = ds.ControllerDecoder(model).feed(rep)
        assert m.gyro == (1, -2, 3) and m.accel == (-4, 5, -6)
        assert m.timestamp == 123456 & ((1 << lay.timestamp_bits) - 1)
    # hid-playstation's struct offsets: DualSense USB gyro at 16, BT at 17 (after seq_tag)
    assert ds.LAYOUTS[("dualsense", 0x01)].gyro == 16 and ds.LAYOUTS[("dualsense", 0x31)].gyro == 17
    # Bluetooth CRC-32 seeded with 0xA1: a flipped bit is caught
    lay = ds.LAYOUTS[("ds4", 0x11)]
    rep = bytearray(ds.encode_report(lay, 1, (0, 0, 0), (0, 0, 0)))
    rep[20] ^= 0x10
    dec = ds.ControllerDecoder("ds4")
    assert dec.feed(bytes(rep)) == [] and dec.checksum_errors == 1
    # the DS4's Bluetooth calibration report: plus, plus, plus, minus, minus, minus + CRC
    fields = (0, 0, 0, 8000, 8100, 8200, -8000, -8100, -8200, 540, 540)
    fields += (8192, -8192) * 3
    body = b"\x05" + struct.pack("<17h", *fields) + b"\x00\x00"  # 37 bytes before the CRC
    cal = ds.Calibration.from_report(body + struct.pack("<I", ds.bt_crc32(0xA3, body)), "ds4", True)
    assert np.allclose(np.degrees(cal.gyro_scale), [1080 / 16000, 1080 / 16200, 1080 / 16400])
    with pytest.raises(ConfigError, match="CRC-32"):
        ds.Calibration.from_report(body + b"\0\0\0\0", "ds4", True)


def test_simulated_dualsense_recording_round_trip(tmp_path: Path) -> None:
    """A recording written from known motion decodes back to it (DualSense, USB)."""
    lay = ds.LAYOUTS[("dualsense", 0x01)]
    cal = ds.Calibration.nominal()
    R = ds.parse_mount(ds.DEFAULT_MOUNT)
    rng = np.random.default_rng(0)
    truth, reports = [], []
    for k in range(50):
        g, a = rng.normal(0, 1.0, 3), rng.normal(0, 3.0, 3) + [0, -9.8, 0]
        gd, ad = ds.counts_for(cal, R.T @ g, R.T @ a)
        reports.append((k * 4_000_000, ds.encode_report(lay, k * 12_000, gd, ad, counter=k)))
        truth.append((g, a))
    path = tmp_path / "ds.jsonl"
    write_recording(
        path, {"vendor_id": 0x054C, "product_id": 0x0CE6, "feature_reports": {}}, reports
    )
    src = _plugin_source({"recording": str(path), "realtime": False, "reconnect_s": 0.0})
    src.open()
    got = [src.read(1.0) for _ in range(50)]
    src.close()
    assert src.stats()["calibration"] == "nominal"  # no calibration report: nominal scales
    for (g, a), s in zip(truth, got):
        assert np.allclose(s.gyro, g, atol=math.radians(1 / 16.4))
        assert np.allclose(s.accel, a, atol=9.80665 / 8192)
    assert [s.t_ns for s in got[:3]] == [0, 4_000_000, 8_000_000]  # 12000 ticks of 1/3 µs


def test_a_controller_that_disappears_and_comes_back() -> None:
    """Unplugged after its 16 reports: the reader says so, reopens (the controller is back
    on the second try) and reads on; alerts lost → back."""
    attempts = []

    def factory():
        attempts.append(1)
        if len(attempts) == 2:  # first reconnect attempt: not there yet
            raise_on_open = RecordedHidDevice(REC)
            raise_on_open.header = {**raise_on_open.header, "vendor_id": -1}
            return raise_on_open
        return RecordedHidDevice(REC)

    r = ds.controller_reader("hid://054c:05c4", device_factory=factory, reconnect_s=5.0)
    r.open()
    got = []
    while len(got) < 32:
        s = r.read(3.0)
        assert s is not None, r.stats()
        got.append(s)
    codes = [a.code for a in r.take_alerts()]
    r.close()
    # (the second playback ends too, so a second loss may already be queued)
    assert codes[:2] == ["motion-source-lost", "motion-source-back"]
    assert r.disconnects >= 1 and r.reconnects >= 1 and len(attempts) >= 3


def test_no_device_here_names_it() -> None:
    """The real hidapi on this machine: no controller is attached."""
    pytest.importorskip("hid")
    assert hid_device.enumerate_devices(ds.SONY, 0) == []
    t = hid_device.Transport("hid://054c:09cc", label="DualShock 4")
    with pytest.raises(MotionSourceError, match=r"DualShock 4 on hid://054c:09cc: cannot open"):
        t.open()
    with pytest.raises(MotionSourceError, match="no DualShock 4 / DualSense found"):
        ds.controller_reader("auto")
    with pytest.raises(ConfigError, match="hid://VID:PID"):
        hid_device.parse_hid_url("hid://sony")
