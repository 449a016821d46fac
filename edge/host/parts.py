"""Building a session's parts from the config: every plugin name and option is checked
before any device opens, so a typo fails at once with one line."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edge.errors import ConfigError
from edge.host.config import Config
from edge.host.hookspecs import PluginContext
from edge.host.interfaces import Camera, ImuSink, KnowsItsMarker, MotionSource, Sink, Tracker
from edge.host.motion_feed import MotionTap
from edge.host.registry import PluginHost, validate_options
from edge.rig import Rig
from edge.types import ImuSample, Intrinsics


@dataclass
class SessionParts:
    """Everything a session runs, built and validated before any device opens.

    ``rig`` is the ``session.rig`` file when one is given (else the tracker's own);
    ``ctx.intrinsics`` the ``session.intrinsics`` file (else the camera's). ``notes``
    are what was chosen for the user (the tracker of the camera's marker, the dataset
    sink of ``--out``): the session logs them once every part has opened, so that a
    refusal is the only line a person sees.
    """

    camera_name: str
    camera: Camera
    tracker_name: str
    tracker: Tracker | None
    sinks: dict[str, Sink]
    rig: Rig | None
    ctx: PluginContext
    motion_source_name: str = ""
    motion_source: MotionSource | None = None
    notes: list[str] = field(default_factory=list)


def check_names(host: PluginHost, config: Config) -> None:
    """Every plugin the session names exists and its options fit its factory; every
    plugin table in the config belongs to an installed plugin and its keys fit that
    plugin's factory (a typo in a table the session does not use is still a typo)."""
    s = config.session
    names = [("camera", s.camera)]
    if s.tracker:
        names.append(("tracker", s.tracker))
    names += [("sink", n) for n in s.sinks]
    if s.motion_source:
        names.append(("motion_source", s.motion_source))
    for kind, name in names:  # fail fast, one clear line for the first problem
        validate_options(
            kind, name, host.registration(kind, name).factory, config.options(kind, name)
        )
    for kind, tables in config.plugin_options.items():
        installed = host.available(kind)
        for name, options in tables.items():
            if (kind, name) in names:
                continue
            if name not in installed:
                raise ConfigError(
                    f"config has options for {kind} '{name}', which is not installed; "
                    f"installed {kind}s: " + (", ".join(sorted(installed)) or "(none)")
                )
            validate_options(kind, name, installed[name].registration.factory, options)


def load_intrinsics(path: str) -> Intrinsics:
    """``session.intrinsics`` (``--intrinsics FILE``): JSON or OpenCV YAML; one
    :class:`ConfigError` naming the file when it is missing or malformed."""
    try:
        return Intrinsics.load(path)
    except ValueError as exc:
        raise ConfigError(f"--intrinsics: {exc}") from exc


def preferred_tracker(camera: object) -> str:
    """The tracker a camera that knows its marker asks for (:class:`KnowsItsMarker`),
    else ""."""
    if isinstance(camera, KnowsItsMarker):
        return str(camera.preferred_tracker or "")
    return ""


def build_parts(host: PluginHost, config: Config, *, need_tracker: bool = False) -> SessionParts:
    """Resolve and construct the camera, tracker, sinks and motion source named in the
    config (nothing is opened yet). When a sink has ``on_imu``, the motion source is
    wrapped in a :class:`edge.host.motion_feed.MotionTap` that hands it every sample.

    With ``need_tracker`` a config that names no tracker takes the camera's
    :func:`preferred_tracker` (written into ``config.session.tracker``); a camera that
    does not know its marker is then one :class:`ConfigError` asking for ``--tracker``."""
    check_names(host, config)
    s = config.session
    rig = Rig.load(s.rig) if s.rig else None
    intrinsics = load_intrinsics(s.intrinsics) if s.intrinsics else None
    out_dir = Path(s.out) if s.out else None
    ctx = PluginContext(
        host=host, config=config.to_dict(), rig=rig, out_dir=out_dir, intrinsics=intrinsics
    )
    camera: Camera = host.create("camera", s.camera, ctx, config.options("camera", s.camera))
    notes: list[str] = []
    if need_tracker and not s.tracker:
        s.tracker = _pick_tracker(host, config, camera)
        ctx.config = config.to_dict()
        notes.append(
            f"no --tracker given: camera '{s.camera}' sees a marker for '{s.tracker}'; using it"
        )
    tracker: Tracker | None = (
        host.create("tracker", s.tracker, ctx, config.options("tracker", s.tracker))
        if s.tracker
        else None
    )
    sinks: dict[str, Sink] = {
        n: host.create("sink", n, ctx, config.options("sink", n)) for n in s.sinks
    }
    motion_source: MotionSource | None = None
    if s.motion_source:
        ctx.camera = camera  # e.g. sim-imu follows the sim camera's own trajectory
        motion_source = host.create(
            "motion_source", s.motion_source, ctx, config.options("motion_source", s.motion_source)
        )
        taps: list[tuple[str, Callable[[ImuSample], Any]]] = []
        for n, sink in sinks.items():
            if isinstance(sink, ImuSink):
                taps.append((n, sink.on_imu))
        if taps:  # sinks that record IMU samples (a recorder) see what the monitor sees
            motion_source = MotionTap(motion_source, taps)
    return SessionParts(
        s.camera,
        camera,
        s.tracker,
        tracker,
        sinks,
        rig,
        ctx,
        motion_source_name=s.motion_source,
        motion_source=motion_source,
        notes=notes,
    )


def _pick_tracker(host: PluginHost, config: Config, camera: Camera) -> str:
    """The tracker for a session that names none: the camera's own choice, checked like a
    named one; else one ConfigError asking for ``--tracker``."""
    s = config.session
    installed = ", ".join(sorted(host.available("tracker"))) or "(none installed)"
    name = preferred_tracker(camera)
    if not name:
        raise ConfigError(
            f"no tracker: give --tracker NAME (installed: {installed}); camera "
            f"'{s.camera}' does not say which marker it sees"
        )
    if name not in host.available("tracker"):
        raise ConfigError(
            f"camera '{s.camera}' sees a marker for tracker '{name}', which is not installed; "
            f"give --tracker NAME (installed: {installed})"
        )
    validate_options(
        "tracker", name, host.registration("tracker", name).factory, config.options("tracker", name)
    )
    return name
