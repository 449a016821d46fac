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

from __future__ import annotations

from typing import Any, Literal

from edge import PluginContext, Registration, hookimpl
from firmware_bridge.codec import DEFAULT_MOUNT, parse_mount
from firmware_bridge.source import ReaderSource
from firmware_bridge.wpimu import wpimu_reader


class WpImuSource(ReaderSource):
    """:class:`edge.MotionSource` of the wpimu board on ``port``."""

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        port: str,
        baudrate: int = 460800,
        mount: str = DEFAULT_MOUNT,
        timestamps: Literal["host", "device"] = "device",
        queue_size: int = 2048,
        reconnect_s: float = 10.0,
    ) -> None:
        super().__init__(
            wpimu_reader(
                port,
                baudrate=baudrate,
                R_cam_dev=parse_mount(mount, "wpimu"),
                timestamps=timestamps,
                queue_size=queue_size,
                reconnect_s=reconnect_s,
            )
        )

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
