"""The ``depthai`` camera and the ``depthai-imu`` motion source: OAK cameras through DepthAI v3.

DepthAI is an optional extra (``pip install 'watchpose[depthai]'``); the plugin registers
without it and says how to install it when a session asks for it.
"""

from __future__ import annotations

from edge import Registration, hookimpl
from plugins.depthai.camera import DepthAiCamera
from plugins.depthai.imu import DepthAiImuSource


@hookimpl
def watchpose_register_cameras() -> list[Registration]:
    return [
        Registration(
            "depthai",
            DepthAiCamera,
            "OAK camera (DepthAI v3): Camera node, factory intrinsics, host-synced clock",
        )
    ]


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration(
            "depthai-imu",
            DepthAiImuSource,
            "the OAK's on-board IMU (accelerometer + gyroscope) on the camera's clock",
        )
    ]
