"""The motion-source face of an :class:`firmware_bridge.reader.ImuReader` (what a
motion-source plugin returns): ``open``, ``read``, ``close``, ``stats`` and
``take_alerts`` (the connection alerts: lost, back, failed)."""

from __future__ import annotations

from typing import Any

from edge import Alert, ImuSample
from firmware_bridge.reader import ImuReader


class ReaderSource:
    """An :class:`edge.MotionSource` over one reader."""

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
