"""The motion-source face of an :class:`firmware_bridge.reader.ImuReader` (what a
motion-source plugin returns): ``open``, ``read``, ``close``, ``stats`` and
``take_alerts`` (the connection alerts: lost, back, failed)."""

from __future__ import annotations

from typing import Any

from edge import Alert, ImuSample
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
