"""The ``wt901`` motion source: a WitMotion WT901 IMU on a serial port, read with pyserial.

Config (``[motion_source.wt901]``), the factory's keywords::

    port = "/dev/ttyUSB0"     # required: the serial device (or a pyserial URL, e.g. loop://)
    baudrate = 9600           # the sensor's configured rate (9600 is its factory default;
                              # 200 Hz output needs ≥ 115200)
    mount = "z,-x,-y"         # camera axis of device x, y, z (board flat on top, x forward)
    timestamps = "host"       # "host" receive time, or "device" 0x50 time packets
    strict = false            # true: the first malformed byte ends the stream with an error
    queue_size = 2048         # samples buffered for the consumer (oldest dropped, counted)
    reconnect_s = 10.0        # after an unplug, retry opening the port this long (0: fail)

Protocol and axes: :mod:`firmware_bridge.wt901`; reader: :mod:`firmware_bridge.reader`.
"""

from dataclasses import dataclass
from typing import Literal

from edge import Registration, hookimpl
from firmware_bridge.reader import ImuReader
from firmware_bridge.source import SerialImuSource
from firmware_bridge.wt901 import wt901_reader


@dataclass(frozen=True, kw_only=True, eq=False)
class Wt901Source(SerialImuSource):
    """:class:`edge.MotionSource` of a WT901 on ``port``."""

    device = "WT901"
    baudrate: int = 9600
    timestamps: Literal["host", "device"] = "host"
    strict: bool = False

    def make_reader(self) -> ImuReader:
        return wt901_reader(self.port, strict=self.strict, **self.link())


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [Registration("wt901", Wt901Source, "WitMotion WT901 IMU on a serial port (pyserial)")]
