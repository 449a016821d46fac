"""WitMotion WT901 serial protocol: encoder, incremental decoder, packet → ImuSample.

Byte format (sources: WitMotion *WT901 Datasheet v20-0702*, section 5.1 "Output Data
Format", http://wiki.wit-motion.com/english, and the same table on
https://docs.wit-motion.com/guides/high-precision/hwt905-ttl/protocol). The sensor streams
11-byte packets::

    0x55  TYPE  D0L D0H  D1L D1H  D2L D2H  D3L D3H  SUM

``Dn = (DnH << 8) | DnL`` is a signed little-endian int16; ``SUM`` is the low byte of the sum
of the first ten bytes. Types used here:

====  ================  ==========================================  ====================
type  content           scaling                                     4th int16
====  ================  ==========================================  ====================
0x50  time (RTC)        bytes YY MM DD hh mm ss msL msH             (part of the time)
0x51  acceleration      raw / 32768 · 16 g (g = 9.8 m/s², datasheet)  temperature raw/100 °C
0x52  angular rate      raw / 32768 · 2000 °/s                      temperature raw/100 °C
0x53  angle             raw / 32768 · 180° (roll X, pitch Y, yaw Z)  firmware version
0x54  magnetic field    raw counts                                  temperature raw/100 °C
0x59  quaternion        raw / 32768 (q0 q1 q2 q3, scalar first)     —
====  ================  ==========================================  ====================

Other WitMotion types (0x55 port status … 0x5A GPS accuracy) are recognised and passed
through undecoded; any other type byte with a valid checksum counts as an *unknown type*.

Angles are Z-Y-X Euler angles: ``R_ref←dev = Rz(yaw) · Ry(pitch) · Rx(roll)`` with the
reference frame z up (yaw from the power-on or magnetic heading).

Axes. The WT901 measures in its own axes (printed on the board). ``R_cam_dev`` (3×3,
columns = device x, y, z axes in camera coordinates) maps them to the camera frame
(x right, y down, z forward): ``v_cam = R_cam_dev @ v_dev``. :func:`parse_mount` builds it
from a string such as the default ``"z,-x,-y"`` (device x along camera z, i.e. forward,
device y along camera −x, i.e. left, device z along camera −y, i.e. up: the board lying
flat on top of the camera, x pointing where the camera looks).
"""

from __future__ import annotations

import datetime as _dt
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from edge import ConfigError, ImuSample, InputError
from firmware_bridge.codec import DEFAULT_MOUNT, Reject, StreamCodec
from firmware_bridge.codec import parse_mount as _parse_mount
from firmware_bridge.reader import ImuReader
from firmware_bridge.transport import transport_for_url

HEADER = 0x55
PACKET_LEN = 11
TIME, ACCEL, GYRO, ANGLE, MAG, QUAT = 0x50, 0x51, 0x52, 0x53, 0x54, 0x59
KNOWN_TYPES: dict[int, str] = {
    0x50: "time",
    0x51: "acceleration",
    0x52: "angular-rate",
    0x53: "angle",
    0x54: "magnetic",
    0x55: "port-status",
    0x56: "pressure-altitude",
    0x57: "gps-position",
    0x58: "gps-speed",
    0x59: "quaternion",
    0x5A: "gps-accuracy",
}
G_WT901 = 9.8  # m/s² per g, as the datasheet defines the acceleration unit
ACCEL_FULL_SCALE = 16.0 * G_WT901  # m/s² at raw 32768
GYRO_FULL_SCALE = math.radians(2000.0)  # rad/s at raw 32768
ANGLE_FULL_SCALE = math.pi  # rad at raw 32768
DEVICE_EPOCH = _dt.datetime(2000, 1, 1)  # YY counts years from 2000


def checksum(first10: bytes | bytearray) -> int:
    """Low byte of the sum of the first ten bytes of a packet."""
    return sum(first10[:10]) & 0xFF


def packet(kind: int, payload: bytes) -> bytes:
    """One 11-byte packet of type ``kind`` with an 8-byte payload."""
    if len(payload) != 8:
        raise ValueError(f"WT901 payload must be 8 bytes, got {len(payload)}")
    head = bytes((HEADER, kind & 0xFF)) + payload
    return head + bytes((checksum(head),))


def _to_int16(values: np.ndarray, full_scale: float) -> tuple[list[int], bool]:
    """Scale to raw counts (``value / full_scale · 32768``), rounded and saturated to the
    int16 range as the sensor does; also says whether anything saturated."""
    out = []
    saturated = False
    k = 32768.0 / full_scale
    for v in values:
        r = round(float(v) * k)
        if r > 32767 or r < -32768:
            saturated = True
            r = 32767 if r > 0 else -32768
        out.append(r)
    return out, saturated


def parse_mount(spec: str) -> np.ndarray:
    """``R_cam_dev`` of a WT901 from a mount string (:func:`firmware_bridge.codec.parse_mount`)."""
    return _parse_mount(spec, "WT901")


def matrix_from_euler_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) · Ry(pitch) · Rx(roll)`` (radians)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_zyx_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` in radians of ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    R = np.asarray(R, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


# --- encoder ------------------------------------------------------------------------


def encode_accel(accel_dev_mps2: np.ndarray, temperature_c: float = 25.0) -> tuple[bytes, bool]:
    """0x51 packet of a specific force in device axes (m/s²); returns ``(bytes, saturated)``."""
    raw, sat = _to_int16(accel_dev_mps2, ACCEL_FULL_SCALE)
    return packet(ACCEL, struct.pack("<4h", *raw, _temp_raw(temperature_c))), sat


def encode_gyro(gyro_dev_rad_s: np.ndarray, temperature_c: float = 25.0) -> tuple[bytes, bool]:
    """0x52 packet of an angular rate in device axes (rad/s); returns ``(bytes, saturated)``."""
    raw, sat = _to_int16(gyro_dev_rad_s, GYRO_FULL_SCALE)
    return packet(GYRO, struct.pack("<4h", *raw, _temp_raw(temperature_c))), sat


def encode_angle(roll: float, pitch: float, yaw: float, version: int = 0x2F6A) -> bytes:
    """0x53 packet of Z-Y-X Euler angles (radians, each in [−π, π)) and a version word."""
    wrapped = [((a + math.pi) % (2 * math.pi)) - math.pi for a in (roll, pitch, yaw)]
    raw, _ = _to_int16(np.array(wrapped), ANGLE_FULL_SCALE)
    return packet(ANGLE, struct.pack("<3hH", *raw, version & 0xFFFF))


def encode_time(t_ns: int) -> bytes:
    """0x50 packet of a device time ``t_ns`` nanoseconds after 2000-01-01 00:00:00
    (millisecond resolution, truncated)."""
    if t_ns < 0:
        raise ValueError("WT901 time must be ≥ 0 ns after the device epoch")
    ms_total = int(t_ns // 1_000_000)
    when = DEVICE_EPOCH + _dt.timedelta(milliseconds=ms_total)
    if when.year > 2255:
        raise ValueError("WT901 time beyond year 2255 cannot be encoded")
    payload = bytes(
        (when.year - 2000, when.month, when.day, when.hour, when.minute, when.second)
    ) + struct.pack("<H", ms_total % 1000)
    return packet(TIME, payload)


def _temp_raw(temperature_c: float) -> int:
    return max(-32768, min(32767, round(temperature_c * 100.0)))


@dataclass
class Wt901Encoder:
    """Turns camera-frame IMU samples into the byte stream a WT901 would send.

    Per sample one output cycle: optional 0x50 time (``with_time``: the sample's ``t_ns``
    as device time), 0x51 acceleration, 0x52 angular rate, and a 0x53 angle packet when
    the attitude ``R_world_cam`` is given. Values beyond the sensor's range (±16 g,
    ±2000 °/s) saturate as on the device; ``saturated`` counts such packets.
    """

    R_cam_dev: np.ndarray = field(default_factory=lambda: parse_mount(DEFAULT_MOUNT))
    temperature_c: float = 25.0
    version: int = 0x2F6A
    with_time: bool = False
    saturated: int = 0

    def encode(self, sample: ImuSample, R_world_cam: np.ndarray | None = None) -> bytes:
        R_dev_cam = self.R_cam_dev.T
        out = []
        if self.with_time:
            out.append(encode_time(sample.t_ns))
        acc, s1 = encode_accel(R_dev_cam @ np.asarray(sample.accel, float), self.temperature_c)
        gyr, s2 = encode_gyro(R_dev_cam @ np.asarray(sample.gyro, float), self.temperature_c)
        self.saturated += int(s1) + int(s2)
        out += [acc, gyr]
        if R_world_cam is not None:
            roll, pitch, yaw = euler_zyx_from_matrix(np.asarray(R_world_cam) @ self.R_cam_dev)
            out.append(encode_angle(roll, pitch, yaw, self.version))
        return b"".join(out)


# --- decoder ------------------------------------------------------------------------


@dataclass(frozen=True)
class Wt901Packet:
    """One decoded packet: ``kind`` (type byte), ``payload`` (8 bytes), ``offset`` (stream
    byte offset of its 0x55 header)."""

    kind: int
    payload: bytes
    offset: int

    @property
    def name(self) -> str:
        return KNOWN_TYPES.get(self.kind, f"unknown-0x{self.kind:02x}")

    @property
    def raw(self) -> tuple[int, int, int, int]:
        """The four little-endian int16 of the payload."""
        return struct.unpack("<4h", self.payload)

    @property
    def vector(self) -> np.ndarray:
        """The first three values in SI units, device axes: m/s² (0x51), rad/s (0x52),
        rad (0x53: roll, pitch, yaw), raw counts (0x54); 0x59 gives the 4 quaternion
        components."""
        r = np.array(self.raw, dtype=np.float64)
        scale = {ACCEL: ACCEL_FULL_SCALE, GYRO: GYRO_FULL_SCALE, ANGLE: ANGLE_FULL_SCALE}
        if self.kind in scale:
            return r[:3] / 32768.0 * scale[self.kind]
        if self.kind == QUAT:
            return r / 32768.0
        return r[:3]

    @property
    def temperature_c(self) -> float | None:
        """Temperature (°C) of 0x51/0x52/0x54 packets, else None."""
        return self.raw[3] / 100.0 if self.kind in (ACCEL, GYRO, MAG) else None

    @property
    def version(self) -> int | None:
        """Firmware version word of an 0x53 packet, else None."""
        return struct.unpack("<H", self.payload[6:8])[0] if self.kind == ANGLE else None

    def device_time_ns(self) -> int:
        """0x50 packet: nanoseconds since 2000-01-01 00:00:00 (device clock)."""
        if self.kind != TIME:
            raise InputError(f"WT901 packet at byte {self.offset} is {self.name}, not time")
        yy, mo, dd, hh, mi, ss = self.payload[:6]
        ms = struct.unpack("<H", self.payload[6:8])[0]
        try:
            when = _dt.datetime(2000 + yy, mo, dd, hh, mi, ss)
        except ValueError as exc:
            raise InputError(
                f"WT901 time packet at byte {self.offset}: invalid date: {exc}"
            ) from exc
        secs = (when - DEVICE_EPOCH) // _dt.timedelta(seconds=1)
        return int(secs) * 1_000_000_000 + int(ms) * 1_000_000


class Wt901Decoder(StreamCodec):
    """Incremental WT901 decoder under the shared interface (:mod:`firmware_bridge.codec`):
    :meth:`feed` any chunks of bytes, get whole :class:`Wt901Packet` back.

    A candidate 0x55 whose checksum fails, or whose type byte is none of WitMotion's
    (0x50–0x5A), is rejected and the search goes on from the next byte, so a real packet
    hidden behind a false 0x55 is still found. Lenient by default (counts, never raises);
    with ``strict=True`` the first problem raises one :class:`edge.InputError` naming the
    byte offset and what is wrong.
    """

    name = "WT901"
    sync = bytes((HEADER,))

    def parse_at(self, buf: bytearray, i: int) -> tuple[int, Wt901Packet | None]:
        if len(buf) - i < PACKET_LEN:
            return 0, None
        total = checksum(buf[i : i + 10])
        if total != buf[i + 10]:
            raise Reject(
                "checksum",
                f"checksum mismatch (packet type 0x{buf[i + 1]:02x}: sum 0x{total:02x}, "
                f"byte says 0x{buf[i + 10]:02x})",
            )
        kind = buf[i + 1]
        if kind not in KNOWN_TYPES:
            raise Reject("unknown", f"unknown packet type 0x{kind:02x}")
        return PACKET_LEN, Wt901Packet(kind, bytes(buf[i + 2 : i + 10]), self._base + i)


class Wt901Assembler:
    """Packets → :class:`edge.types.ImuSample` in the camera frame.

    A sample is emitted when both an acceleration (0x51) and an angular-rate (0x52) packet
    have arrived since the last sample (the device sends them back to back each cycle).
    ``timestamps="host"`` stamps it with the receive time given to :meth:`push`;
    ``"device"`` with the last 0x50 time packet of the cycle (falls back to the host time
    when the device sends none). The latest attitude from 0x53 is kept in
    ``R_ref_cam`` (reference frame ← camera) and ``angles_rad``.
    """

    def __init__(
        self, R_cam_dev: np.ndarray | None = None, timestamps: str = "host", source: str = "wt901"
    ) -> None:
        if timestamps not in ("host", "device"):
            raise ConfigError(f"WT901 timestamps must be 'host' or 'device', got {timestamps!r}")
        self.R_cam_dev = parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        self.timestamps = timestamps
        self.source = source
        self._accel: np.ndarray | None = None
        self._gyro: np.ndarray | None = None
        self._dev_t: int | None = None
        self.angles_rad: tuple[float, float, float] | None = None
        self.R_ref_cam: np.ndarray | None = None
        self.temperature_c: float | None = None
        self.version: int | None = None

    def push(self, pkt: Wt901Packet, host_t_ns: int) -> ImuSample | None:
        if pkt.kind == ACCEL:
            self._accel = self.R_cam_dev @ pkt.vector
            self.temperature_c = pkt.temperature_c
        elif pkt.kind == GYRO:
            self._gyro = self.R_cam_dev @ pkt.vector
            self.temperature_c = pkt.temperature_c
        elif pkt.kind == ANGLE:
            r, p, y = (float(v) for v in pkt.vector)
            self.angles_rad = (r, p, y)
            self.version = pkt.version
            self.R_ref_cam = matrix_from_euler_zyx(r, p, y) @ self.R_cam_dev.T
            return None
        elif pkt.kind == TIME:
            try:
                self._dev_t = pkt.device_time_ns()
            except InputError:
                self._dev_t = None
            return None
        else:
            return None
        if self._accel is None or self._gyro is None:
            return None
        t = self._dev_t if (self.timestamps == "device" and self._dev_t is not None) else host_t_ns
        sample = ImuSample(t_ns=int(t), gyro=self._gyro, accel=self._accel, source=self.source)
        self._accel = self._gyro = None
        self._dev_t = None
        return sample


def wt901_reader(
    port: str,
    baudrate: int = 9600,
    R_cam_dev: np.ndarray | None = None,
    timestamps: str = "host",
    strict: bool = False,
    queue_size: int = 2048,
    reconnect_s: float = 0.0,
    source: str = "wt901",
) -> ImuReader:
    """A (not yet opened) reader of a WT901 on ``port`` (a serial path or pyserial URL)."""
    return ImuReader(
        transport_for_url(port, baudrate=baudrate, label="WT901"),
        Wt901Decoder(strict=strict),
        Wt901Assembler(R_cam_dev, timestamps=timestamps, source=source),
        queue_size=queue_size,
        reconnect_s=reconnect_s,
    )
