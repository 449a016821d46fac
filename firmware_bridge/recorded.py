"""Recorded HID report streams, and a hidapi-like device that plays one back.

A recording is JSON lines: a header ``{"format": "watchpose-hid-recording/1",
"vendor_id", "product_id", "product", "serial", "feature_reports": {"2": "<hex>"}}``, then
one ``{"t_ns": …, "report": "<hex>"}`` per input report, in order. ``t_ns`` is the host
time the report arrived (any origin).

:class:`RecordedHidDevice` has the methods of ``hid.device`` that
:mod:`firmware_bridge.transport.hid_device` calls (``open``, ``open_path``, ``read``,
``get_feature_report``, ``write``, ``close``), so the real transport, codec and reader
run on a recording as on the controller. At the end of the recording it raises
``OSError("read error")`` as hidapi does when the device disappears (or, with
``disappear_at_end=False``, returns no more reports).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from edge import InputError

FORMAT = "watchpose-hid-recording/1"


def write_recording(
    path: str | Path, header: dict[str, Any], reports: Iterable[tuple[int, bytes]]
) -> int:
    """Write ``reports`` (``(t_ns, bytes)``) after ``header``; returns the report count."""
    n = 0
    with open(path, "w") as f:
        f.write(json.dumps({"format": FORMAT, **header}) + "\n")
        for t_ns, rep in reports:
            f.write(json.dumps({"t_ns": int(t_ns), "report": bytes(rep).hex()}) + "\n")
            n += 1
    return n


def read_recording(path: str | Path) -> tuple[dict[str, Any], list[tuple[int, bytes]]]:
    """``(header, [(t_ns, report)])``; one :class:`InputError` naming the line on a bad file."""
    lines = Path(path).read_text().splitlines()
    where = "header"
    try:
        header = json.loads(lines[0])
        if header.get("format") != FORMAT:
            raise ValueError(f"format is {header.get('format')!r}, expected {FORMAT!r}")
        reports = []
        for k, line in enumerate(lines[1:], 2):
            where = f"line {k}"
            if line.strip():
                rec = json.loads(line)
                reports.append((int(rec["t_ns"]), bytes.fromhex(rec["report"])))
    except (IndexError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a HID recording ({where}: {exc})") from None
    return header, reports


class RecordedHidDevice:
    """Plays a recording like ``hid.device`` reads a controller (``realtime``: paced at
    the recorded times ÷ ``speed``)."""

    def __init__(
        self,
        path: str | Path,
        realtime: bool = False,
        speed: float = 1.0,
        disappear_at_end: bool = True,
    ) -> None:
        self.header, self.reports = read_recording(path)
        self.realtime = realtime
        self.speed = speed
        self.disappear_at_end = disappear_at_end
        self._i = 0
        self._open = False
        self._t0: tuple[float, int] | None = None

    def open(self, vendor_id: int, product_id: int, serial_number: str | None = None) -> None:
        if (vendor_id, product_id) != (self.header.get("vendor_id"), self.header.get("product_id")):
            raise OSError("open failed")
        self._open = True

    def open_path(self, path: bytes) -> None:
        self._open = True

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if not self._open:
            raise ValueError("not open")
        if self._i >= len(self.reports):
            if self.disappear_at_end:
                raise OSError("read error")
            time.sleep(timeout_ms / 1000.0)
            return []
        t_ns, rep = self.reports[self._i]
        if self.realtime:
            if self._t0 is None:
                self._t0 = (time.monotonic(), t_ns)
            due = self._t0[0] + (t_ns - self._t0[1]) * 1e-9 / self.speed
            wait = due - time.monotonic()
            if wait > timeout_ms / 1000.0:
                time.sleep(timeout_ms / 1000.0)
                return []
            if wait > 0:
                time.sleep(wait)
        self._i += 1
        return list(rep[:max_length])

    def get_feature_report(self, report_id: int, max_length: int) -> list[int]:
        hexed = self.header.get("feature_reports", {}).get(str(report_id))
        if hexed is None:
            raise OSError("get_feature_report failed")  # as hidapi when the device refuses
        return list(bytes.fromhex(hexed)[:max_length])

    def write(self, data: list[int]) -> int:
        return len(data)

    def close(self) -> None:
        self._open = False
