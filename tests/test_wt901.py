"""WT901 protocol codec, and the simulated IMU over a real pseudo-terminal read by pyserial."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import small_room
from hypothesis import given, settings
from hypothesis import strategies as st

from edge import geometry
from edge.errors import ConfigError, InputError, MotionSourceError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.types import ImuSample
from firmware_bridge import wt901
from firmware_bridge.pty_pair import PtyPair, Wt901StreamWriter
from firmware_bridge.wt901 import (
    ACCEL_FULL_SCALE,
    GYRO_FULL_SCALE,
    Wt901Assembler,
    Wt901Decoder,
    Wt901Encoder,
    parse_mount,
    wt901_reader,
)
from plugins import wt901 as wt901_plugin
from plugins.sim.imu import ImuNoise, SimImu
from plugins.sim.trajectory import make_trajectory

# 0x51 acceleration (0, 0, +1 g) at 25.00 °C, worked out by hand from the datasheet:
# az = 1 g → 32768/16 = 2048 = 0x0800; T = 2500 = 0x09C4;
# SUM = 0x55 + 0x51 + 0x08 + 0xC4 + 0x09 = 0x17B → 0x7B
EXAMPLE_ACCEL = bytes.fromhex("55 51 00 00 00 00 00 08 C4 09 7B")


def test_example_packet_decodes_per_datasheet() -> None:
    (pkt,) = Wt901Decoder(strict=True).feed(EXAMPLE_ACCEL)
    assert pkt.kind == 0x51 and pkt.name == "acceleration" and pkt.offset == 0
    assert np.allclose(pkt.vector, [0.0, 0.0, 9.8])
    assert pkt.temperature_c == 25.0
    data, sat = wt901.encode_accel(np.array([0.0, 0.0, 9.8]), 25.0)
    assert data == EXAMPLE_ACCEL and not sat


def test_encoder_decoder_round_trip_with_mount_and_angles() -> None:
    rng = np.random.default_rng(0)
    mount = parse_mount("z,-x,-y")
    enc = Wt901Encoder(R_cam_dev=mount, with_time=True)
    dec = Wt901Decoder(strict=True)
    asm = Wt901Assembler(mount, timestamps="device")
    for k in range(200):
        gyro = rng.uniform(-5, 5, 3)
        accel = rng.uniform(-40, 40, 3)
        R = geometry.rodrigues(rng.normal(size=3))
        s = ImuSample(t_ns=k * 5_000_000, gyro=gyro, accel=accel)
        got = [asm.push(p, host_t_ns=-1) for p in dec.feed(enc.encode(s, R))]
        (out,) = [g for g in got if g is not None]
        assert out.t_ns == s.t_ns  # device time: ms resolution, exact for 5 ms steps
        assert np.allclose(out.gyro, gyro, atol=GYRO_FULL_SCALE / 32768)
        assert np.allclose(out.accel, accel, atol=ACCEL_FULL_SCALE / 32768)
        assert asm.R_ref_cam is not None
        assert geometry.rotation_error_deg_matrices(asm.R_ref_cam, R) < 0.02
    assert dec.stats()["frames"] == 800 and dec.checksum_errors == 0
    assert asm.version == enc.version and asm.temperature_c == 25.0


def test_mount_device_axes_to_camera() -> None:
    R = parse_mount("z,-x,-y")
    # the board's x (forward) is the camera's z; the board's z (up) is the camera's −y
    assert np.allclose(R @ [1, 0, 0], [0, 0, 1]) and np.allclose(R @ [0, 0, 1], [0, -1, 0])
    # a level, still camera: the accelerometer's z (up) reads +1 g on the device
    enc = Wt901Encoder(R_cam_dev=R)
    cam_up = np.array([0.0, -9.8, 0.0])
    data = enc.encode(ImuSample(0, np.zeros(3), cam_up))
    assert data[:11] == EXAMPLE_ACCEL
    with pytest.raises(ConfigError, match="not a proper rotation"):
        parse_mount("x,y,-z")
    with pytest.raises(ConfigError, match="not a proper rotation"):
        parse_mount("x,x,z")
    with pytest.raises(ConfigError, match="three signed camera axes"):
        parse_mount("x,y")


def test_euler_zyx_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        r, p, y = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        R = wt901.matrix_from_euler_zyx(r, p, y)
        assert np.allclose(wt901.euler_zyx_from_matrix(R), (r, p, y), atol=1e-9)
        Rz = geometry.rodrigues([0, 0, y])
        Ry = geometry.rodrigues([0, p, 0])
        Rx = geometry.rodrigues([r, 0, 0])
        assert np.allclose(R, Rz @ Ry @ Rx)


def test_saturation_is_counted_like_the_device_clips() -> None:
    enc = Wt901Encoder(R_cam_dev=np.eye(3))
    data = enc.encode(ImuSample(0, np.array([math.radians(3000), 0, 0]), np.zeros(3)))
    assert enc.saturated == 1
    gyro = Wt901Decoder().feed(data)[1]
    assert gyro.raw[0] == 32767


def _stream(n: int = 50) -> tuple[bytes, list[bytes]]:
    enc = Wt901Encoder(with_time=True)
    pkts = []
    for k in range(n):
        s = ImuSample(k * 5_000_000, np.array([0.1 * k, -0.2, 0.3]), np.array([0.0, -9.8, 0.5]))
        d = enc.encode(s, np.eye(3))
        pkts += [d[i : i + 11] for i in range(0, len(d), 11)]
    return b"".join(pkts), pkts


def test_decoder_is_chunking_independent() -> None:
    data, pkts = _stream()
    whole = Wt901Decoder().feed(data)
    rng = np.random.default_rng(2)
    for _ in range(20):
        dec = Wt901Decoder()
        got = []
        i = 0
        while i < len(data):
            n = int(rng.integers(1, 30))
            got += dec.feed(data[i : i + n])
            i += n
        assert got == whole
    assert [p.payload for p in whole] == [b[2:10] for b in pkts]


def test_decoder_resynchronises_and_counts_problems() -> None:
    data, pkts = _stream(10)
    bad = bytearray(pkts[3])
    bad[10] ^= 0xFF  # corrupt checksum
    unknown = wt901.packet(0x3C, bytes(8))  # valid checksum, unknown type
    garbage = b"\x00\x55\x51\x12\x55"  # includes false headers
    stream = garbage + b"".join(pkts[:3]) + bytes(bad) + unknown + b"\xaa" + b"".join(pkts[4:])
    dec = Wt901Decoder()
    got = dec.feed(stream)
    assert [p.payload for p in got] == [b[2:10] for b in pkts[:3] + pkts[4:]]
    assert dec.checksum_errors >= 1 and dec.unknown == 1
    kinds = {p.kind for p in dec.problems}
    assert kinds == {"garbage", "checksum", "unknown"}
    assert dec.bad_bytes + 11 * dec.frames == dec.bad_bytes + dec.frame_bytes == len(stream)
    # strict mode: one clear error naming the byte offset
    offset = 33  # the fourth packet of a stream fed from its first packet
    with pytest.raises(InputError, match=rf"byte {offset}: checksum mismatch"):
        Wt901Decoder(strict=True).feed(stream[len(garbage) :][: 33 + 11])
    with pytest.raises(InputError, match=r"byte 0: 1 byte\(s\) outside any frame"):
        Wt901Decoder(strict=True).feed(stream)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.lists(st.integers(1, 40), max_size=20))
def test_decoder_never_raises_on_any_bytes(junk: bytes, cuts: list[int]) -> None:
    data, _ = _stream(3)
    stream = junk[: len(junk) // 2] + data + junk[len(junk) // 2 :]
    dec = Wt901Decoder()
    i = 0
    for c in [*cuts, len(stream)]:
        dec.feed(stream[i : i + c])
        i += c
    dec.feed(stream[i:])
    assert dec.bad_bytes + 11 * dec.frames + dec.pending == len(stream)
    assert dec.pending < 11


def _sim_samples(seconds: float, rate: float = 200.0):
    traj = make_trajectory("traditional", small_room(), seed=1, swing_rate_hz=0.5)
    imu = SimImu(traj, rate_hz=rate, noise=ImuNoise(), seed=1)
    return traj, list(imu.samples(0.0, seconds))


def test_sim_imu_over_a_real_pty_read_with_pyserial() -> None:
    traj, sent = _sim_samples(2.0)
    mount = parse_mount("z,-x,-y")
    with PtyPair() as pty:
        reader = wt901_reader(pty.port, baudrate=230400, R_cam_dev=mount, timestamps="device")
        reader.open()
        pty.release_slave()
        writer = Wt901StreamWriter(
            pty,
            sent,
            rate_hz=200.0,
            encoder=Wt901Encoder(R_cam_dev=mount, with_time=True),
            attitude=lambda t_ns: traj.pose(t_ns * 1e-9)[0],
            baudrate=230400,
            realtime=False,
        ).start()
        got = []
        deadline = time.monotonic() + 20.0
        while len(got) < len(sent) and time.monotonic() < deadline:
            s = reader.read(0.5)
            if s is not None:
                got.append(s)
        assert writer.join(5.0) and writer.error is None
        reader.close()
    assert len(got) == len(sent) == 400
    assert reader.codec.checksum_errors == 0 and reader.codec.bad_bytes == 0
    assert reader.codec.stats()["bytes_in"] == 400 * 44
    for a, b in zip(sent, got):
        assert b.t_ns == a.t_ns
        assert np.allclose(b.gyro, a.gyro, atol=GYRO_FULL_SCALE / 32768)
        assert np.allclose(b.accel, a.accel, atol=ACCEL_FULL_SCALE / 32768)


def test_realtime_stream_rate_and_host_timestamps() -> None:
    _, sent = _sim_samples(0.6)
    with PtyPair() as pty:
        reader = wt901_reader(pty.port, baudrate=115200, R_cam_dev=np.eye(3))
        reader.open()
        writer = Wt901StreamWriter(
            pty,
            sent,
            rate_hz=200.0,
            encoder=Wt901Encoder(np.eye(3)),
            baudrate=115200,
            realtime=True,
        ).start()
        t_start = time.monotonic()
        got = list(reader.iter_samples(timeout_s=0.5))
        writer.join(2.0)
        reader.close()
    elapsed = time.monotonic() - t_start - 0.5
    assert len(got) == 120
    assert 0.5 < elapsed < 3.0  # paced at 200 Hz, not dumped at once
    # host stamps follow the arrival (bursty on a loaded machine): ordered, and spanning
    # the stream's 0.595 s rather than the instant a dumped buffer would take
    stamps = np.array([s.t_ns for s in got]) * 1e-9
    assert np.all(np.diff(stamps) >= 0)
    assert 0.4 < stamps[-1] - stamps[0] < 2.5


def test_writer_refuses_a_rate_the_baud_rate_cannot_carry() -> None:
    with PtyPair() as pty, pytest.raises(ConfigError, match="needs 66000 baud; 9600 is too slow"):
        Wt901StreamWriter(
            pty,
            [],
            rate_hz=200.0,
            encoder=Wt901Encoder(with_time=False),
            attitude=lambda t: np.eye(3),
            baudrate=9600,
        )


def test_unplugged_device_gives_one_clear_error_and_nothing_hangs() -> None:
    _, sent = _sim_samples(5.0)
    pty = PtyPair()
    reader = wt901_reader(pty.port, baudrate=230400)
    reader.open()
    pty.release_slave()
    writer = Wt901StreamWriter(pty, sent, rate_hz=200.0, baudrate=230400, realtime=True).start()
    assert reader.read(1.0) is not None
    pty.unplug()  # the cable is pulled
    writer.stop()
    t0 = time.monotonic()
    with pytest.raises(MotionSourceError, match=rf"WT901 on {pty.port}: read failed"):
        while time.monotonic() - t0 < 5.0:
            reader.read(0.2)
    assert time.monotonic() - t0 < 3.0
    reader.close()
    reader.close()  # idempotent
    pty.close()


def test_missing_port_names_the_port() -> None:
    reader = wt901_reader("/dev/does-not-exist-wt901", baudrate=9600)
    with pytest.raises(MotionSourceError, match="WT901 on /dev/does-not-exist-wt901: cannot open"):
        reader.open()


def test_bounded_queue_drops_oldest_and_counts() -> None:
    _, sent = _sim_samples(0.5)
    with PtyPair() as pty:
        reader = wt901_reader(pty.port, baudrate=230400, queue_size=10, R_cam_dev=np.eye(3))
        reader.open()
        writer = Wt901StreamWriter(
            pty, sent, rate_hz=200.0, encoder=Wt901Encoder(np.eye(3)), realtime=False
        ).start()
        writer.join(5.0)
        deadline = time.monotonic() + 5.0
        while reader.samples_read < len(sent) and time.monotonic() < deadline:
            time.sleep(0.02)
        got = list(reader.iter_samples(timeout_s=0.2))
        reader.close()
    assert reader.samples_read == 100
    assert len(got) == 10 and reader.dropped == 90
    assert np.allclose(got[-1].gyro, sent[-1].gyro, atol=GYRO_FULL_SCALE / 32768)


def test_wt901_plugin_reads_a_pty_through_the_host() -> None:
    _, sent = _sim_samples(0.25)
    host = PluginHost(entry_points=False)
    host.register(wt901_plugin, name="wt901-under-test")
    ctx = PluginContext(host=host)
    with PtyPair() as pty:
        src = host.create(
            "motion_source",
            "wt901",
            ctx,
            {"port": pty.port, "baudrate": 115200, "mount": "z,-x,-y"},
        )
        src.open()
        Wt901StreamWriter(pty, sent, rate_hz=200.0, baudrate=115200, realtime=False).start()
        got = []
        while (s := src.read(0.5)) is not None:
            got.append(s)
        stats = src.stats()
        src.close()
    assert len(got) == 50 and stats["samples"] == 50 and stats["checksum_errors"] == 0
    assert stats["disconnects"] == 0 and stats["state"] == "streaming"
    assert np.allclose(got[0].accel, sent[0].accel, atol=ACCEL_FULL_SCALE / 32768)
    with pytest.raises(ConfigError, match="expected a string"):
        host.create("motion_source", "wt901", ctx, {"port": 3})
    with pytest.raises(ConfigError, match="'host', 'device'"):
        host.create("motion_source", "wt901", ctx, {"port": "/dev/x", "timestamps": "gps"})


def test_sim_imu_pty_command_streams_what_a_reader_decodes(tmp_path) -> None:
    import argparse
    import threading

    from plugins.sim import imu_plugin

    path = tmp_path / "walk.toml"
    path.write_text(
        "[[waypoint]]\nt = 0.0\nposition = [1.0, 0.0, 1.0]\nlook_at = [0.0, 0.0, 0.4]\n"
        "[[waypoint]]\nt = 1.0\nposition = [0.0, 1.0, 1.2]\nlook_at = [0.0, 0.0, 0.4]\n"
    )
    # the command line parses into the same call
    parser = argparse.ArgumentParser()
    imu_plugin.register_imu_command(parser.add_subparsers())
    args = parser.parse_args(["imu-pty", "--trajectory", "scripted", "--path", str(path)])
    assert args.func is imu_plugin._run_imu_pty and args.rate == 200.0

    src = imu_plugin.SimImuSource(
        None, scene="", trajectory="scripted", path=str(path), rate_hz=100.0
    )
    ports: list[str] = []
    ready = threading.Event()
    result: list[int] = []

    def announce(port: str) -> None:
        ports.append(port)
        ready.set()

    th = threading.Thread(
        target=lambda: result.append(
            imu_plugin.stream_to_pty(src, speed=4.0, on_port=announce, baudrate=115200)
        )
    )
    th.start()
    assert ready.wait(5.0)
    reader = wt901_reader(ports[0], baudrate=115200, timestamps="device")
    reader.open()
    got = []
    with pytest.raises(MotionSourceError, match="device unplugged"):  # the stream ends: pty closes
        while True:
            s = reader.read(1.0)
            assert s is not None, "stream stalled"
            got.append(s)
    reader.close()
    th.join(5.0)
    assert result == [100]
    # pyserial flushes the input when it opens, so the first cycles may be gone if the
    # writer was faster; every sample after that arrives, on the simulator's clock
    stamps = [s.t_ns for s in got]
    assert len(got) >= 80 and stamps[-1] == 990_000_000
    assert stamps == list(range(stamps[0], 1_000_000_000, 10_000_000))
