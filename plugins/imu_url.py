"""The ``imu-url`` motion source: any bridge protocol opened by one URL
(:mod:`firmware_bridge.url`), e.g. ``simplebgc:/dev/ttyUSB0?version=1``.

Config (``[motion_source.imu-url]``)::

    url = "wt901:/dev/ttyUSB0?baudrate=115200"   # required
"""

from __future__ import annotations

from edge import PluginContext, Registration, hookimpl
from firmware_bridge.source import ReaderSource
from firmware_bridge.url import reader_for_url


class UrlSource(ReaderSource):
    """:class:`edge.MotionSource` of ``url``."""

    def __init__(self, ctx: PluginContext | None, *, url: str) -> None:
        super().__init__(reader_for_url(url))


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration(
            "imu-url",
            UrlSource,
            "a motion source by URL: PROTOCOL:DEVICE?options (wt901, simplebgc, wpimu, dualshock)",
        )
    ]
