"""The ``wt901`` motion source: a WitMotion WT901 IMU on a serial port, read with pyserial.

Config (``[motion_source.wt901]``), the factory's keywords::

    port = "/dev/ttyUSB0"     # required: the serial device
    baudrate = 9600           # the sensor's configured rate (9600 is its factory default;
                              # 200 Hz output needs ≥ 115200)
    mount = "z,-x,-y"         # camera axis of device x, y, z (board flat on top, x forward)
    timestamps = "host"       # "host" receive time, or "device" 0x50 time packets
    strict = false            # true: the first malformed byte ends the stream with an error
    queue_size = 2048         # samples buffered for the consumer (oldest dropped, counted)

Protocol and axes: :mod:`firmware_bridge.wt901`; transport: :mod:`firmware_bridge.serial_link`.
"""

from __future__ import annotations

from typing import Literal

from edge import ImuSample, PluginContext, Registration, hookimpl
from firmware_bridge.serial_link import SerialImuReader
from firmware_bridge.wt901 import DEFAULT_MOUNT, parse_mount


class Wt901Source:
    """:class:`edge.host.interfaces.MotionSource` of a WT901 on ``port``."""

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        port: str,
        baudrate: int = 9600,
        mount: str = DEFAULT_MOUNT,
        timestamps: Literal["host", "device"] = "host",
        strict: bool = False,
        queue_size: int = 2048,
    ) -> None:
        self.reader = SerialImuReader(
            port,
            baudrate=baudrate,
            R_cam_dev=parse_mount(mount),
            timestamps=timestamps,
            strict=strict,
            queue_size=queue_size,
        )

    def open(self) -> None:
        self.reader.open()

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        return self.reader.read(timeout_s)

    def close(self) -> None:
        self.reader.close()

    def stats(self) -> dict[str, int]:
        """Decoder counters plus samples read and dropped."""
        return {
            **self.reader.decoder.stats(),
            "samples": self.reader.samples_read,
            "dropped": self.reader.dropped,
        }


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [Registration("wt901", Wt901Source, "WitMotion WT901 IMU on a serial port (pyserial)")]
