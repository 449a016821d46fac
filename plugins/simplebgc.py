"""The ``simplebgc`` motion source: a SimpleBGC (BaseCam) gimbal controller's main IMU.

Config (``[motion_source.simplebgc]``)::

    port = "/dev/ttyUSB0"   # required: serial port (or pyserial URL)
    baudrate = 115200       # the controller's serial-API port speed
    version = 2             # serial API frames: 1 ('>', sum) or 2 ('$', CRC-16)
    stream = "custom"       # "custom": REALTIME_DATA_CUSTOM (angles, gyro, acc, ms clock)
                            # "rt4": REALTIME_DATA_4 (no device time)
    interval_ms = 5         # CMD_DATA_STREAM_INTERVAL period (5 ms = 200 Hz)
    mount = "z,-x,-y"       # camera axis of the ROLL, PITCH, YAW axes
    timestamps = "device"   # "device": the controller's ms clock; "host": receive time
    queue_size = 2048
    reconnect_s = 10.0      # after an unplug, retry (and restart the stream) this long

Protocol: :mod:`firmware_bridge.simplebgc`.
"""

from dataclasses import dataclass
from typing import Literal

from edge import Registration, hookimpl
from firmware_bridge.reader import ImuReader
from firmware_bridge.simplebgc import simplebgc_reader
from firmware_bridge.source import SerialImuSource


@dataclass(frozen=True, kw_only=True, eq=False)
class SimpleBgcSource(SerialImuSource):
    """:class:`edge.MotionSource` of a SimpleBGC controller on ``port``."""

    device = "SimpleBGC"
    baudrate: int = 115200
    version: Literal[1, 2] = 2
    stream: Literal["custom", "rt4"] = "custom"
    interval_ms: int = 5

    def make_reader(self) -> ImuReader:
        return simplebgc_reader(
            self.port,
            version=self.version,
            interval_ms=self.interval_ms,
            stream=self.stream,
            **self.link(),
        )


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration(
            "simplebgc",
            SimpleBgcSource,
            "SimpleBGC (BaseCam) gimbal controller IMU over its serial API (V1/V2)",
        )
    ]
