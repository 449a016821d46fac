"""Hook specifications of WatchPose Edge: the whole plugin surface, one place.

A plugin is any module or object with functions named like the hooks below and marked
with :data:`hookimpl`. Plugins are found through the ``watchpose`` entry-point group;
the built-in plugins in ``plugins/`` register through the same group, so the host never
imports one of them by name.

Two kinds of hook:

* **Registration hooks** (``watchpose_register_*``) are called once when the plugin
  manager starts. Those of the five kinds (cameras, trackers, sinks, estimators, motion
  sources) return a list of :class:`Registration` (name, factory, summary);
  ``watchpose_register_marker_families`` returns :class:`~edge.host.interfaces.MarkerFamily`
  objects and ``watchpose_register_commands`` adds sub-commands to the
  :class:`Subcommands` it is given (and returns None). A factory is called as
  ``factory(ctx, **options)`` where ``ctx`` is
  the :class:`PluginContext` of the session and ``options`` come from the
  ``[camera.NAME]`` / ``[tracker.NAME]`` / ``[sink.NAME]`` … table of the config; the
  factory's keyword parameters (with type annotations and defaults) *are* its config
  schema, so a wrong key or type is reported before the session starts.
* **Event hooks** (``watchpose_session_*``, ``watchpose_frame_tracked`` …) are fired by
  the frame loop. They run on the processing thread: keep them cheap. A plugin whose
  event hook raises is logged by name and, after repeated failures, disabled for the
  rest of the session; the session goes on.

The objects that factories return follow the protocols in :mod:`edge.host.interfaces`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import pluggy

if TYPE_CHECKING:
    import argparse

    from edge.host.control import ControlChannel
    from edge.host.interfaces import Camera, MarkerFamily
    from edge.host.session_info import SessionInfo, SessionSummary
    from edge.rig import Rig
    from edge.types import Alert, Frame, Intrinsics, NavigationHint, Sample, Tracking

PROJECT = "watchpose"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@dataclass(frozen=True)
class Registration:
    """One thing a plugin provides: ``factory(ctx, **options)`` builds it."""

    name: str
    factory: Callable[..., Any]
    summary: str = ""


class Subcommands(Protocol):
    """The ``watchpose`` command line's table of sub-commands, as
    :func:`watchpose_register_commands` gets it (argparse's sub-parsers action, whose class
    is private): ``add_parser`` takes argparse's arguments and returns the new
    sub-command's :class:`argparse.ArgumentParser`."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser: ...


class Host(Protocol):
    """What a factory may ask of the plugin host (:class:`edge.host.registry.PluginHost`
    follows it): build another plugin, look one up, find a marker family, fire a hook."""

    def create(
        self, kind: str, name: str, ctx: PluginContext, options: dict[str, Any] | None = None
    ) -> Any: ...

    def registration(self, kind: str, name: str) -> Registration: ...

    def marker_family(self, family: str) -> Any: ...

    def fire(self, hook_name: str, **kwargs: Any) -> None: ...


@dataclass
class PluginContext:
    """What a factory may use: the effective config, the rig, the output folder, the host;
    ``camera`` is the session's camera object (set before the motion source is built, so
    e.g. a simulated IMU can follow the simulated camera's trajectory; not opened yet);
    ``control`` is the running session's command channel
    (:class:`edge.host.control.ControlChannel`: pause, stop, set λ …), set by the
    :class:`edge.host.loop.Session` built on these parts, before its sinks open — a live
    view or a remote control submits commands through it; None outside a session."""

    host: Host
    config: dict[str, Any] = field(default_factory=dict)
    rig: Rig | None = None
    out_dir: Path | None = None
    intrinsics: Intrinsics | None = None
    camera: Camera | None = None
    control: ControlChannel | None = None


# --- registration hooks -------------------------------------------------------------


@hookspec
def watchpose_register_cameras() -> list[Registration]:
    """Camera backends this plugin provides.

    Each factory returns an :class:`edge.host.interfaces.Camera`. Used by ``--camera NAME``.
    """


@hookspec
def watchpose_register_trackers() -> list[Registration]:
    """Marker trackers this plugin provides.

    Each factory returns an :class:`edge.host.interfaces.Tracker` that turns a frame into
    marker observations and, given a rig, the rig pose ``T_cam←MCS``.
    """


@hookspec
def watchpose_register_sinks() -> list[Registration]:
    """Sinks this plugin provides (dataset writer, recorder, live view, exporter …).

    Each factory returns an :class:`edge.host.interfaces.Sink`. Sinks run on their own threads
    behind bounded queues, so a slow sink never stalls tracking.
    """


@hookspec
def watchpose_register_estimators() -> list[Registration]:
    """Image-only pose estimators (for example an ONNX PoseNet).

    Each factory returns an :class:`edge.host.interfaces.PoseEstimator`.
    """


@hookspec
def watchpose_register_motion_sources() -> list[Registration]:
    """Motion sources (IMU, gimbal) that feed the motion monitor.

    Each factory returns an :class:`edge.host.interfaces.MotionSource`.
    """


@hookspec
def watchpose_register_marker_families() -> list[MarkerFamily]:
    """Marker families (ArUco, nested ArUco, AprilTag, ARToolKit patterns …).

    A family draws the printable artwork of a rig element; the simulator and
    ``watchpose marker make`` find artwork through this hook and never import a tracker.
    """


@hookspec
def watchpose_register_commands(subparsers: Subcommands) -> None:
    """Add sub-commands to the ``watchpose`` CLI (like datasette's ``register_commands``).

    Call ``subparsers.add_parser(...)`` and ``set_defaults(func=callable)``; the callable
    gets the parsed ``argparse.Namespace`` and returns the exit code.
    """


# --- event hooks, fired by the frame loop -------------------------------------------


@hookspec
def watchpose_session_started(info: SessionInfo) -> None:
    """A session has opened its camera, trackers and sinks and is about to read frames."""


@hookspec
def watchpose_frame_tracked(frame: Frame, tracking: Tracking) -> None:
    """A frame went through the tracker. Called for every processed frame: keep it cheap."""


@hookspec
def watchpose_sample_accepted(sample: Sample) -> None:
    """A frame passed every gate and is being written as a training sample."""


@hookspec
def watchpose_warning_raised(alert: Alert) -> None:
    """Something the operator should know (moving too fast, tracking lost, disk low …)."""


@hookspec
def watchpose_navigation_updated(hint: NavigationHint) -> None:
    """The live view's hint of where to go next changed.

    Published as data so that a guided operator (the simulator's, or a robot) can follow.
    """


@hookspec
def watchpose_session_stopped(summary: SessionSummary) -> None:
    """The session has ended (end of stream, limit reached, Ctrl-C or error)."""


# --- command-line hooks: a plugin's flags on an existing sub-command --------------------


@hookspec
def watchpose_add_arguments(command: str, parser: argparse.ArgumentParser) -> None:
    """Add this plugin's flags to an existing sub-command (its options belong to it, not to
    the host).

    Called once for every sub-command of the ``watchpose`` CLI — the host's and those
    plugins register — after all are built. ``command`` is the sub-command as typed
    (``"collect"``, ``"calibrate-object"``, ``"config show"``, ``"sim render"`` …);
    ``parser`` its :class:`argparse.ArgumentParser`. Put the flags in an argument group
    named after the plugin, give them ``default=None`` (so that "not given" can be told
    apart) and turn them into config keys in :func:`watchpose_config_overrides`. A flag
    that collides with one the command already has makes argparse raise; the host logs
    that as this plugin's failure and the command goes on without the flag.
    """


@hookspec
def watchpose_config_overrides(command: str, args: argparse.Namespace) -> dict[str, Any]:
    """Config overrides from the flags this plugin added to ``command``.

    ``args`` is the parsed command line. Return dotted config keys and their values for
    the flags that were given, e.g. ``{"camera.sim.scene": "narrow-bay"}`` (``None``
    values are skipped; return ``{}`` for another command). They apply like the
    command's own flags: over the config file and ``--set``. Two plugins giving one key
    different values is a :class:`edge.errors.ConfigError` naming both.
    """
