"""The ``wpimu`` motion source: the project's own IMU board (Raspberry Pi Pico + MPU-6050
running ``firmware_bridge/firmware/``), over USB serial.

Config (``[motion_source.wpimu]``)::

    port = "/dev/ttyACM0"   # required: serial port (or pyserial URL)
    baudrate = 460800       # ignored by USB CDC; the UART variant's speed
    mount = "z,-x,-y"       # camera axis of the chip's x, y, z
    timestamps = "device"   # "device": the firmware's µs clock; "host": receive time
    queue_size = 2048
    reconnect_s = 10.0

Protocol: :mod:`firmware_bridge.wpimu`.
"""

from dataclasses import dataclass
from typing import Any

from edge import Registration, hookimpl
from firmware_bridge.reader import ImuReader
from firmware_bridge.source import SerialImuSource
from firmware_bridge.wpimu import wpimu_reader


@dataclass(frozen=True, kw_only=True, eq=False)
class WpImuSource(SerialImuSource):
    """:class:`edge.MotionSource` of the wpimu board on ``port``."""

    device = "wpimu"
    baudrate: int = 460800

    def make_reader(self) -> ImuReader:
        return wpimu_reader(self.port, **self.link())

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["lost_frames"] = self.reader.assembler.lost
        if self.reader.assembler.hello is not None:
            out["board"] = dict(self.reader.assembler.hello)
        return out


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration("wpimu", WpImuSource, "the project's IMU board (Pico + MPU-6050, wpimu link)")
    ]
