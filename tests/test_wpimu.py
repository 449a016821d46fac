"""The project's wpimu link: the MicroPython firmware compiled with mpy-cross, run under
CPython against the MPU-6050 register model, its bytes decoded by the host over a pty."""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
from pathlib import Path

import mpy_cross
import numpy as np
import pytest
from conftest import small_room

from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from firmware_bridge import wpimu as wp
from firmware_bridge.emulators import Mpu6050Model, SimClock, WpImuBoard, load_firmware
from firmware_bridge.firmware import FIRMWARE_DIR, SOURCES
from firmware_bridge.pty_pair import PtyPair
from plugins import wpimu as wpimu_plugin
from plugins.sim.imu import ImuNoise, SimImu
from plugins.sim.trajectory import make_trajectory


def _mpy_cross(src: Path, out: Path) -> subprocess.CompletedProcess:
    mpy_cross.fix_perms()
    return subprocess.run(
        [mpy_cross.mpy_cross, "-o", str(out), str(src)], capture_output=True, text=True
    )


def test_firmware_compiles_with_mpy_cross(tmp_path: Path) -> None:
    for name in SOURCES:
        out = tmp_path / name.replace(".py", ".mpy")
        res = _mpy_cross(FIRMWARE_DIR / name, out)
        assert res.returncode == 0, res.stderr
        assert out.read_bytes()[:2] == b"M\x06"  # .mpy version 6 (MicroPython ≥ 1.19)
    # the compiler really checks: CPython-only syntax is refused
    bad = tmp_path / "bad.py"
    shutil.copy(FIRMWARE_DIR / "wpimu_fw.py", bad)
    bad.write_text(bad.read_text() + "\ntype Alias = int\n")
    assert _mpy_cross(bad, tmp_path / "bad.mpy").returncode != 0


def test_frame_format_from_the_protocol_text() -> None:
    fw = load_firmware()
    # CRC-16/CCITT-FALSE check value, both implementations
    assert fw.crc16(b"123456789") == wp.crc16(b"123456789") == 0x29B1
    # a sample frame laid out by hand: t = 1 000 000 µs, gyro (131, 0, −131) at FS_SEL 0,
    # accel (0, 0, 16384) at AFS_SEL 0, temp raw −1 (36.53 − 1/340 °C), ranges 0x00
    payload = struct.pack("<I7hB", 1_000_000, 131, 0, -131, 0, 0, 16384, -1, 0)
    body = bytes((1, 0x01, 19, 7)) + payload
    want = b"\xa5\x5a" + body + struct.pack("<H", wp.crc16(body))
    assert fw.frame(0x01, 7, payload) == want == wp.frame(0x01, 7, payload)
    (f,) = wp.WpImuDecoder(strict=True).feed(want)
    s = wp.parse_sample(f.payload)
    assert f.seq == 7 and s.t_us == 1_000_000
    assert np.allclose(np.degrees(s.gyro_rad_s), [1.0, 0.0, -1.0])
    assert np.allclose(s.accel_mps2, [0, 0, 9.80665])
    # another protocol version is noticed, not misread
    v2 = wp.frame(0x01, 7, payload, version=2)
    assert v2[2] == 2 and v2[3:-2] == want[3:-2]
    dec = wp.WpImuDecoder()
    assert dec.feed(v2) == [] and dec.unknown == 1


def test_firmware_configures_the_chip_like_the_datasheet() -> None:
    clock = SimClock()
    chip = Mpu6050Model([], clock)
    fw = load_firmware().Firmware(chip, _Sink(), clock, rate_hz=200)
    assert chip.asleep
    fw.start()
    assert not chip.asleep
    assert dict(chip.writes) == {
        0x6B: 0x01,
        0x1A: 0x02,
        0x19: 4,
        0x1B: 3 << 3,
        0x1C: 2 << 3,
        0x38: 1,
    }
    assert chip.rate_hz == 200.0 and fw.imu.rate_hz == 200
    chip.regs[0x75] = 0x71  # an MPU-9250 answers 0x71: refused with a clear error
    with pytest.raises(OSError, match="WHO_AM_I 0x71"):
        load_firmware().Firmware(chip, _Sink(), clock).start()


class _Sink:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> int:
        self.data += b
        return len(b)


def _walk(seconds: float):
    traj = make_trajectory("traditional", small_room(), seed=3, swing_rate_hz=0.5)
    return list(SimImu(traj, rate_hz=200.0, noise=ImuNoise(), seed=3).samples(0.0, seconds))


def test_firmware_on_the_register_model_decoded_by_the_host_over_a_pty() -> None:
    sent = _walk(2.0)
    # the device clock starts 1 s before MicroPython's ticks_us wraps (2^30 µs)
    start = (1 << 30) * 1e-6 - 1.0
    host = PluginHost(entry_points=False)
    host.register(wpimu_plugin, name="wpimu-under-test")
    with PtyPair() as pty:
        src = host.create("motion_source", "wpimu", PluginContext(host=host), {"port": pty.port})
        src.open()
        board = WpImuBoard(pty, sent, clock=SimClock(offset_s=start)).start()
        got = []
        while (s := src.read(0.3)) is not None:
            got.append(s)
        stats = src.stats()
        src.close()
        assert board.join(2.0) and board.error is None
    assert len(got) == len(sent) == 400
    assert stats["checksum_errors"] == 0 and stats["bad_bytes"] == 0 and stats["lost_frames"] == 0
    assert stats["board"] == {
        "firmware": "1.0",
        "who_am_i": 0x68,
        "rate_hz": 200,
        "board": "sim-pico",
    }
    # the firmware stamps each sample when it reads it (polling every 200 µs), on its own
    # µs clock from its start, accumulated across MicroPython's ticks_us wrap
    t_dev = np.array([s.t_ns for s in got]) * 1e-9
    t_sim = np.array([s.t_ns for s in sent]) * 1e-9
    assert np.all(np.diff(t_dev) > 0) and np.all(np.abs(t_dev - t_sim) <= 2.1e-4)
    gyro_lsb = math.radians(1 / 16.4)
    acc_lsb = 9.80665 / 4096
    for a, b in zip(sent, got):
        assert np.allclose(b.gyro, a.gyro, atol=gyro_lsb)
        assert np.allclose(b.accel, a.accel, atol=acc_lsb)


def test_host_unwraps_the_32_bit_microsecond_clock() -> None:
    asm = wp.WpImuAssembler(np.eye(3))
    out = []
    for k, t in enumerate((2**32 - 10_000, 2**32 - 5_000, 0, 5_000)):
        s = wp.WpSample(t, (0, 0, 0), (0, 0, 8192), 0, 3, 2)
        out.append(asm.push(wp.WpFrame(wp.T_SAMPLE, k, wp.encode_sample(s), 0), 0).t_ns)
    assert np.diff(out).tolist() == [5_000_000] * 3 and asm.lost == 0
    asm.push(wp.WpFrame(wp.T_SAMPLE, 9, wp.encode_sample(s), 0), 0)
    assert asm.lost == 5  # sequence 4 … 8 missing
