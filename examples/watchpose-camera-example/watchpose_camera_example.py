"""An example third-party camera plugin for WatchPose Edge.

Install it (``pip install ./examples/watchpose-camera-example``) and run
``watchpose collect --camera example-camera --set camera.example-camera.folder=DIR
--tracker aruco``: the host finds it through the ``watchpose`` entry-point group, with no
change to WatchPose.

It plays the ``*.png`` files of a folder in name order, stamping frame *i* at
``i / fps`` seconds, with a pinhole model of ``hfov_deg`` horizontal field of view.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from edge import CameraError, ConfigError, Frame, Intrinsics, PluginContext, Registration, hookimpl


class FolderCamera:
    """PNG frames from a folder, as a (non-live) camera."""

    live = False

    def __init__(
        self, ctx: PluginContext, folder: str = "", fps: float = 10.0, hfov_deg: float = 60.0
    ) -> None:
        if not folder or not Path(folder).is_dir():
            raise ConfigError(f"camera.example-camera.folder must be a folder, got {folder!r}")
        self.files = sorted(Path(folder).glob("*.png"))
        self.fps = fps
        self.hfov_deg = hfov_deg
        self.i = 0
        self.intrinsics: Intrinsics | None = None

    def open(self) -> Intrinsics | None:
        if not self.files:
            raise CameraError("example-camera: the folder holds no PNG files")
        first = cv2.imread(str(self.files[0]))
        if first is None:
            raise CameraError(f"example-camera: cannot read {self.files[0]}")
        h, w = first.shape[:2]
        self.intrinsics = Intrinsics.from_fov(w, h, self.hfov_deg)
        return self.intrinsics

    def read(self) -> Frame | None:
        if self.i >= len(self.files):
            return None
        img = cv2.imread(str(self.files[self.i]))
        if img is None:
            raise CameraError(f"example-camera: cannot decode {self.files[self.i]}")
        frame = Frame(
            img, round(self.i / self.fps * 1e9), self.intrinsics, "example-camera", self.i
        )
        self.i += 1
        return frame

    def close(self) -> None:
        self.files = []


@hookimpl
def watchpose_register_cameras() -> list[Registration]:
    return [
        Registration("example-camera", FolderCamera, "example plugin: PNG frames from a folder")
    ]
