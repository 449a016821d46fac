"""The ``sim`` plugin: a simulated handheld camera with ground truth (and its IMU).

Provides the ``sim`` camera (:class:`plugins.sim.camera.SimCamera`), the ``sim-imu``
motion source (:mod:`plugins.sim.imu_plugin`), the ``watchpose sim render`` command
(:mod:`plugins.sim.export`), its own flags on host commands (``--scene``,
``--trajectory`` on ``collect``; ``--from-sim SCENE`` on ``calibrate-object``:
:mod:`plugins.sim.flags`) and follows the collection's navigation hints with the guided
operator (``watchpose_navigation_updated`` → every open sim camera), paced by the session's
frames (:mod:`plugins.sim.hint_pacing`) so that a run is reproducible.
"""

from __future__ import annotations

from edge import (
    Frame,
    NavigationHint,
    Registration,
    SessionInfo,
    SessionSummary,
    Subcommands,
    Tracking,
    hookimpl,
)
from plugins.sim.flags import watchpose_add_arguments, watchpose_config_overrides  # noqa: F401
from plugins.sim.imu_plugin import watchpose_register_motion_sources  # noqa: F401


@hookimpl
def watchpose_register_cameras() -> list[Registration]:
    from plugins.sim.camera import SimCamera

    return [
        Registration(
            "sim",
            SimCamera,
            "simulated handheld camera: textured scene, Nestmarker rigs, ground truth",
        )
    ]


@hookimpl
def watchpose_register_commands(subparsers: Subcommands) -> None:
    from plugins.sim import export

    export.register(subparsers)


@hookimpl
def watchpose_navigation_updated(hint: NavigationHint) -> None:
    """Forward the live view's hint (MCS) to the guided operators of open sim cameras."""
    from plugins.sim.camera import forward_hint

    forward_hint(hint)


@hookimpl
def watchpose_session_started(info: SessionInfo) -> None:
    """A session paces the open sim cameras' hints by its frames (reproducible runs)."""
    from plugins.sim.camera import open_cameras

    for cam in open_cameras():
        cam.hints.start()


@hookimpl
def watchpose_frame_tracked(frame: Frame, tracking: Tracking) -> None:
    """The processing thread reached ``frame``: hints of earlier frames are all out."""
    from plugins.sim.camera import open_cameras

    for cam in open_cameras():
        cam.hints.frame_tracked(frame.index)


@hookimpl
def watchpose_session_stopped(summary: SessionSummary) -> None:
    from plugins.sim.camera import open_cameras

    for cam in open_cameras():
        cam.hints.stop()
