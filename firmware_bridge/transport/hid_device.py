"""A HID device through hidapi (the ``hid`` extra: ``pip install watchpose[hid]``).

URLs: ``hid://VID:PID`` (hex, e.g. ``hid://054c:09cc``), ``hid://VID:PID/SERIAL`` (one of
several identical devices) or ``hid:///dev/hidraw3`` (a path as hidapi enumerates it).
Each :meth:`Transport.read` returns one input report (``b""`` when none came within the
timeout: hidapi's ``read(size, timeout_ms)``); :meth:`Transport.feature_report` fetches a
feature report (the controllers' calibration). A device that is absent or disappears
raises one :class:`edge.MotionSourceError` naming it.

``device_factory`` (default ``hid.device``) builds the hidapi handle; a recording of a
device's reports can stand in for it (:class:`firmware_bridge.recorded.RecordedHidDevice`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

from edge import ConfigError, MotionSourceError


def parse_hid_url(url: str) -> tuple[int | None, int | None, str | None, bytes | None]:
    """``(vendor_id, product_id, serial, path)`` of a ``hid://`` URL."""
    rest = str(url).split("://", 1)[1]
    if rest.startswith("/"):
        return None, None, None, rest.encode()
    ids, _, serial = rest.partition("/")
    try:
        vid_s, pid_s = ids.split(":")
        vid, pid = int(vid_s, 16), int(pid_s, 16)
    except ValueError:
        raise ConfigError(
            f"HID device {url!r}: expected hid://VID:PID (hex), hid://VID:PID/SERIAL or "
            "hid:///dev/hidrawN"
        ) from None
    return vid, pid, serial or None, None


def hidapi() -> Any:
    """The ``hid`` module (hidapi), or one clear error saying how to install it."""
    try:
        import hid
    except ImportError:
        raise MotionSourceError(
            "HID devices need hidapi: pip install 'watchpose[hid]' (and a udev rule giving "
            "your user access to /dev/hidraw*)"
        ) from None
    return hid


def enumerate_devices(vendor_id: int = 0, product_id: int = 0) -> list[dict[str, Any]]:
    """hidapi's device list (``path``, ``vendor_id``, ``product_id``, ``serial_number``,
    ``product_string`` …); empty when hidapi is missing."""
    try:
        hid = hidapi()
    except MotionSourceError:
        return []
    return list(hid.enumerate(vendor_id, product_id))


class Transport:
    """One HID device; reads return whole input reports of at most ``report_size`` bytes."""

    datagram = True
    s_per_byte = 0.0

    def __init__(
        self,
        url: str,
        report_size: int = 78,
        label: str = "HID",
        device_factory: Callable[[], Any] | None = None,
        **_ignored: Any,
    ) -> None:
        self.url = url
        self.vid, self.pid, self.serial, self.path = parse_hid_url(url)
        self.report_size = int(report_size)
        self.label = f"{label} on {url}"
        self._factory = device_factory
        self._dev: Any = None

    def open(self) -> None:
        factory = self._factory or hidapi().device
        dev = factory()
        try:
            if self.path is not None:
                dev.open_path(self.path)
            else:
                dev.open(self.vid, self.pid, self.serial)
        except (OSError, ValueError) as exc:
            raise MotionSourceError(
                f"{self.label}: cannot open the HID device ({exc}); is it plugged in, and may "
                "this user read /dev/hidraw*?"
            ) from None
        self._dev = dev

    def read(self, timeout_s: float = 0.05) -> bytes:
        dev = self._dev
        if dev is None:
            raise MotionSourceError(f"{self.label}: read() before open()")
        try:
            data = dev.read(self.report_size, max(0, round(timeout_s * 1000)))
        except (OSError, ValueError) as exc:
            raise MotionSourceError(
                f"{self.label}: read failed, device unplugged? ({exc})"
            ) from None
        return bytes(data)

    def feature_report(self, report_id: int, size: int) -> bytes:
        dev = self._dev
        if dev is None:
            raise MotionSourceError(f"{self.label}: feature_report() before open()")
        try:
            return bytes(dev.get_feature_report(report_id, size))
        except (OSError, ValueError) as exc:
            raise MotionSourceError(
                f"{self.label}: feature report 0x{report_id:02x} failed ({exc})"
            ) from None

    def write(self, data: bytes) -> None:
        dev = self._dev
        if dev is None:
            raise MotionSourceError(f"{self.label}: write() before open()")
        try:
            dev.write(list(data))
        except (OSError, ValueError) as exc:
            raise MotionSourceError(f"{self.label}: write failed ({exc})") from None

    def close(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            with contextlib.suppress(Exception):
                dev.close()
