"""Transports, in pyserial's manner: one module per kind of link, opened by URL.

``transport_for_url(url, **options)`` picks the module from the URL's scheme, as
``serial.serial_for_url`` picks ``serial.urlhandler.protocol_<scheme>``:

=====================================  ==========================================================
URL                                    transport
=====================================  ==========================================================
``/dev/ttyUSB0``, ``/dev/pts/7``,      :mod:`firmware_bridge.transport.serial_port`: a serial port
``COM3``, ``loop://``, ``socket://…``  through pyserial's ``serial_for_url`` (so ``loop://``,
``rfc2217://…``                        ``socket://`` and ``rfc2217://`` work as in pyserial)
``hid://054c:09cc``,                   :mod:`firmware_bridge.transport.hid_device`: a HID device
``hid://054c:09cc/SERIAL``,            through hidapi, by vendor:product id (and serial number)
``hid:///dev/hidraw3``                 or by path
=====================================  ==========================================================

Every transport has ``open()``, ``read(timeout_s) -> bytes`` (``b""`` when nothing came;
for HID one whole report), ``write(data)``, ``close()`` (safe twice), ``label`` (for
messages), ``datagram`` (True when each read is one report) and ``s_per_byte`` (wire
time of one byte, 0 when unknown). A failure raises :class:`edge.MotionSourceError`
naming the device.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, cast

from edge import ConfigError

SCHEMES = {"hid": "firmware_bridge.transport.hid_device"}
SERIAL_MODULE = "firmware_bridge.transport.serial_port"


class Transport(Protocol):
    label: str
    datagram: bool
    s_per_byte: float

    def open(self) -> None: ...

    def read(self, timeout_s: float) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


def scheme_of(url: str) -> str:
    """The URL's scheme (``""`` for a plain device path such as ``/dev/ttyUSB0``)."""
    head, sep, _ = str(url).partition("://")
    return head.lower() if sep else ""


def transport_for_url(url: str, **options: Any) -> Transport:
    """The (not yet opened) transport for ``url``; ``options`` go to its constructor
    (``baudrate`` for serial ports, ``report_size`` for HID …)."""
    if not url:
        raise ConfigError(
            "no device given: expected a serial port (e.g. /dev/ttyUSB0) or hid://VID:PID"
        )
    module = importlib.import_module(SCHEMES.get(scheme_of(url), SERIAL_MODULE))
    return cast("Transport", module.Transport(url, **options))
