"""The project's own compact IMU link ("wpimu"), host side: frames, decoder, samples.

The firmware that sends it is in ``firmware_bridge/firmware/`` (MicroPython for a
Raspberry Pi Pico with an MPU-6050; its header comment is the protocol's reference).
Frame, version 1, little-endian::

    A5 5A  VER  TYPE  LEN  SEQ  PAYLOAD[LEN]  CRC16

* ``CRC16`` is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; check value 0x29B1 for
  ``b"123456789"``) over ``VER`` … the last payload byte, low byte first. The host
  computes it with :func:`binascii.crc_hqx`, the firmware with its own table.
* ``TYPE 0x01`` sample, 19 bytes: ``t_us`` (uint32, device microseconds, wraps at 2³²),
  gyro x, y, z and accel x, y, z (int16, raw MPU-6050 counts in the chip's axes),
  temperature (int16, raw), ranges (uint8: high nibble FS_SEL, low nibble AFS_SEL).
* ``TYPE 0x02`` hello: firmware version (uint16), WHO_AM_I (uint8), rate (uint16 Hz),
  board name (ASCII).
* ``SEQ`` counts frames modulo 256; gaps are counted as lost frames.

A frame of another ``VER`` is rejected (counted as ``unknown``), so a newer firmware is
noticed rather than misread. Scaling (MPU-6050 datasheet PS-MPU-6000A-00 rev 3.4,
section 6): gyro 131 / 65.5 / 32.8 / 16.4 LSB per °/s for FS_SEL 0–3, accelerometer
16384 / 8192 / 4096 / 2048 LSB per g for AFS_SEL 0–3, temperature ``raw / 340 + 36.53`` °C.
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass

import numpy as np

from edge import ConfigError, ImuSample
from firmware_bridge.codec import DEFAULT_MOUNT, Reject, StreamCodec, TimeUnwrapper, parse_mount
from firmware_bridge.reader import ImuReader
from firmware_bridge.transport import transport_for_url

SYNC = b"\xa5\x5a"
VERSION = 1
T_SAMPLE, T_HELLO = 0x01, 0x02
MAX_PAYLOAD = 64
SAMPLE_SIZE = 19
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
G_MPS2 = 9.80665
FRAME_OVERHEAD = 8  # sync 2, header 4, CRC 2


def crc16(data: bytes | bytearray) -> int:
    """CRC-16/CCITT-FALSE (the frame check)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def frame(kind: int, seq: int, payload: bytes, version: int = VERSION) -> bytes:
    """One frame (the host's own encoder, used for tests and the emulator's cross-check)."""
    body = bytes((version, kind, len(payload), seq & 0xFF)) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


@dataclass(frozen=True)
class WpFrame:
    """A decoded frame: ``kind`` (TYPE), ``seq``, ``payload``, stream ``offset``."""

    kind: int
    seq: int
    payload: bytes
    offset: int


@dataclass(frozen=True)
class WpSample:
    """A sample frame's fields (raw counts, chip axes)."""

    t_us: int
    gyro: tuple[int, int, int]
    accel: tuple[int, int, int]
    temp_raw: int
    fs_sel: int
    afs_sel: int

    @property
    def gyro_rad_s(self) -> np.ndarray:
        return np.radians(np.array(self.gyro, float) / GYRO_LSB_PER_DPS[self.fs_sel])

    @property
    def accel_mps2(self) -> np.ndarray:
        return np.array(self.accel, float) / ACCEL_LSB_PER_G[self.afs_sel] * G_MPS2

    @property
    def temperature_c(self) -> float:
        return self.temp_raw / 340.0 + 36.53


def parse_sample(payload: bytes) -> WpSample | None:
    if len(payload) != SAMPLE_SIZE:
        return None
    t, gx, gy, gz, ax, ay, az, temp, ranges = struct.unpack("<I7hB", payload)
    fs, afs = ranges >> 4, ranges & 0x0F
    if fs > 3 or afs > 3:
        return None
    return WpSample(t, (gx, gy, gz), (ax, ay, az), temp, fs, afs)


def encode_sample(s: WpSample) -> bytes:
    return struct.pack(
        "<I7hB", s.t_us & 0xFFFFFFFF, *s.gyro, *s.accel, s.temp_raw, (s.fs_sel << 4) | s.afs_sel
    )


class WpImuDecoder(StreamCodec):
    """Streaming decoder of wpimu frames (version 1)."""

    name = "wpimu"
    sync = SYNC[:1]

    def parse_at(self, buf: bytearray, i: int) -> tuple[int, WpFrame | None]:
        n = len(buf) - i
        if n < 2:
            return 0, None
        if buf[i + 1] != SYNC[1]:
            raise Reject("sync", "0xA5 not followed by 0x5A")
        if n < 6:
            return 0, None
        ver, kind, size, seq = buf[i + 2], buf[i + 3], buf[i + 4], buf[i + 5]
        if size > MAX_PAYLOAD:
            raise Reject("length", f"payload length {size} > {MAX_PAYLOAD}")
        total = FRAME_OVERHEAD + size
        if n < total:
            return 0, None
        want = crc16(buf[i + 2 : i + 6 + size])
        got = buf[i + 6 + size] | (buf[i + 7 + size] << 8)
        if want != got:
            raise Reject("checksum", f"CRC mismatch (0x{want:04x}, frame says 0x{got:04x})")
        if ver != VERSION:
            raise Reject("unknown", f"protocol version {ver} (this host reads {VERSION})")
        return total, WpFrame(kind, seq, bytes(buf[i + 6 : i + 6 + size]), self._base + i)


class WpImuAssembler:
    """Frames → :class:`edge.ImuSample` (camera frame, via ``R_cam_dev``).

    ``timestamps = "device"`` stamps each sample with the firmware's unwrapped µs clock
    (ns = µs · 1000; the IMU–camera offset is the motion monitor's business), ``"host"``
    with the receive time. ``lost`` counts frames missing by their sequence numbers;
    ``hello`` keeps the last hello frame's fields.
    """

    def __init__(
        self, R_cam_dev: np.ndarray | None = None, timestamps: str = "device", source: str = "wpimu"
    ) -> None:
        if timestamps not in ("host", "device"):
            raise ConfigError(f"wpimu timestamps must be 'host' or 'device', got {timestamps!r}")
        self.R_cam_dev = parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        self.timestamps = timestamps
        self.source = source
        self._unwrap = TimeUnwrapper(32)
        self._seq: int | None = None
        self.lost = 0
        self.hello: dict[str, object] | None = None
        self.temperature_c: float | None = None

    def push(self, f: WpFrame, host_t_ns: int) -> ImuSample | None:
        if self._seq is not None:
            self.lost += (f.seq - self._seq - 1) % 256
        self._seq = f.seq
        if f.kind == T_HELLO and len(f.payload) >= 5:
            fw, who, rate = struct.unpack_from("<HBH", f.payload)
            board = f.payload[5:].decode("ascii", "replace")
            self.hello = {
                "firmware": f"{fw >> 8}.{fw & 0xFF}",
                "who_am_i": who,
                "rate_hz": rate,
                "board": board,
            }
            return None
        if f.kind != T_SAMPLE:
            return None
        s = parse_sample(f.payload)
        if s is None:
            return None
        self.temperature_c = s.temperature_c
        t = self._unwrap(s.t_us) * 1000 if self.timestamps == "device" else host_t_ns
        return ImuSample(
            t_ns=int(t),
            gyro=self.R_cam_dev @ s.gyro_rad_s,
            accel=self.R_cam_dev @ s.accel_mps2,
            source=self.source,
        )


def counts(value_si: np.ndarray, lsb_per_unit: float, unit_si: float) -> tuple[int, int, int]:
    """SI values → int16 chip counts (saturated as the chip does)."""
    out = [max(-32768, min(32767, round(float(v) / unit_si * lsb_per_unit))) for v in value_si]
    return out[0], out[1], out[2]


GYRO_UNIT_SI = math.radians(1.0)  # rad/s per °/s


def wpimu_reader(
    port: str,
    baudrate: int = 460800,
    R_cam_dev: np.ndarray | None = None,
    timestamps: str = "device",
    queue_size: int = 2048,
    reconnect_s: float = 0.0,
) -> ImuReader:
    """A (not yet opened) reader of the wpimu firmware on ``port``."""
    return ImuReader(
        transport_for_url(port, baudrate=baudrate, label="wpimu"),
        WpImuDecoder(),
        WpImuAssembler(R_cam_dev, timestamps=timestamps),
        queue_size=queue_size,
        reconnect_s=reconnect_s,
    )
