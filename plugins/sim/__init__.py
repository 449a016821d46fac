"""The ``sim`` plugin: a simulated handheld camera with ground truth (and its IMU).

Provides the ``sim`` camera (:class:`plugins.sim.camera.SimCamera`), the ``sim-imu``
motion source (:mod:`plugins.sim.imu_plugin`), the ``watchpose sim render`` command
(:mod:`plugins.sim.export`) and follows the collection's navigation hints with the guided
operator (``watchpose_navigation_updated`` → every open sim camera).
"""

from __future__ import annotations

from edge import Registration, hookimpl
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
def watchpose_register_commands(subparsers) -> None:
    from plugins.sim import export

    export.register(subparsers)


@hookimpl
def watchpose_navigation_updated(hint) -> None:
    """Forward the live view's hint (MCS) to the guided operators of open sim cameras."""
    from plugins.sim.camera import forward_hint

    forward_hint(hint)
