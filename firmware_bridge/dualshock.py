"""Sony DualShock 4 and DualSense controllers over HID: gyro and accelerometer from the input
report, scaled with the controller's calibration feature report.

Sources: the Linux kernel's ``drivers/hid/hid-playstation.c`` (report structs, calibration
formulas) and ``hid-sony.c``, and the DS4 pages of the eleccelerator and psdevwiki wikis.
Every value is little-endian. Byte offsets below count the report id as byte 0.

=====================  =====  ====  ======  =======  =================  ==================
report                 id     size  gyro    accel    timestamp          CRC-32
=====================  =====  ====  ======  =======  =================  ==================
DS4 USB input          0x01   64    13      19       10, u16, 16/3 µs   —
DS4 Bluetooth input    0x11   78    15      21       12, u16, 16/3 µs   74, seed 0xA1
DualSense USB input    0x01   64    16      22       28, u32, 1/3 µs    —
DualSense BT input     0x31   78    17      23       29, u32, 1/3 µs    74, seed 0xA1
=====================  =====  ====  ======  =======  =================  ==================

gyro = pitch, yaw, roll rates (about the controller's x, y, z) and accel = x, y, z, int16
each. The axes: x to the right, y up out of the face, z towards the player (a controller
lying flat reads about +1 g on y).

Calibration (feature report 0x02, 37 bytes, over USB for the DS4; 0x05, 41 bytes with a
CRC-32 seeded 0xA3 over Bluetooth and for the DualSense): int16 ``gyro_{pitch,yaw,roll}
_bias`` at 1, 3, 5; the six gyro plus/minus references at 7 … 17 — ordered pitch+, pitch−,
yaw+, yaw−, roll+, roll− (DS4 USB and DualSense) or pitch+, yaw+, roll+, pitch−, yaw−,
roll− (DS4 Bluetooth); ``gyro_speed_plus/minus`` at 19, 21; ``acc_{x,y,z}_plus/minus`` at
23 … 33. As the kernel computes it (since 5.12)::

    gyro °/s = raw · (speed_plus + speed_minus) / (|plus − bias| + |minus − bias|)
    accel g  = (raw − (plus − (plus − minus)/2)) · 2 / (plus − minus)

(the firmware applies the gyro bias itself). Without a calibration report (some clones do
not answer it) the nominal scales are used: 16.4 counts per °/s (±2000 °/s) and 8192
counts per g.
"""

from __future__ import annotations

import binascii
import logging
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from edge import ConfigError, ImuSample, MotionSourceError
from firmware_bridge.codec import Reject, ReportCodec, TimeUnwrapper, parse_mount
from firmware_bridge.reader import ImuReader
from firmware_bridge.transport import transport_for_url
from firmware_bridge.transport.hid_device import enumerate_devices, parse_hid_url

log = logging.getLogger("watchpose.firmware_bridge")

SONY = 0x054C
DS4_PIDS = {0x05C4: "DualShock 4", 0x09CC: "DualShock 4 (v2)", 0x0BA0: "DualShock 4 dongle"}
DUALSENSE_PIDS = {0x0CE6: "DualSense", 0x0DF2: "DualSense Edge"}
DEFAULT_MOUNT = "x,-y,-z"  # face up on the rig, light bar forward: x right, y up, z back
G_MPS2 = 9.80665
NOMINAL_GYRO_PER_DPS = 16.4
NOMINAL_ACC_PER_G = 8192.0


@dataclass(frozen=True)
class Layout:
    """Where one kind of input report keeps its motion data."""

    model: str
    report_id: int
    size: int
    gyro: int
    accel: int
    timestamp: int
    timestamp_bits: int
    us_per_tick: float
    crc: bool


LAYOUTS = {
    ("ds4", 0x01): Layout("ds4", 0x01, 64, 13, 19, 10, 16, 16.0 / 3.0, False),
    ("ds4", 0x11): Layout("ds4", 0x11, 78, 15, 21, 12, 16, 16.0 / 3.0, True),
    ("dualsense", 0x01): Layout("dualsense", 0x01, 64, 16, 22, 28, 32, 1.0 / 3.0, False),
    ("dualsense", 0x31): Layout("dualsense", 0x31, 78, 17, 23, 29, 32, 1.0 / 3.0, True),
}


def bt_crc32(seed: int, data: bytes) -> int:
    """The Bluetooth reports' CRC-32: zlib's CRC-32 over the seed byte (0xA1 input,
    0xA2 output, 0xA3 feature) followed by the report."""
    return binascii.crc32(bytes((seed,)) + data) & 0xFFFFFFFF


@dataclass(frozen=True)
class HidMotion:
    """The motion part of one input report: raw counts and the raw timestamp."""

    gyro: tuple[int, int, int]
    accel: tuple[int, int, int]
    timestamp: int
    layout: Layout


class ControllerDecoder(ReportCodec):
    """Input reports of one controller model (``"ds4"`` or ``"dualsense"``) → :class:`HidMotion`.

    A report with another id or length, or a Bluetooth report whose CRC-32 fails, is
    rejected and counted; nothing raises."""

    name = "controller"

    def __init__(self, model: str = "ds4") -> None:
        super().__init__()
        if model not in ("ds4", "dualsense"):
            raise ConfigError(f"controller model must be 'ds4' or 'dualsense', got {model!r}")
        self.model = model
        self.name = "DualShock 4" if model == "ds4" else "DualSense"

    def parse(self, report: bytes) -> HidMotion:
        layout = LAYOUTS.get((self.model, report[0]))
        if layout is None:
            raise Reject("unknown", f"report id 0x{report[0]:02x} carries no motion data")
        if len(report) != layout.size:
            raise Reject(
                "length", f"report 0x{report[0]:02x} of {len(report)} bytes, expected {layout.size}"
            )
        if layout.crc:
            want = bt_crc32(0xA1, report[:74])
            (got,) = struct.unpack_from("<I", report, 74)
            if want != got:
                raise Reject("checksum", f"CRC-32 mismatch (0x{want:08x}, report says 0x{got:08x})")
        gyro = struct.unpack_from("<3h", report, layout.gyro)
        accel = struct.unpack_from("<3h", report, layout.accel)
        fmt = "<H" if layout.timestamp_bits == 16 else "<I"
        (ts,) = struct.unpack_from(fmt, report, layout.timestamp)
        return HidMotion(gyro, accel, ts, layout)


@dataclass(frozen=True)
class Calibration:
    """Per-axis scale (rad/s or m/s² per count) and bias (counts, accelerometer only)."""

    gyro_scale: np.ndarray
    accel_scale: np.ndarray
    accel_bias: np.ndarray
    source: str = "nominal"

    @classmethod
    def nominal(cls) -> Calibration:
        return cls(
            np.full(3, math.radians(1.0 / NOMINAL_GYRO_PER_DPS)),
            np.full(3, G_MPS2 / NOMINAL_ACC_PER_G),
            np.zeros(3),
        )

    @classmethod
    def from_report(cls, report: bytes, model: str = "ds4", bluetooth: bool = False) -> Calibration:
        """Parse the calibration feature report (see the module docstring); one
        :class:`ConfigError` naming what is wrong with a malformed one."""
        r = bytes(report)
        want_id, want_len = (0x05, 41) if (bluetooth or model == "dualsense") else (0x02, 37)
        need = want_len if bluetooth else 35  # the CRC-32 is only sent over Bluetooth
        if len(r) < need or r[0] != want_id:
            raise ConfigError(
                f"{model} calibration report: expected id 0x{want_id:02x} of {want_len} bytes, "
                f"got id 0x{r[0] if r else 0:02x} of {len(r)} bytes"
            )
        if bluetooth:
            (got,) = struct.unpack_from("<I", r, 37)
            if bt_crc32(0xA3, r[:37]) != got:
                raise ConfigError(f"{model} calibration report: CRC-32 mismatch")
        v = struct.unpack_from("<17h", r, 1)
        bias = np.array(v[0:3], float)
        if model == "ds4" and bluetooth:
            plus, minus = np.array(v[3:6], float), np.array(v[6:9], float)
        else:
            plus, minus = np.array(v[3:9:2], float), np.array(v[4:9:2], float)
        speed_2x = float(v[9] + v[10])
        acc_plus, acc_minus = np.array(v[11:17:2], float), np.array(v[12:17:2], float)
        denom = np.abs(plus - bias) + np.abs(minus - bias)
        rng = acc_plus - acc_minus
        if np.any(denom == 0) or np.any(rng == 0) or speed_2x == 0:
            raise ConfigError(f"{model} calibration report: degenerate values {v}")
        return cls(
            gyro_scale=np.radians(speed_2x / denom),
            accel_scale=2.0 * G_MPS2 / rng,
            accel_bias=acc_plus - rng / 2.0,
            source=f"report 0x{want_id:02x}",
        )

    def apply(self, m: HidMotion) -> tuple[np.ndarray, np.ndarray]:
        """``(gyro rad/s, accel m/s²)`` in the controller's axes."""
        g = np.array(m.gyro, float) * self.gyro_scale
        a = (np.array(m.accel, float) - self.accel_bias) * self.accel_scale
        return g, a


class ControllerAssembler:
    """:class:`HidMotion` → :class:`edge.ImuSample` (camera frame, via ``R_cam_dev``).

    ``timestamps = "device"`` uses the report's sensor clock, unwrapped (16 bits every
    349.5 ms on the DS4: keep reading!), ``"host"`` the receive time."""

    def __init__(
        self,
        calibration: Calibration | None = None,
        R_cam_dev: np.ndarray | None = None,
        timestamps: str = "device",
        source: str = "dualshock",
    ) -> None:
        if timestamps not in ("host", "device"):
            raise ConfigError(
                f"controller timestamps must be 'host' or 'device', got {timestamps!r}"
            )
        self.calibration = calibration or Calibration.nominal()
        self.R_cam_dev = parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        self.timestamps = timestamps
        self.source = source
        self._unwrap: TimeUnwrapper | None = None

    def push(self, m: HidMotion, host_t_ns: int) -> ImuSample:
        g, a = self.calibration.apply(m)
        t = host_t_ns
        if self.timestamps == "device":
            if self._unwrap is None:
                self._unwrap = TimeUnwrapper(m.layout.timestamp_bits)
            t = round(self._unwrap(m.timestamp) * m.layout.us_per_tick * 1000.0)
        return ImuSample(
            t_ns=int(t), gyro=self.R_cam_dev @ g, accel=self.R_cam_dev @ a, source=self.source
        )


def encode_report(
    layout: Layout,
    timestamp: int,
    gyro: tuple[int, int, int],
    accel: tuple[int, int, int],
    counter: int = 0,
) -> bytes:
    """An input report as the controller sends it (sticks centred, no button, no touch):
    for recordings made from the simulator."""
    r = bytearray(layout.size)
    r[0] = layout.report_id
    base = {0x01: 1, 0x11: 3, 0x31: 2}[layout.report_id]
    r[base : base + 4] = b"\x80\x80\x80\x80"
    if layout.model == "ds4":
        r[base + 4] = 0x08  # hat neutral
        r[base + 6] = (counter << 2) & 0xFC
    else:
        r[base + 6] = counter & 0xFF
        r[base + 7] = 0x08
    r[layout.gyro : layout.gyro + 6] = struct.pack("<3h", *gyro)
    r[layout.accel : layout.accel + 6] = struct.pack("<3h", *accel)
    fmt = "<H" if layout.timestamp_bits == 16 else "<I"
    struct.pack_into(fmt, r, layout.timestamp, timestamp & ((1 << layout.timestamp_bits) - 1))
    if layout.crc:
        struct.pack_into("<I", r, 74, bt_crc32(0xA1, bytes(r[:74])))
    return bytes(r)


def counts_for(
    cal: Calibration, gyro_dev: np.ndarray, accel_dev: np.ndarray
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Raw counts that ``cal`` turns back into ``gyro_dev`` (rad/s) and ``accel_dev``
    (m/s²), saturated to int16."""

    def clip(v: np.ndarray) -> tuple[int, ...]:
        return tuple(int(max(-32768, min(32767, round(float(x))))) for x in v)

    return clip(np.asarray(gyro_dev) / cal.gyro_scale), clip(
        np.asarray(accel_dev) / cal.accel_scale + cal.accel_bias
    )


def model_of(product_id: int) -> str | None:
    """``"ds4"``, ``"dualsense"`` or None for a Sony product id."""
    if product_id in DS4_PIDS:
        return "ds4"
    if product_id in DUALSENSE_PIDS:
        return "dualsense"
    return None


def controller_reader(
    device: str = "auto",
    model: str = "auto",
    R_cam_dev: np.ndarray | None = None,
    timestamps: str = "device",
    queue_size: int = 2048,
    reconnect_s: float = 0.0,
    device_factory: Any = None,
) -> ImuReader:
    """A (not yet opened) reader of a DualShock 4 / DualSense: ``device`` is a ``hid://``
    URL or ``"auto"`` (the first Sony controller hidapi lists); ``model`` ``"ds4"``,
    ``"dualsense"`` or ``"auto"`` (from the product id). On every open it fetches the
    calibration feature report (USB, then Bluetooth layout); a controller that refuses it
    is read with the nominal scales (logged)."""
    if device == "auto":
        found = [d for d in enumerate_devices(SONY, 0) if model_of(int(d.get("product_id", 0)))]
        if not found and device_factory is None:
            raise MotionSourceError(
                "no DualShock 4 / DualSense found by hidapi (plugged in? udev rule for /dev/hidraw*?)"
            )
        found_pid = int(found[0]["product_id"]) if found else 0x09CC
        device = f"hid://{SONY:04x}:{found_pid:04x}"
    _, pid, _, _ = parse_hid_url(device)
    if model == "auto":
        model = (model_of(pid) if pid is not None else None) or "ds4"
    name = "DualShock 4" if model == "ds4" else "DualSense"
    transport = transport_for_url(device, report_size=78, label=name, device_factory=device_factory)
    assembler = ControllerAssembler(None, R_cam_dev, timestamps=timestamps)

    def fetch_calibration(t: Any) -> None:
        tries = (
            [(0x05, 41, True)] if model == "dualsense" else [(0x02, 37, False), (0x05, 41, True)]
        )
        for rid, size, bt in tries:
            try:
                assembler.calibration = Calibration.from_report(
                    t.feature_report(rid, size), model, bt
                )
                return
            except (MotionSourceError, ConfigError) as exc:
                last = exc
        log.warning("%s: no calibration report (%s); using the nominal scales", t.label, last)
        assembler.calibration = Calibration.nominal()

    return ImuReader(
        transport,
        ControllerDecoder(model),
        assembler,
        queue_size=queue_size,
        reconnect_s=reconnect_s,
        on_open=fetch_calibration,
    )
