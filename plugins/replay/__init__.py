"""The ``replay`` camera and the ``replay-imu`` motion source.

* :mod:`plugins.replay.camera` — a video file, a folder of images or a WatchPose MCAP
  recording played as a camera, with the original timing or as fast as possible;
* :mod:`plugins.replay.mcap_source` — reading a recording's frames and IMU (also a cut
  one);
* :mod:`plugins.replay.imu` — ``replay-imu``: the IMU samples of the recording the
  replay camera plays.
"""

from __future__ import annotations

from edge import Registration, hookimpl


@hookimpl
def watchpose_register_cameras() -> list[Registration]:
    from plugins.replay.camera import ReplayCamera

    return [
        Registration(
            "replay", ReplayCamera, "plays a video file, a folder of images or an MCAP recording"
        )
    ]


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    from plugins.replay.imu import ReplayImu

    return [
        Registration(
            "replay-imu", ReplayImu, "the IMU of the MCAP recording the replay camera plays"
        )
    ]
