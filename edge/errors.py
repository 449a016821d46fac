"""Errors the host reports to a person: each names the problem in one line."""

from __future__ import annotations


class WatchPoseError(Exception):
    """Base class; ``str(err)`` is the one line shown to the user."""


class ConfigError(WatchPoseError):
    """A config key, value or plugin name is wrong. The CLI exits with code 2."""


class PluginNotFound(ConfigError):
    """A named plugin (camera, tracker, sink …) is not installed or not allowed to load."""


class CameraError(WatchPoseError):
    """The camera failed: unplugged, unreadable file, corrupt stream."""


class SessionAbort(WatchPoseError):
    """Raised by a sink or processor to end the session cleanly (disk full, …).

    The loop stops reading, flushes every sink and reports this message as the end reason.
    """


class InputError(WatchPoseError):
    """Bad input data (corrupt image, malformed file, wrong model inputs)."""


class MotionSourceError(WatchPoseError):
    """A motion source (IMU, gimbal) failed: unplugged port, device gone, bad protocol.

    The session goes on without it (motion is then estimated from the tracked poses)."""
