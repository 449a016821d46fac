"""Intrinsics stored per camera, so a calibrated camera is picked up when it opens.

``watchpose calibrate-camera`` saves the intrinsics of a camera under a *camera key*
that names that physical camera: its USB serial number where it has one
(``usb-046d-0825-1A2B3C4D``), else its USB port path (``usb-046d-0825-port-1-2``, which
stays the same while it is plugged into the same port), an OAK's device id
(``oak-18443010D1AE5F0E00``), or a name of the user's choosing. Camera plugins call
:func:`load_camera_intrinsics` with their key when they open.

The store is a folder of ``<key>.json`` files in :meth:`edge.Intrinsics.to_dict` format
plus ``"camera_key"``, ``"rms_px"`` and ``"calibrated"`` (ISO date); it is
``$WATCHPOSE_CAMERAS`` if set, else ``$XDG_CONFIG_HOME/watchpose/cameras`` (by default
``~/.config/watchpose/cameras``).
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

from edge.errors import ConfigError
from edge.types import Intrinsics


def camera_store_dir() -> Path:
    """The folder the per-camera intrinsics live in (see the module docstring)."""
    env = os.environ.get("WATCHPOSE_CAMERAS")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "watchpose" / "cameras"


def safe_key(key: str) -> str:
    """``key`` as a file name: letters, digits, ``.``, ``_`` and ``-`` only."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", str(key)).strip("._")
    if not out:
        raise ConfigError(f"camera key {key!r} has no usable characters")
    return out


def camera_intrinsics_path(key: str) -> Path:
    return camera_store_dir() / f"{safe_key(key)}.json"


def load_camera_intrinsics(key: str, size: tuple[int, int] | None = None) -> Intrinsics | None:
    """The stored intrinsics of camera ``key`` (scaled to ``size`` = (width, height) when
    given and different, which is exact only for the same aspect ratio and sensor crop),
    or None when that camera was never calibrated. A malformed file raises one
    :class:`ConfigError` naming it."""
    path = camera_intrinsics_path(key)
    if not path.exists():
        return None
    try:
        intr = Intrinsics.load(path)
    except ValueError as exc:
        raise ConfigError(f"stored intrinsics {path}: {exc}") from None
    if size is not None and tuple(size) != intr.size:
        w, h = size
        if abs(w / h - intr.width / intr.height) > 1e-3:
            raise ConfigError(
                f"stored intrinsics {path} are for {intr.width}x{intr.height}, the camera "
                f"delivers {w}x{h} (another aspect ratio): calibrate at this size"
            )
        intr = intr.scaled(w, h)
    return intr


def save_camera_intrinsics(key: str, intr: Intrinsics, **extra: Any) -> Path:
    """Store ``intr`` for camera ``key`` (``extra``: e.g. ``rms_px``); returns the path."""
    path = camera_intrinsics_path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {**intr.to_dict(), "camera_key": key, "calibrated": time.strftime("%Y-%m-%d"), **extra}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)
    return path
