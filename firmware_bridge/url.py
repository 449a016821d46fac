"""Motion sources opened by URL, in the manner of pyserial's ``serial_for_url``.

``PROTOCOL:DEVICE[?KEY=VALUE&…]``, for example::

    wt901:/dev/ttyUSB0?baudrate=115200&mount=z,-x,-y
    simplebgc:/dev/serial/by-id/usb-FTDI…?version=1
    wpimu:/dev/ttyACM0
    dualshock:hid://054c:09cc
    wt901:loop://                     (pyserial's loopback, for tests)

``DEVICE`` is a serial port, any URL pyserial's ``serial_for_url`` opens (``loop://``,
``socket://``, ``rfc2217://``) or a ``hid://`` URL. The query's keys are the protocol's
reader options (:data:`OPTIONS`; numbers are converted); any other query key stays in the
device URL for pyserial (``loop://?logging=debug``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qsl, urlencode

from edge import ConfigError
from firmware_bridge.codec import parse_mount
from firmware_bridge.reader import ImuReader

# protocol -> {option: type}
OPTIONS: dict[str, dict[str, type]] = {
    "wt901": {
        "baudrate": int,
        "mount": str,
        "timestamps": str,
        "queue_size": int,
        "reconnect_s": float,
    },
    "simplebgc": {
        "baudrate": int,
        "mount": str,
        "version": int,
        "interval_ms": int,
        "stream": str,
        "timestamps": str,
        "queue_size": int,
        "reconnect_s": float,
    },
    "wpimu": {
        "baudrate": int,
        "mount": str,
        "timestamps": str,
        "queue_size": int,
        "reconnect_s": float,
    },
    "dualshock": {
        "model": str,
        "mount": str,
        "timestamps": str,
        "queue_size": int,
        "reconnect_s": float,
    },
}


def parse_source_url(url: str) -> tuple[str, str, dict[str, Any]]:
    """``(protocol, device URL, options)``; one :class:`ConfigError` for a bad URL."""
    proto, sep, rest = str(url).partition(":")
    proto = proto.lower()
    if not sep or proto not in OPTIONS or not rest:
        raise ConfigError(
            f"motion source URL {url!r}: expected PROTOCOL:DEVICE with PROTOCOL one of "
            + ", ".join(OPTIONS)
            + " (e.g. wt901:/dev/ttyUSB0?baudrate=115200)"
        )
    device, _, query = rest.partition("?")
    opts: dict[str, Any] = {}
    passthrough = []
    for key, value in parse_qsl(query, keep_blank_values=True):
        kind = OPTIONS[proto].get(key)
        if kind is None:
            passthrough.append((key, value))
            continue
        try:
            opts[key] = kind(value)
        except ValueError:
            raise ConfigError(
                f"motion source URL {url!r}: {key}={value!r} is not a {kind.__name__}"
            ) from None
    if passthrough:
        device += "?" + urlencode(passthrough)
    return proto, device, opts


def reader_for_url(url: str, **overrides: Any) -> ImuReader:
    """The (not yet opened) reader of ``url``; ``overrides`` win over the query."""
    proto, device, opts = parse_source_url(url)
    opts.update(overrides)
    if "mount" in opts:
        opts["R_cam_dev"] = parse_mount(opts.pop("mount"), proto)
    build: Callable[..., ImuReader]
    if proto == "wt901":
        from firmware_bridge.wt901 import wt901_reader as build
    elif proto == "simplebgc":
        from firmware_bridge.simplebgc import simplebgc_reader as build
    elif proto == "wpimu":
        from firmware_bridge.wpimu import wpimu_reader as build
    else:
        from firmware_bridge.dualshock import controller_reader as build

        return build(device, **opts)
    return build(device, **opts)
