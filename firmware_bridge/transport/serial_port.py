"""A serial port through pyserial: device paths and every URL ``serial_for_url`` knows.

``loop://`` (pyserial's loopback: what is written is read back) and a pseudo-terminal's
``/dev/pts/N`` are how the tests drive the real port path without hardware. A port that
cannot be opened, or fails while reading (the USB adapter was pulled: pyserial reports
"device reports readiness to read but returned no data"), raises one
:class:`edge.MotionSourceError` that names the port.
"""

from __future__ import annotations

import contextlib

import serial

from edge import MotionSourceError

BITS_PER_BYTE = 10  # 8N1 framing: start bit, 8 data bits, stop bit


class Transport:
    """One serial port (``url``: path or pyserial URL) at ``baudrate``."""

    datagram = False

    def __init__(self, url: str, baudrate: int = 115200, label: str = "serial") -> None:
        self.url = url
        self.baudrate = int(baudrate)
        self.label = f"{label} on {url}"
        self.s_per_byte = BITS_PER_BYTE / self.baudrate if self.baudrate > 0 else 0.0
        self._ser: serial.SerialBase | None = None

    def open(self) -> None:
        try:
            self._ser = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise MotionSourceError(f"{self.label}: cannot open the serial port: {exc}") from None

    def read(self, timeout_s: float = 0.05) -> bytes:
        ser = self._ser
        if ser is None:
            raise MotionSourceError(f"{self.label}: read() before open()")
        try:
            ser.timeout = max(0.0, timeout_s)
            n = ser.in_waiting
            return bytes(ser.read(max(1, min(n, 4096))))
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial's handle was closed under the read
            raise MotionSourceError(
                f"{self.label}: read failed, device unplugged? ({exc})"
            ) from None

    def write(self, data: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise MotionSourceError(f"{self.label}: write() before open()")
        try:
            ser.write(data)
            ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise MotionSourceError(f"{self.label}: write failed: {exc}") from None

    def cancel(self) -> None:
        """Wake a blocked read (another thread is closing)."""
        ser = self._ser
        if ser is not None and hasattr(ser, "cancel_read"):
            with contextlib.suppress(Exception):
                ser.cancel_read()

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()
