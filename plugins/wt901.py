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

from __future__ import annotations

from typing import Literal

from edge import PluginContext, Registration, hookimpl
from firmware_bridge.codec import DEFAULT_MOUNT
from firmware_bridge.source import ReaderSource
from firmware_bridge.wt901 import parse_mount, wt901_reader


class Wt901Source(ReaderSource):
    """:class:`edge.MotionSource` of a WT901 on ``port``."""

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
        reconnect_s: float = 10.0,
    ) -> None:
        super().__init__(
            wt901_reader(
                port,
                baudrate=baudrate,
                R_cam_dev=parse_mount(mount),
                timestamps=timestamps,
                strict=strict,
                queue_size=queue_size,
                reconnect_s=reconnect_s,
            )
        )


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [Registration("wt901", Wt901Source, "WitMotion WT901 IMU on a serial port (pyserial)")]
