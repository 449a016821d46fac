"""SimpleBGC (BaseCam) gimbal controllers: the serial API's frames, real-time data, streams.

Sources: BaseCam *SimpleBGC 2.6 Serial API specification* (basecamelectronics.com/serialapi)
and BaseCam's own C library ``sbgc32-serial-api`` v2.2.1 (``core/lowLayer.c`` for the
framing and checksums, ``modules/realtime/realtime.h`` for the data layouts). Every
multi-byte value is little-endian.

Framing (both versions)::

    START  CMD_ID  SIZE  HEADER_CHECKSUM  PAYLOAD[SIZE]  PAYLOAD_CHECKSUM

* ``START`` is ``>`` (0x3E) for protocol V1, ``$`` (0x24) for V2;
* ``HEADER_CHECKSUM = (CMD_ID + SIZE) mod 256`` (a CMD_ID of 0 is invalid);
* V1: ``PAYLOAD_CHECKSUM`` is one byte, the sum of the payload bytes mod 256;
* V2: it is two bytes, CRC-16 with polynomial 0x8005 and initial value 0 over
  ``CMD_ID SIZE HEADER_CHECKSUM PAYLOAD``, taking each byte's bits LSB first into a
  register that shifts left (BaseCam's ``SerialAPI_CRC16_Calculate``), stored low byte
  first. (Two slips of the C library are not copied: its V1 sum skips the last payload
  byte, and its V2 check accepts a frame when *either* CRC byte matches.)

Real-time data (the gimbal's main IMU, the one on the camera plate):

* ``CMD_REALTIME_DATA_3`` (23, 63 bytes) and ``CMD_REALTIME_DATA_4`` (25, 124 bytes)
  start with ``ACC_DATA, GYRO_DATA`` (int16) for ROLL, PITCH, YAW; ``IMU_ANGLE[3]`` is at
  byte 32. No timestamp.
* ``CMD_REALTIME_DATA_CUSTOM`` (88): ``TIMESTAMP_MS`` (uint16, the controller's clock,
  wraps every 65.5 s), then the fields its flags select, in flag-bit order; with
  ``IMU_ANGLES`` (bit 0), ``GYRO_DATA`` (bit 4) and ``ACC_DATA`` (bit 8) that is
  ``IMU_ANGLES[3], GYRO_DATA[3], ACC_DATA[3]`` (int16).

Units: acceleration 1/512 g, angular rate 0.06103701895 °/s (2000/32767), angles
0.02197265625° (360/16384).

Streams: ``CMD_DATA_STREAM_INTERVAL`` (85) asks the controller to send a command at an
interval (firmware 2.60+): payload ``CMD_ID`` (uint8), ``INTERVAL_MS`` (uint16),
``CONFIG[8]`` (for CMD_REALTIME_DATA_CUSTOM the uint32 flags), ``SYNC_TO_DATA`` (uint8),
9 reserved bytes: 21 bytes. The controller answers ``CMD_CONFIRM`` (67).

Axes: the ROLL, PITCH, YAW entries are taken as device x, y, z; ``mount`` (default
``"z,-x,-y"``: roll axis along the lens, pitch to the left, yaw up) maps them to the
camera frame (:func:`firmware_bridge.codec.parse_mount`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from edge import ConfigError, ImuSample
from firmware_bridge.codec import DEFAULT_MOUNT, Reject, StreamCodec, TimeUnwrapper, parse_mount
from firmware_bridge.reader import ImuReader
from firmware_bridge.transport import transport_for_url

if TYPE_CHECKING:
    from firmware_bridge.transport import Transport

START_V1 = 0x3E  # '>'
START_V2 = 0x24  # '$'
CMD_REALTIME_DATA_3 = 23
CMD_REALTIME_DATA_4 = 25
CMD_CONFIRM = 67
CMD_DATA_STREAM_INTERVAL = 85
CMD_BOARD_INFO = 86
CMD_REALTIME_DATA_CUSTOM = 88
CMD_ERROR = 255
RT3_SIZE, RT4_SIZE = 63, 124
RTDCF_IMU_ANGLES, RTDCF_GYRO_DATA, RTDCF_ACC_DATA = 1 << 0, 1 << 4, 1 << 8
IMU_FLAGS = RTDCF_IMU_ANGLES | RTDCF_GYRO_DATA | RTDCF_ACC_DATA
G_MPS2 = 9.80665
ACC_UNIT = G_MPS2 / 512.0  # m/s² per count
GYRO_UNIT = math.radians(0.06103701895)  # rad/s per count
ANGLE_UNIT = math.radians(0.02197265625)  # rad per count
IMU_ANGLE_OFFSET = 32  # byte of IMU_ANGLE[3] in REALTIME_DATA_3/4


def _tables() -> tuple[list[int], list[int]]:
    """Feeding a byte LSB first into a left-shifting register is the plain MSB-first CRC
    of the bit-reversed byte: a byte-reversal table plus the usual 256-entry table."""
    rev = [int(f"{b:08b}"[::-1], 2) for b in range(256)]
    table = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return rev, table


_REV, _TABLE = _tables()


def crc16(data: bytes | bytearray) -> int:
    """The V2 payload checksum (see the module docstring)."""
    reg = 0
    for byte in data:
        reg = ((reg << 8) & 0xFFFF) ^ _TABLE[(reg >> 8) ^ _REV[byte]]
    return reg


def frame(cmd: int, payload: bytes = b"", version: int = 2) -> bytes:
    """One serial-API frame of command ``cmd``."""
    if not 1 <= cmd <= 255 or len(payload) > 255 or version not in (1, 2):
        raise ValueError(f"SimpleBGC frame: cmd {cmd}, {len(payload)} bytes, V{version}")
    head = bytes((cmd, len(payload), (cmd + len(payload)) & 0xFF))
    if version == 1:
        return bytes((START_V1,)) + head + payload + bytes((sum(payload) & 0xFF,))
    return bytes((START_V2,)) + head + payload + struct.pack("<H", crc16(head + payload))


def stream_interval_command(
    cmd: int = CMD_REALTIME_DATA_CUSTOM,
    interval_ms: int = 5,
    flags: int = IMU_FLAGS,
    sync_to_data: bool = False,
    version: int = 2,
) -> bytes:
    """``CMD_DATA_STREAM_INTERVAL``: start the stream of ``cmd`` every ``interval_ms``
    (with ``sync_to_data`` the interval is a divider of the IMU rate); ``flags`` are the
    custom data's fields (for ``CMD_REALTIME_DATA_CUSTOM``)."""
    config = struct.pack("<I", flags) + bytes(4) if cmd == CMD_REALTIME_DATA_CUSTOM else bytes(8)
    payload = struct.pack("<BH", cmd, interval_ms) + config + bytes((int(sync_to_data),)) + bytes(9)
    return frame(CMD_DATA_STREAM_INTERVAL, payload, version)


@dataclass(frozen=True)
class SbgcFrame:
    """One decoded frame: ``cmd``, ``payload``, protocol ``version`` (1 or 2) and the stream
    ``offset`` of its start byte."""

    cmd: int
    payload: bytes
    version: int
    offset: int


class SbgcDecoder(StreamCodec):
    """Streaming decoder of V1 and V2 frames (``version`` = 1 or 2 accepts only that one)."""

    name = "SimpleBGC"
    sync = bytes((START_V1, START_V2))

    def __init__(self, version: int | None = None, strict: bool = False) -> None:
        super().__init__(strict=strict)
        if version not in (None, 1, 2):
            raise ConfigError(f"SimpleBGC protocol version must be 1 or 2, got {version}")
        self.version = version

    def parse_at(self, buf: bytearray, i: int) -> tuple[int, SbgcFrame | None]:
        v = 1 if buf[i] == START_V1 else 2
        if self.version is not None and v != self.version:
            raise Reject("unknown", f"V{v} frame start while reading V{self.version}")
        if len(buf) - i < 4:
            return 0, None
        cmd, size, head = buf[i + 1], buf[i + 2], buf[i + 3]
        if cmd == 0 or (cmd + size) & 0xFF != head:
            raise Reject(
                "checksum",
                f"header checksum mismatch (cmd {cmd}, size {size}: 0x{(cmd + size) & 0xFF:02x}, "
                f"byte says 0x{head:02x})",
            )
        total = 4 + size + v
        if len(buf) - i < total:
            return 0, None
        payload = bytes(buf[i + 4 : i + 4 + size])
        if v == 1:
            want, got = sum(payload) & 0xFF, buf[i + 4 + size]
        else:
            want = crc16(buf[i + 1 : i + 4 + size])
            got = buf[i + 4 + size] | (buf[i + 5 + size] << 8)
        if want != got:
            raise Reject(
                "checksum",
                f"payload checksum mismatch (cmd {cmd}: 0x{want:x}, frame says 0x{got:x})",
            )
        return total, SbgcFrame(cmd, payload, v, self._base + i)


@dataclass(frozen=True)
class RealtimeImu:
    """The IMU part of a real-time data frame, raw counts: ``acc``, ``gyro``, ``angles``
    (ROLL, PITCH, YAW each) and ``timestamp_ms`` (custom data only)."""

    acc: tuple[int, int, int]
    gyro: tuple[int, int, int]
    angles: tuple[int, int, int]
    timestamp_ms: int | None = None


def parse_realtime(f: SbgcFrame, custom_flags: int = IMU_FLAGS) -> RealtimeImu | None:
    """The IMU data of a ``REALTIME_DATA_3/4`` or ``REALTIME_DATA_CUSTOM`` frame (None for
    any other command or a payload too short for its layout)."""
    p = f.payload
    if f.cmd in (CMD_REALTIME_DATA_3, CMD_REALTIME_DATA_4):
        if len(p) < RT3_SIZE:
            return None
        v = struct.unpack_from("<6h", p, 0)
        ang = struct.unpack_from("<3h", p, IMU_ANGLE_OFFSET)
        return RealtimeImu((v[0], v[2], v[4]), (v[1], v[3], v[5]), ang)
    if f.cmd == CMD_REALTIME_DATA_CUSTOM:
        if custom_flags & ~((1 << 28) - 1) or not custom_flags & RTDCF_GYRO_DATA:
            return None
        return _parse_custom(p, custom_flags)
    return None


# sizes of the custom data's fields in flag-bit order, up to ACC_DATA (bit 8): IMU_ANGLES,
# TARGET_ANGLES, TARGET_SPEED, STATOR_ROTOR_ANGLE, GYRO_DATA (6 bytes each), RC_DATA (12),
# Z_VECTOR + H_VECTOR (24, floats), RC_CHANNELS (36), ACC_DATA (6)
_CUSTOM_SIZES = (6, 6, 6, 6, 6, 12, 24, 36, 6)


def _parse_custom(p: bytes, flags: int) -> RealtimeImu | None:
    if flags >> 9:
        return None  # fields after ACC_DATA are not needed here and not laid out
    off = 2
    fields: dict[int, tuple[int, int, int]] = {}
    for bit, size in enumerate(_CUSTOM_SIZES):
        if flags & (1 << bit):
            if len(p) < off + size:
                return None
            if bit in (0, 4, 8):
                fields[bit] = struct.unpack_from("<3h", p, off)
            off += size
    if len(p) != off:
        return None
    (ts,) = struct.unpack_from("<H", p, 0)
    zero = (0, 0, 0)
    return RealtimeImu(fields.get(8, zero), fields[4], fields.get(0, zero), ts)


def encode_realtime_custom(
    timestamp_ms: int,
    angles: tuple[int, int, int],
    gyro: tuple[int, int, int],
    acc: tuple[int, int, int],
) -> bytes:
    """The payload of ``REALTIME_DATA_CUSTOM`` with flags IMU_ANGLES | GYRO_DATA | ACC_DATA."""
    return struct.pack("<H9h", timestamp_ms & 0xFFFF, *angles, *gyro, *acc)


def encode_realtime_4(
    angles: tuple[int, int, int], gyro: tuple[int, int, int], acc: tuple[int, int, int]
) -> bytes:
    """A ``REALTIME_DATA_4`` payload (124 bytes) with the IMU fields set, the rest zero."""
    p = bytearray(RT4_SIZE)
    struct.pack_into("<6h", p, 0, acc[0], gyro[0], acc[1], gyro[1], acc[2], gyro[2])
    struct.pack_into("<3h", p, IMU_ANGLE_OFFSET, *angles)
    return bytes(p)


def to_counts(values: np.ndarray, unit: float) -> tuple[int, int, int]:
    """SI values → int16 counts of ``unit``, saturated as the controller does."""
    out = [max(-32768, min(32767, round(float(v) / unit))) for v in values]
    return out[0], out[1], out[2]


class SbgcAssembler:
    """Real-time frames → :class:`edge.ImuSample` (camera frame).

    ``timestamps = "device"`` stamps a custom-data sample with the controller's unwrapped
    ``TIMESTAMP_MS`` (ms resolution, on the controller's clock; falls back to the host
    time for REALTIME_DATA_3/4, which carry none); ``"host"`` with the receive time.
    ``angles_rad`` keeps the last IMU angles (roll, pitch, yaw).
    """

    def __init__(
        self,
        R_cam_dev: np.ndarray | None = None,
        timestamps: str = "host",
        custom_flags: int = IMU_FLAGS,
        source: str = "simplebgc",
    ) -> None:
        if timestamps not in ("host", "device"):
            raise ConfigError(
                f"SimpleBGC timestamps must be 'host' or 'device', got {timestamps!r}"
            )
        self.R_cam_dev = parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        self.timestamps = timestamps
        self.custom_flags = custom_flags
        self.source = source
        self._unwrap = TimeUnwrapper(16)
        self.angles_rad: tuple[float, float, float] | None = None
        self.confirmed: list[int] = []  # commands the controller confirmed
        self.errors: list[bytes] = []  # CMD_ERROR payloads

    def push(self, f: SbgcFrame, host_t_ns: int) -> ImuSample | None:
        if f.cmd == CMD_CONFIRM:
            self.confirmed.append(f.payload[0] if f.payload else -1)
            return None
        if f.cmd == CMD_ERROR:
            self.errors.append(f.payload)
            return None
        rt = parse_realtime(f, self.custom_flags)
        if rt is None:
            return None
        a = np.array(rt.angles, float) * ANGLE_UNIT
        self.angles_rad = (float(a[0]), float(a[1]), float(a[2]))
        gyro = self.R_cam_dev @ (np.array(rt.gyro, float) * GYRO_UNIT)
        acc = self.R_cam_dev @ (np.array(rt.acc, float) * ACC_UNIT)
        t = host_t_ns
        if self.timestamps == "device" and rt.timestamp_ms is not None:
            t = self._unwrap(rt.timestamp_ms) * 1_000_000
        return ImuSample(t_ns=int(t), gyro=gyro, accel=acc, source=self.source)


def simplebgc_reader(
    port: str,
    baudrate: int = 115200,
    R_cam_dev: np.ndarray | None = None,
    version: int = 2,
    interval_ms: int = 5,
    stream: str = "custom",
    timestamps: str = "device",
    queue_size: int = 2048,
    reconnect_s: float = 0.0,
) -> ImuReader:
    """A (not yet opened) reader of a SimpleBGC controller on ``port``: on every open it
    sends ``CMD_DATA_STREAM_INTERVAL`` for ``stream`` (``"custom"``: REALTIME_DATA_CUSTOM
    with IMU angles, gyro and accelerometer and the controller's ms timestamp; ``"rt4"``:
    REALTIME_DATA_4) every ``interval_ms``."""
    if stream not in ("custom", "rt4"):
        raise ConfigError(f"SimpleBGC stream must be 'custom' or 'rt4', got {stream!r}")
    if not 1 <= interval_ms <= 65535:
        raise ConfigError(f"SimpleBGC interval_ms must be 1 … 65535, got {interval_ms}")
    cmd = CMD_REALTIME_DATA_CUSTOM if stream == "custom" else CMD_REALTIME_DATA_4
    start = stream_interval_command(cmd, interval_ms, version=version)

    def start_stream(transport: Transport) -> None:
        transport.write(start)

    return ImuReader(
        transport_for_url(port, baudrate=baudrate, label="SimpleBGC"),
        SbgcDecoder(version=version),
        SbgcAssembler(R_cam_dev, timestamps=timestamps),
        queue_size=queue_size,
        reconnect_s=reconnect_s,
        on_open=start_stream,
    )
