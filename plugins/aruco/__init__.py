"""Built-in plugin ``aruco``: OpenCV ArUco markers and the nested ArUco Nestmarker.

Provides the tracker ``aruco`` and the marker families ``aruco`` (any ``cv2.aruco``
dictionary) and ``nested-aruco`` (the outer 100 mm marker with its own 20-bit ring id
around a white centre holding the inner ArUco marker).
"""

from __future__ import annotations

from typing import Any

from edge import Registration, hookimpl
from plugins.aruco.families import ArucoFamily, NestedArucoFamily
from plugins.aruco.tracker import ArucoTracker


@hookimpl
def watchpose_register_trackers() -> list[Registration]:
    return [
        Registration(
            "aruco",
            ArucoTracker,
            "OpenCV ArUco + nested ArUco (Nestmarker) tracker, joint rig pose",
        )
    ]


@hookimpl
def watchpose_register_marker_families() -> list[Any]:
    return [ArucoFamily(), NestedArucoFamily()]
