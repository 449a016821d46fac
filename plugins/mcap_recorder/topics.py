"""What a WatchPose MCAP recording holds: topics, message schemas, encodings.

Foxglove's own schemas (protobuf, from the ``foxglove-schemas-protobuf`` package) where
one exists, so a recording opens in Foxglove as it is; this project's JSON schemas for
the rest (IMU, per-frame decisions, samples, gaps, the summary).

=========================  ===========================  =========================================
topic                      schema (encoding)            what
=========================  ===========================  =========================================
``/camera/image``          foxglove.CompressedImage     every recorded frame, ``jpeg`` or ``png``
                           (protobuf)                   (lossless: replays bit-exactly)
``/camera/calibration``    foxglove.CameraCalibration   the intrinsics, at the first frame and
                           (protobuf)                   whenever they change
``/camera/pose``           foxglove.PoseInFrame         the tracked camera pose in the MCS
                           (protobuf)                   (frame ``mcs``; position = −Rᵀt, m)
``/tf``                    foxglove.FrameTransform      the same as a transform ``mcs`` → ``camera``
``/watchpose/frame``       watchpose.Frame (JSON)       per frame, written just before its
                                                        image: index, ``t_ns`` (the camera's
                                                        clock), exposure, source, the gate
                                                        decision (kept / rejected reason),
                                                        metrics; ``intrinsics`` when they change
``/watchpose/sample``      watchpose.Sample (JSON)      a kept sample: pose (m, w-first quaternion),
                                                        pose frame, shell, viewpoint, quality
``/watchpose/sample_pose`` foxglove.PoseInFrame         the kept sample's pose (frame ``mcs`` or
                           (protobuf)                   ``object``)
``/imu``                   watchpose.Imu (JSON)         every IMU sample: ``t_ns``, gyro (rad/s),
                                                        accel (m/s²), camera frame
``/watchpose/alert``       foxglove.Log (protobuf)      warnings (too fast, tracking lost …)
``/watchpose/gap``         watchpose.Gap (JSON)         frames the recorder did not get
``/watchpose/summary``     watchpose.Summary (JSON)     the session summary, last
=========================  ===========================  =========================================

Message log times are Unix ns: the recording's start (wall clock) plus the camera clock's
time since its first stamp, so Foxglove shows the session's own timing; the exact
camera-clock stamps are the ``t_ns`` fields. The session (id, camera, tracker, config,
rig) is the ``watchpose.session`` metadata record.
"""

from __future__ import annotations

import json
from typing import Any

IMAGE = "/camera/image"
CALIBRATION = "/camera/calibration"
POSE = "/camera/pose"
TF = "/tf"
FRAME = "/watchpose/frame"
SAMPLE = "/watchpose/sample"
SAMPLE_POSE = "/watchpose/sample_pose"
IMU = "/imu"
ALERT = "/watchpose/alert"
GAP = "/watchpose/gap"
SUMMARY = "/watchpose/summary"
SESSION_METADATA = "watchpose.session"

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}

JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "watchpose.Frame": {
        "title": "watchpose.Frame",
        "description": "One processed frame: stamps and the collection's decision",
        "type": "object",
        "properties": {
            "index": {"type": "integer", "description": "camera frame index"},
            "t_ns": {"type": "integer", "description": "mid-exposure, camera clock, ns"},
            "exposure_s": {"type": ["number", "null"]},
            "source": {"type": "string"},
            "tracked": {"type": "boolean"},
            "kept": {"type": "boolean", "description": "passed every gate"},
            "rejected": {"type": ["string", "null"], "description": "first gate that refused"},
            "metrics": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
            "intrinsics": {"type": "object", "description": "edge.types.Intrinsics.to_dict()"},
        },
        "required": ["index", "t_ns"],
    },
    "watchpose.Sample": {
        "title": "watchpose.Sample",
        "description": "A kept training sample (camera pose: x = −Rᵀt in m, q w-first of Rᵀ)",
        "type": "object",
        "properties": {
            "frame_index": {"type": "integer"},
            "t_ns": {"type": "integer"},
            "position_m": _VEC3,
            "quaternion_wxyz": {"type": "array", "items": {"type": "number"}},
            "pose_frame": {"type": "string"},
            "shell_m": {"type": ["number", "null"]},
            "viewpoint": {"type": ["array", "null"], "items": {"type": "number"}},
            "blur": {"type": ["number", "null"]},
            "reprojection_error": {"type": ["number", "null"]},
            "reliability": {"type": ["number", "null"]},
            "tracker": {"type": "string"},
            "elements": {"type": "array", "items": {"type": "string"}},
            "motion": {"type": "object"},
        },
        "required": ["frame_index", "t_ns", "position_m", "quaternion_wxyz"],
    },
    "watchpose.Imu": {
        "title": "watchpose.Imu",
        "description": "One IMU sample in the camera frame (x right, y down, z forward)",
        "type": "object",
        "properties": {
            "t_ns": {"type": "integer", "description": "the source's clock, ns"},
            "gyro": {**_VEC3, "description": "rad/s"},
            "accel": {**_VEC3, "description": "specific force, m/s²"},
            "source": {"type": "string"},
        },
        "required": ["t_ns", "gyro", "accel"],
    },
    "watchpose.Gap": {
        "title": "watchpose.Gap",
        "description": "Frames between two recorded ones that the recording does not have",
        "type": "object",
        "properties": {
            "after_index": {"type": "integer"},
            "next_index": {"type": "integer"},
            "missing": {"type": "integer"},
        },
        "required": ["after_index", "next_index", "missing"],
    },
    "watchpose.Summary": {
        "title": "watchpose.Summary",
        "description": "The session summary (edge.SessionSummary.to_dict()) and the recorder's",
        "type": "object",
    },
}

JSON_TOPICS = {
    FRAME: "watchpose.Frame",
    SAMPLE: "watchpose.Sample",
    IMU: "watchpose.Imu",
    GAP: "watchpose.Gap",
    SUMMARY: "watchpose.Summary",
}


def schema_bytes(name: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[name]).encode("utf-8")
