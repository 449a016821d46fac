"""WatchPose Edge: the public plugin API.

What a plugin (camera, tracker, sink, estimator, motion source, command) may import from
the host is listed in :data:`__all__` below, plus the wings a tracker or sink builds on:
:mod:`edge.geometry` (rotations, poses), :mod:`edge.markers` (rigs, pose solving, corner
refinement, rig tracking), :mod:`edge.dataset` (the dataset format) and
:mod:`edge.localization` (the ONNX pose-model contract, registry and error figures an
estimator builds on). These names are
stable; every other ``edge.*`` module is internal and may change (a test walks the imports
of the plugins, the examples and the firmware bridge and fails on any other).

The wings of the package, in the order of the pipeline::

    edge/host/        hook specifications, plugin host, config, frame loop (knows no wing)
    edge/markers/     rigs, square and rig pose, corner refinement, rig tracking
    edge/collection/  the paper's method: virtual balls, gates, blur, motion, navigation,
                      AR overlay, object calibration, the per-frame collection processor
    edge/dataset/     the on-disk dataset format and its reader
    edge/localization/  pose models: ONNX contract, registry, errors, the live processor
    edge/pipeline/    the new-object run: its resumable state file, the collection's goal
                      sink, the report (``watchpose new-object`` runs the stages)
    edge/cli/         the ``watchpose`` command line, which wires the wings together

Conventions (frames, units, the 7-D pose) are in :mod:`edge.types`.
"""

import importlib.metadata

from edge.camera_store import load_camera_intrinsics, save_camera_intrinsics
from edge.errors import (
    CameraError,
    ConfigError,
    InputError,
    MotionSourceError,
    PluginNotFound,
    SessionAbort,
    WatchPoseError,
)
from edge.files import check_creatable, check_writable, read_json
from edge.host.control import COMMANDS, Ack, Command, CommandRefused
from edge.host.hookspecs import PluginContext, Registration, Subcommands, hookimpl
from edge.host.interfaces import (
    Camera,
    KnowsItsMarker,
    MarkerFamily,
    MotionSource,
    PoseEstimator,
    ReferencePointSource,
    Sink,
    Tracker,
)
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import (
    Alert,
    CameraPose,
    Frame,
    ImuSample,
    Intrinsics,
    MarkerObservation,
    NavigationHint,
    ObjectInfo,
    PoseEstimate,
    RigPose,
    Sample,
    Tracking,
)

__version__ = importlib.metadata.version("watchpose")  # pyproject.toml's, as installed

__all__ = [
    "COMMANDS",
    "Ack",
    "Alert",
    "Camera",
    "CameraError",
    "CameraPose",
    "Command",
    "CommandRefused",
    "ConfigError",
    "Frame",
    "FrameResult",
    "ImuSample",
    "InputError",
    "Intrinsics",
    "KnowsItsMarker",
    "MarkerFamily",
    "MarkerObservation",
    "MotionSource",
    "MotionSourceError",
    "NavigationHint",
    "ObjectInfo",
    "PluginContext",
    "PluginNotFound",
    "PoseEstimate",
    "PoseEstimator",
    "ReferencePointSource",
    "Registration",
    "RigPose",
    "Sample",
    "SessionAbort",
    "SessionInfo",
    "SessionSummary",
    "Sink",
    "Subcommands",
    "Tracker",
    "Tracking",
    "WatchPoseError",
    "__version__",
    "check_creatable",
    "check_writable",
    "hookimpl",
    "load_camera_intrinsics",
    "read_json",
    "save_camera_intrinsics",
]
