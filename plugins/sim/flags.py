"""The simulator's own flags on host sub-commands (``watchpose_add_arguments`` /
``watchpose_config_overrides``): the host spells none of them.

* ``collect``, ``localize`` and ``config show``: ``--scene NAME`` and ``--trajectory KIND``, shortcuts
  for ``--set camera.sim.scene=NAME`` / ``--set camera.sim.trajectory=KIND``;
* ``calibrate-object``: ``--from-sim SCENE`` runs the object calibration scripted on the
  simulator — the sim camera on that scene clicks the object's reference points from its
  ground truth (:mod:`plugins.sim.reference_points`) — and ``--click-noise-px`` sets the
  clicks' noise (``camera.sim.click_noise_px``, default 0.3 px).
"""

from __future__ import annotations

import argparse
from typing import Any

from edge import hookimpl
from plugins.sim.scene import builtin_scenes
from plugins.sim.trajectory import TRAJECTORY_KINDS

SCENE_COMMANDS = ("collect", "localize", "config show")
CALIBRATE_COMMAND = "calibrate-object"


@hookimpl
def watchpose_add_arguments(command: str, parser: argparse.ArgumentParser) -> None:
    if command in SCENE_COMMANDS:
        g = parser.add_argument_group("simulator (plugin sim)")
        g.add_argument(
            "--scene",
            metavar="NAME",
            help=f"built-in scene ({', '.join(builtin_scenes())}) or a scene TOML file; "
            "shortcut for --set camera.sim.scene=NAME",
        )
        g.add_argument(
            "--trajectory",
            metavar="KIND",
            help=f"{' | '.join(TRAJECTORY_KINDS)}; shortcut for --set camera.sim.trajectory=KIND",
        )
    elif command == CALIBRATE_COMMAND:
        g = parser.add_argument_group("simulator (plugin sim)")
        g.add_argument(
            "--from-sim",
            metavar="SCENE",
            help=f"scripted run on a simulator scene ({', '.join(builtin_scenes())} or a "
            "scene TOML file): the sim camera clicks the reference "
            "point (ball centre) and points 0.25 m along the object's x, y, z axes from its "
            "ground truth in views 25° apart where the marker is seen; the result is "
            "checked against the true object frame",
        )
        g.add_argument(
            "--click-noise-px",
            type=float,
            metavar="PX",
            help="noise of the simulated clicks of --from-sim, pixels (default 0.3)",
        )


@hookimpl
def watchpose_config_overrides(command: str, args: argparse.Namespace) -> dict[str, Any]:
    if command in SCENE_COMMANDS:
        return {
            "camera.sim.scene": getattr(args, "scene", None),
            "camera.sim.trajectory": getattr(args, "trajectory", None),
        }
    if command != CALIBRATE_COMMAND:
        return {}
    out: dict[str, Any] = {"camera.sim.click_noise_px": getattr(args, "click_noise_px", None)}
    scene = getattr(args, "from_sim", None)
    if scene is not None:
        out.update(
            {
                "session.camera": "sim",
                "camera.sim.scene": scene,
                "camera.sim.reference_clicks": True,
            }
        )
    return out
