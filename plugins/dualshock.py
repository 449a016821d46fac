"""The ``dualshock`` motion source: a DualShock 4 or DualSense controller fixed to the rig,
its gyro and accelerometer over HID (hidapi; ``pip install 'watchpose[hid]'``).

Config (``[motion_source.dualshock]``)::

    device = "auto"         # "auto" (first Sony controller found), hid://054c:09cc,
                            # hid://054c:0ce6/SERIAL or hid:///dev/hidrawN
    model = "auto"          # "ds4" | "dualsense" | "auto" (from the product id)
    mount = "x,-y,-z"       # camera axis of the controller's x (right), y (up), z (back)
    timestamps = "device"   # "device": the controller's sensor clock; "host": receive time
    recording = ""          # play a HID recording (firmware_bridge.recorded) instead
    realtime = true         # with a recording: pace it at its recorded times
    queue_size = 2048
    reconnect_s = 10.0

Reports and calibration: :mod:`firmware_bridge.dualshock`.
"""

from __future__ import annotations

from typing import Any, Literal

from edge import ConfigError, PluginContext, Registration, hookimpl
from firmware_bridge.codec import parse_mount
from firmware_bridge.dualshock import DEFAULT_MOUNT, SONY, controller_reader, model_of
from firmware_bridge.recorded import RecordedHidDevice, read_recording
from firmware_bridge.source import ReaderSource
from firmware_bridge.transport.hid_device import enumerate_devices


class DualShockSource(ReaderSource):
    """:class:`edge.MotionSource` of a DualShock 4 / DualSense."""

    probe_missing = "no DualShock 4 / DualSense found by hidapi"
    probe_fix = (
        "plug the controller in by USB (or pair it); a udev rule giving this user "
        "/dev/hidraw* access"
    )

    @staticmethod
    def probe() -> list[dict[str, Any]]:
        found = []
        for d in enumerate_devices(SONY, 0):
            model = model_of(int(d.get("product_id", 0)))
            if model:
                url = f"hid://{SONY:04x}:{int(d['product_id']):04x}"
                found.append(
                    {"device": url, "detail": f"{d.get('product_string', '')}, {model}", "key": ""}
                )
        return found

    def __init__(
        self,
        ctx: PluginContext | None,
        *,
        device: str = "auto",
        model: Literal["auto", "ds4", "dualsense"] = "auto",
        mount: str = DEFAULT_MOUNT,
        timestamps: Literal["host", "device"] = "device",
        recording: str = "",
        realtime: bool = True,
        queue_size: int = 2048,
        reconnect_s: float = 10.0,
    ) -> None:
        factory = None
        if recording:
            try:
                header, _ = read_recording(recording)
            except OSError as exc:
                raise ConfigError(f"motion_source.dualshock.recording: {exc}") from None
            if device == "auto":
                device = f"hid://{SONY:04x}:{int(header['product_id']):04x}"

            def factory() -> RecordedHidDevice:
                return RecordedHidDevice(recording, realtime=realtime)

        super().__init__(
            controller_reader(
                device,
                model=model,
                R_cam_dev=parse_mount(mount, "controller"),
                timestamps=timestamps,
                queue_size=queue_size,
                reconnect_s=reconnect_s,
                device_factory=factory,
            )
        )

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["calibration"] = self.reader.assembler.calibration.source
        return out


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration(
            "dualshock",
            DualShockSource,
            "DualShock 4 / DualSense gyro + accelerometer over HID (hidapi), factory-calibrated",
        )
    ]
