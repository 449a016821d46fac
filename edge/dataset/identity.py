"""The object id every dataset records (``manifest["object_id"]``), and the frames its
poses are in.

The object id names the industrial object a dataset was collected around; the model
registry keys on it and ``dataset merge`` refuses to mix objects. The writer resolves it
once per session, first match wins:

1. ``[collect] object_id`` (``--set collect.object_id=pump-101``);
2. an ``object_id`` key in the object calibration JSON (if the user added one);
3. the camera's ``scene`` option when the session's config sets it (the simulator's
   scene name, e.g. ``pump-room``; a scene file gives its stem; a plugin default is not
   in the config and does not count);
4. ``"unnamed"`` (``watchpose dataset check`` reports it).

Ids are 1–64 characters of ``A–Z a–z 0–9 . _ -`` (they become file and registry names).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from edge.errors import ConfigError, InputError

UNNAMED = "unnamed"
_ID = re.compile(r"^[A-Za-z0-9._-]{1,64}$")


def check_object_id(value: str, where: str = "collect.object_id") -> str:
    """``value`` if it is a valid object id, else :class:`ConfigError` naming ``where``."""
    if not isinstance(value, str) or not _ID.match(value):
        raise ConfigError(
            f"{where} must be 1-64 characters of letters, digits, '.', '_' or '-', got {value!r}"
        )
    return value


def resolve_object_id(
    config: dict[str, Any] | None,
    calibration: dict[str, Any] | None = None,
    camera: str | None = None,
) -> str:
    """The object id of a session (rules in the module doc). ``config`` is the session's
    config as a dict (``Config.to_dict()``), ``camera`` the camera plugin's name."""
    config = config or {}
    explicit = (config.get("collect") or {}).get("object_id") or ""
    if explicit:
        return check_object_id(str(explicit))
    if calibration and calibration.get("object_id"):
        return check_object_id(str(calibration["object_id"]), "object calibration object_id")
    scene = ((config.get("camera") or {}).get(camera or "") or {}).get("scene") or ""
    if scene:
        name = Path(str(scene)).stem if str(scene).endswith(".toml") else str(scene)
        if _ID.match(name):
            return name
    return UNNAMED


def frame_to_mcs(manifest: dict[str, Any], pose_frame: str) -> tuple[np.ndarray, np.ndarray]:
    """``T_MCS←frame`` ``(R, t)`` (metres) of a sample's ``pose_frame``: identity for
    ``"mcs"``, the manifest's object calibration (``R_mcs_object``, ``t_mcs_object``)
    for ``"object"``. :class:`InputError` when the calibration is missing or malformed."""
    if pose_frame == "mcs":
        return np.eye(3), np.zeros(3)
    if pose_frame != "object":
        raise InputError(f"unknown pose_frame {pose_frame!r} (expected 'mcs' or 'object')")
    cal: Any = manifest.get("object_calibration")
    try:
        R = np.asarray(cal["R_mcs_object"], dtype=np.float64).reshape(3, 3)
        t = np.asarray(cal["t_mcs_object"], dtype=np.float64).reshape(3)
    except (TypeError, KeyError, ValueError) as exc:
        raise InputError(
            "object-frame poses need the manifest's object_calibration with R_mcs_object and "
            f"t_mcs_object: {exc}"
        ) from exc
    return R, t


def ball_centre(manifest: dict[str, Any], pose_frame: str) -> np.ndarray:
    """The virtual balls' centre in ``pose_frame`` (metres): the object calibration's ball
    centre for object-frame poses, ``gates.ball_centre_m`` (default origin) for MCS ones."""
    if pose_frame == "object":
        R, t = frame_to_mcs(manifest, "object")
        cal = manifest["object_calibration"]
        c = np.asarray(cal.get("ball_centre_mcs", t), dtype=np.float64).reshape(3)
        return np.asarray(R.T @ (c - t))
    gates = manifest.get("gates") or {}
    return np.asarray(gates.get("ball_centre_m", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3)
