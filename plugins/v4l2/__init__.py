"""The ``v4l2`` camera plugin: USB/UVC cameras through OpenCV's V4L2 backend.

:mod:`plugins.v4l2.camera` (the camera), :mod:`plugins.v4l2.listing` (devices from sysfs)
and :mod:`plugins.v4l2.formats` (``VIDIOC_ENUM_FMT``).
"""

from __future__ import annotations

from edge import Registration, hookimpl
from plugins.v4l2.camera import V4l2Camera


@hookimpl
def watchpose_register_cameras() -> list[Registration]:
    return [
        Registration(
            "v4l2",
            V4l2Camera,
            "USB/UVC camera (OpenCV CAP_V4L2): MJPG/YUYV, size, rate, fixed exposure and focus",
        )
    ]
