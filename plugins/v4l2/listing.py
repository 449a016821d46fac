"""V4L2 devices from sysfs: name, index, USB identity and port path, the stable key.

Every ``/sys/class/video4linux/videoN`` has ``name`` (the driver's card name, e.g.
"HD Pro Webcam C920"), ``index`` (0 for a UVC camera's capture node, 1 for its metadata
node) and ``device`` (a symlink to the USB interface, ``…/usb1/1-2/1-2:1.0``); the USB
device one level up holds ``idVendor``, ``idProduct``, ``serial``, ``manufacturer`` and
``product``. The USB port path (``1-2``, the directory's name) is what ``/dev/v4l/by-path``
names are made of: it stays the same while the camera is plugged into the same port.

``sysfs_root`` is a parameter so the tests can list a fake tree (there is no
``/dev/video*`` on the development machines).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

SYSFS = Path("/sys/class/video4linux")


@dataclass(frozen=True)
class VideoDevice:
    """One ``/dev/videoN`` node."""

    node: str  # "video0"
    path: str  # "/dev/video0"
    name: str
    index: int  # 0 = the capture node of a UVC camera
    vendor_id: str = ""  # "046d"
    product_id: str = ""
    serial: str = ""
    usb_port: str = ""  # "1-2" (bus-port path), "" when not on USB
    formats: tuple[str, ...] = field(default=())  # FOURCCs, when the node could be queried

    @property
    def key(self) -> str:
        """The camera key of :mod:`edge.camera_store`: serial if any, else port path, else
        the node name."""
        if self.vendor_id and self.serial:
            return f"usb-{self.vendor_id}-{self.product_id}-{self.serial}"
        if self.vendor_id and self.usb_port:
            return f"usb-{self.vendor_id}-{self.product_id}-port-{self.usb_port}"
        return f"v4l2-{self.name or self.node}"

    @property
    def capture(self) -> bool:
        """True for a capture node (``index`` 0); a UVC camera's metadata node is 1."""
        return self.index == 0


def _read(p: Path) -> str:
    try:
        return p.read_text().strip()
    except OSError:
        return ""


def _usb_device_dir(iface: Path) -> Path | None:
    """The USB *device* directory above a ``video4linux`` node's ``device`` link (the one
    with ``idVendor``)."""
    try:
        d = iface.resolve()
    except OSError:
        return None
    for cand in (d, *d.parents):
        if (cand / "idVendor").exists():
            return cand
        if cand.name in ("devices", "/"):
            break
    return None


def list_devices(
    sysfs_root: str | Path = SYSFS, dev_root: str | Path = "/dev"
) -> list[VideoDevice]:
    """Every video4linux node, capture nodes first, by number."""
    root = Path(sysfs_root)
    if not root.is_dir():
        return []
    out = []
    for entry in root.iterdir():
        m = re.fullmatch(r"video(\d+)", entry.name)
        if not m:
            continue
        usb = _usb_device_dir(entry / "device")
        idx = _read(entry / "index")
        out.append(
            VideoDevice(
                node=entry.name,
                path=os.path.join(str(dev_root), entry.name),
                name=_read(entry / "name"),
                index=int(idx) if idx.isdigit() else 0,
                vendor_id=_read(usb / "idVendor") if usb else "",
                product_id=_read(usb / "idProduct") if usb else "",
                serial=_read(usb / "serial") if usb else "",
                usb_port=usb.name if usb else "",
            )
        )
    return sorted(out, key=lambda d: (not d.capture, int(d.node[5:])))


def find_device(spec: str, devices: list[VideoDevice]) -> VideoDevice | None:
    """The device ``spec`` names: an index (``"0"`` = /dev/video0), a path, a camera key, or
    a (case-insensitive) part of the name (first capture node that matches)."""
    spec = str(spec).strip()
    for d in devices:
        if spec in (d.path, d.node, d.key) or (spec.isdigit() and d.node == f"video{spec}"):
            return d
    try:
        real = os.path.realpath(spec)  # /dev/v4l/by-id/... symlinks
    except OSError:
        real = spec
    for d in devices:
        if real == d.path:
            return d
    low = spec.lower()
    for d in devices:
        if d.capture and low and low in d.name.lower():
            return d
    return None
