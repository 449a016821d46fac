"""The motion-source face of an :class:`firmware_bridge.reader.ImuReader` (what a
motion-source plugin returns): ``open``, ``read``, ``close``, ``stats`` and
``take_alerts`` (the connection alerts: lost, back, failed); and
:class:`SerialImuSource`, the options every serial IMU shares, declared once.
"""

# No ``from __future__ import annotations``: a subclass's generated ``__init__`` (its
# config schema, read with typing.get_type_hints) must see these fields' types as objects.

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from edge import Alert, ImuSample, PluginContext
from firmware_bridge.codec import DEFAULT_MOUNT, parse_mount
from firmware_bridge.reader import ImuReader


def serial_ports() -> list[dict[str, Any]]:
    """USB serial ports pyserial finds (``serial.tools.list_ports``), for ``watchpose
    doctor``. Platform UARTs (``/dev/ttyS*``) are not listed: every PC has them, and they
    say nothing about an IMU being there."""
    from serial.tools import list_ports

    out = []
    for p in list_ports.comports():
        if p.vid is None or p.pid is None:
            continue
        detail = f"{p.description}, {p.vid:04x}:{p.pid:04x}"
        out.append({"device": p.device, "detail": detail, "key": ""})
    return out


class ReaderSource:
    """An :class:`edge.MotionSource` over one reader (serial protocols)."""

    probe_missing = "no USB serial port found (no /dev/ttyUSB*, /dev/ttyACM*)"
    probe_fix = (
        "plug in the IMU's USB-serial adapter; check `ls /dev/serial/by-id/` and that this "
        "user is in the 'dialout' group; set motion_source.NAME.port (also for an IMU on a "
        "platform UART such as /dev/ttyS0, which is not listed)"
    )

    @staticmethod
    def probe() -> list[dict[str, Any]]:
        return serial_ports()

    def __init__(self, reader: ImuReader) -> None:
        self.reader = reader

    def open(self) -> None:
        self.reader.open()

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        return self.reader.read(timeout_s)

    def close(self) -> None:
        self.reader.close()

    def stats(self) -> dict[str, Any]:
        """Decoder counters plus samples read and dropped, disconnects and reconnects."""
        return self.reader.stats()

    def take_alerts(self) -> list[Alert]:
        return self.reader.take_alerts()


@dataclass(frozen=True, kw_only=True, eq=False)
class SerialImuSource(ReaderSource, ABC):
    """A serial IMU as a motion source, built as ``Source(ctx, **options)``: its keywords
    are the ``[motion_source.NAME]`` config keys.

    Every serial IMU has ``port`` (the serial device or a pyserial URL, e.g. ``loop://``),
    ``baudrate``, ``mount`` (the camera axis of device x, y, z), ``timestamps``
    (``"device"``: the device's clock; ``"host"``: receive time), ``queue_size`` (samples
    buffered for the consumer; the oldest are dropped and counted) and ``reconnect_s``
    (after an unplug, retry opening the port this long; 0: fail). A device's subclass
    gives its defaults, adds its own keys and builds its reader in :meth:`make_reader`
    from :meth:`link`.
    """

    device: ClassVar[str] = "device"  # the device's name in a bad mount's error
    ctx: PluginContext | None = field(kw_only=False)
    port: str
    baudrate: int
    mount: str = DEFAULT_MOUNT
    timestamps: Literal["host", "device"] = "device"
    queue_size: int = 2048
    reconnect_s: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "reader", self.make_reader())

    @abstractmethod
    def make_reader(self) -> ImuReader:
        """The device's reader (not opened), from :meth:`link` and its own options."""

    def R_cam_dev(self) -> np.ndarray:
        """The mount as a rotation (device axes in camera coordinates)."""
        return parse_mount(self.mount, self.device)

    def link(self) -> dict[str, Any]:
        """The keywords every serial reader takes besides the port."""
        return {
            "baudrate": self.baudrate,
            "R_cam_dev": self.R_cam_dev(),
            "timestamps": self.timestamps,
            "queue_size": self.queue_size,
            "reconnect_s": self.reconnect_s,
        }
