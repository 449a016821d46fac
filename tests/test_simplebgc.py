"""SimpleBGC serial API: frames from the specification, the stream-start command, and a
simulated controller on a real pty read by pyserial through the ``simplebgc`` plugin."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from conftest import small_room

from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from firmware_bridge import simplebgc as bgc
from firmware_bridge.emulators import SimClock, SimpleBgcEmulator
from firmware_bridge.pty_pair import PtyPair
from plugins import simplebgc as simplebgc_plugin
from plugins.sim.imu import ImuNoise, SimImu
from plugins.sim.trajectory import make_trajectory

# Written by hand from the spec: CMD_BOARD_INFO (86 = 0x56) with an empty payload.
# V1: '>' 0x56 0x00, header checksum 0x56 + 0x00 = 0x56, payload sum of nothing = 0x00.
BOARD_INFO_V1 = bytes.fromhex("3E 56 00 56 00")
# V2: the same header; CRC-16 over 56 00 56 = 0x0674, low byte first. The CRC value was
# computed with BaseCam's own SerialAPI_CRC16_Calculate (sbgc32-serial-api v2.2.1,
# serialAPI/core/lowLayer.c) compiled with gcc, not with this module.
BOARD_INFO_V2 = bytes.fromhex("24 56 00 56 74 06")
# CMD_DATA_STREAM_INTERVAL (85 = 0x55, 21 bytes, header 0x55 + 0x15 = 0x6A) asking for
# CMD_REALTIME_DATA_CUSTOM (88 = 0x58) every 5 ms with flags IMU_ANGLES | GYRO_DATA |
# ACC_DATA = 0x00000111; CRC 0xCD8B from BaseCam's function as above.
STREAM_V2 = bytes.fromhex(
    "24 55 15 6A  58 05 00  11 01 00 00 00 00 00 00  00  00 00 00 00 00 00 00 00 00  8B CD"
)


def test_frames_match_the_specification() -> None:
    assert bgc.frame(bgc.CMD_BOARD_INFO, b"", 1) == BOARD_INFO_V1
    assert bgc.frame(bgc.CMD_BOARD_INFO, b"", 2) == BOARD_INFO_V2
    assert bgc.stream_interval_command(bgc.CMD_REALTIME_DATA_CUSTOM, 5) == STREAM_V2
    assert bgc.crc16(b"123456789") == 0xBCDD  # BaseCam's function, same build
    dec = bgc.SbgcDecoder(strict=True)
    a, b, c = dec.feed(BOARD_INFO_V1 + BOARD_INFO_V2 + STREAM_V2)
    assert (a.cmd, a.version, a.payload) == (86, 1, b"")
    assert (b.cmd, b.version) == (86, 2)
    assert c.cmd == 85 and c.payload[0] == 88 and struct.unpack_from("<H", c.payload, 1) == (5,)


def test_realtime_data_4_layout_from_the_spec() -> None:
    """A REALTIME_DATA_4 payload laid out by hand: ACC/GYRO per axis interleaved, IMU_ANGLE
    at byte 32 (after serial/system errors, reserved bytes and six RC channels)."""
    p = bytearray(124)
    struct.pack_into("<6h", p, 0, 512, 164, 0, -328, -512, 0)  # acc r, gyro r, acc p, …
    struct.pack_into("<3h", p, 32, 4096, -2048, 8192)  # 90°, −45°, 180°
    (f,) = bgc.SbgcDecoder().feed(bgc.frame(bgc.CMD_REALTIME_DATA_4, bytes(p), 1))
    rt = bgc.parse_realtime(f)
    assert rt is not None and rt.acc == (512, 0, -512) and rt.gyro == (164, -328, 0)
    asm = bgc.SbgcAssembler(np.eye(3), timestamps="host")
    s = asm.push(f, host_t_ns=7)
    assert s.t_ns == 7
    assert np.allclose(s.accel, [9.80665, 0, -9.80665])  # 512 counts = 1 g
    assert np.allclose(np.degrees(s.gyro), [164 * 0.06103701895, -328 * 0.06103701895, 0])
    assert np.allclose(np.degrees(asm.angles_rad), [90.0, -45.0, 180.0])


def test_custom_data_timestamps_unwrap() -> None:
    asm = bgc.SbgcAssembler(np.eye(3), timestamps="device")
    out = []
    for ms in (65000, 65530, 4, 40):  # the 16-bit ms counter wraps after 65.535 s
        pay = bgc.encode_realtime_custom(ms, (0, 0, 0), (1, 2, 3), (0, 0, 512))
        out.append(asm.push(bgc.SbgcFrame(88, pay, 2, 0), 0).t_ns)
    assert out == [65_000_000_000, 65_530_000_000, 65_540_000_000, 65_576_000_000]
    assert bgc.parse_realtime(bgc.SbgcFrame(88, b"\0" * 5, 2, 0)) is None  # too short


def test_decoder_rejects_bad_checksums_and_zero_command() -> None:
    good = bgc.frame(bgc.CMD_REALTIME_DATA_3, bytes(63), 2)
    bad = bytearray(good)
    bad[10] ^= 0x01
    zero = bytes.fromhex("3E 00 00 00 00")  # CMD_ID 0 is invalid
    dec = bgc.SbgcDecoder()
    got = dec.feed(zero + bytes(bad) + good)
    assert [f.offset for f in got] == [len(zero) + len(bad)]
    assert dec.checksum_errors >= 2
    assert bgc.SbgcDecoder(version=1).feed(good) == []  # a V2 frame when reading V1
    with pytest.raises(ConfigError, match="1 or 2"):
        bgc.SbgcDecoder(version=3)


def _walk(seconds: float, rate: float = 200.0):
    traj = make_trajectory("traditional", small_room(), seed=2, swing_rate_hz=0.5)
    return list(SimImu(traj, rate_hz=rate, noise=ImuNoise(), seed=2).samples(0.0, seconds))


@pytest.mark.parametrize("version", [1, 2])
def test_plugin_starts_the_stream_and_reads_the_controller_over_a_pty(version: int) -> None:
    sent = _walk(1.0)
    host = PluginHost(entry_points=False)
    host.register(simplebgc_plugin, name="simplebgc-under-test")
    ctx = PluginContext(host=host)
    with PtyPair() as pty:
        src = host.create(
            "motion_source",
            "simplebgc",
            ctx,
            {"port": pty.port, "version": version, "baudrate": 115200, "interval_ms": 5},
        )
        emu = SimpleBgcEmulator(pty, sent, clock=SimClock(offset_s=3.0)).start()
        src.open()
        got = []
        while (s := src.read(0.3)) is not None:
            got.append(s)
        stats = src.stats()
        src.close()
        emu.stop()
    # the host sent the stream request (the real command on the real port path)
    (req,) = emu.commands
    assert req.cmd == bgc.CMD_DATA_STREAM_INTERVAL and req.version == version
    assert req.payload[0] == bgc.CMD_REALTIME_DATA_CUSTOM
    assert struct.unpack_from("<HI", req.payload, 1) == (5, bgc.IMU_FLAGS)
    assert src.reader.assembler.confirmed == [bgc.CMD_DATA_STREAM_INTERVAL]
    assert len(got) == len(sent) == 200 and stats["checksum_errors"] == 0
    # device time: the controller's ms clock, 3 s ahead of the simulator's
    assert got[0].t_ns == 3_000_000_000 and got[-1].t_ns - got[0].t_ns == 995_000_000
    gyro_lsb = math.radians(0.06103701895)
    for a, b in zip(sent, got):
        assert np.allclose(b.gyro, a.gyro, atol=gyro_lsb)
        assert np.allclose(b.accel, a.accel, atol=9.80665 / 512)


def test_realtime_data_4_stream_and_host_stamps() -> None:
    sent = _walk(0.3)
    with PtyPair() as pty:
        r = bgc.simplebgc_reader(pty.port, stream="rt4", timestamps="device", version=1)
        emu = SimpleBgcEmulator(pty, sent, clock=SimClock(realtime=True)).start()
        t0 = time.monotonic_ns()
        r.open()
        got = list(r.iter_samples(0.3))
        r.close()
        emu.stop()
    assert emu.commands[0].payload[0] == bgc.CMD_REALTIME_DATA_4
    # REALTIME_DATA_4 carries no device time: the host's receive time (less the wire
    # time of the bytes after the frame) is used, monotonic, spanning the 0.3 s stream
    # (a pty delivers in bursts: a frame followed by k more in the same read is stamped
    # k · 132 bytes · 87 µs earlier, as on a 115200-baud wire; so allow a burst's worth)
    assert len(got) == 60 and got[0].t_ns >= t0 - 200_000_000
    assert np.all(np.diff([s.t_ns for s in got]) >= 0)
    # (the upper bound catches a wrong unit, ms for µs; a loaded machine only stretches it)
    assert 0.2 < (got[-1].t_ns - got[0].t_ns) * 1e-9 < 30.0


def test_bad_options_fail_before_anything_opens() -> None:
    with pytest.raises(ConfigError, match="'custom' or 'rt4'"):
        bgc.simplebgc_reader("loop://", stream="rt9")
    with pytest.raises(ConfigError, match="interval_ms"):
        bgc.simplebgc_reader("loop://", interval_ms=0)
