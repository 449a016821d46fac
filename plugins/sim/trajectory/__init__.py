"""Handheld camera trajectories of the simulator (issue 3), one module per kind.

* :mod:`.base` — what they share: :class:`SceneLayout`, the :class:`Trajectory` protocol,
  :class:`Kinematics`, the human-like motion (:class:`HumanMotion`: minimum-jerk moves,
  tremor, jitter, swings; frames and units in its docstring) and the continuous kinds' base;
* :mod:`.traditional` — :class:`TraditionalCapture`, the paper's baseline video;
* :mod:`.guided` — :class:`GuidedOperator`, who follows the live view's hints;
* :mod:`.random_views` — :class:`RandomViews`, the paper's static test views;
* :mod:`.scripted` — :class:`ScriptedPath` through waypoints;
* :mod:`.factory` — :func:`make_trajectory`, a trajectory by kind name.

Every name below is importable from ``plugins.sim.trajectory`` itself.
"""

from plugins.sim.trajectory.base import (
    POS_STEP_S,
    ROT_STEP_S,
    HandheldTrajectory,
    HumanMotion,
    Kinematics,
    SceneLayout,
    Trajectory,
    kinematics_by_differences,
    look_at_fast,
    minimum_jerk,
    t_ns_of,
)
from plugins.sim.trajectory.factory import TRAJECTORY_KINDS, make_trajectory
from plugins.sim.trajectory.guided import MARKER_AIM_CONE_RAD, GuidedOperator
from plugins.sim.trajectory.random_views import RandomViews
from plugins.sim.trajectory.scripted import ScriptedPath, Waypoint, load_waypoints, parse_waypoints
from plugins.sim.trajectory.traditional import TraditionalCapture

__all__ = [
    "MARKER_AIM_CONE_RAD",
    "POS_STEP_S",
    "ROT_STEP_S",
    "TRAJECTORY_KINDS",
    "GuidedOperator",
    "HandheldTrajectory",
    "HumanMotion",
    "Kinematics",
    "RandomViews",
    "SceneLayout",
    "ScriptedPath",
    "TraditionalCapture",
    "Trajectory",
    "Waypoint",
    "kinematics_by_differences",
    "load_waypoints",
    "look_at_fast",
    "make_trajectory",
    "minimum_jerk",
    "parse_waypoints",
    "t_ns_of",
]
