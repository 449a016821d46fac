"""Reading and writing the project's small JSON files with one clear error naming the
file (atomically where a kill must never leave half a file)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edge.errors import ConfigError, WatchPoseError


def read_json(path: str | Path, what: str, error: type[WatchPoseError] = ConfigError) -> Any:
    """Parse ``path`` as JSON; an unreadable file or bad JSON raises ``error`` as
    ``"<what> <path>: cannot read: …"`` or ``"<what> <path>: not valid JSON: …"``."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise error(f"{what} {path}: cannot read: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{what} {path}: not valid JSON: {exc}") from exc


def check_writable(path: str | Path, what: str) -> None:
    """Fail early (before a session runs) when ``path`` could not be written: its folder
    does not exist or is not a folder, or ``path`` is a folder."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path}: is a folder, expected a file name")
    folder = path.parent
    if not folder.is_dir():
        raise ConfigError(f"{what} {path}: no folder {folder}")


def check_creatable(path: str | Path, what: str, folder: bool = False) -> None:
    """Like :func:`check_writable` for a file (or with ``folder`` a folder) whose missing
    folders will be created: the nearest existing path above it must be a folder."""
    path = Path(path)
    if not folder and path.is_dir():
        raise ConfigError(f"{what} {path}: is a folder, expected a file name")
    if folder and path.exists() and not path.is_dir():
        raise ConfigError(f"{what} {path}: is a file, expected a folder")
    above = next(p for p in path.absolute().parents if p.exists())
    if not above.is_dir():
        raise ConfigError(f"{what} {path}: cannot create it, {above} is a file")


def write_json(path: str | Path, data: Any, what: str, default: Callable[[Any], Any] = str) -> None:
    """``data`` as indented JSON ending in a newline (``default`` turns what JSON does not
    know into something it does); an unwritable ``path`` raises one :class:`ConfigError`
    naming ``what`` and the file."""
    text = json.dumps(data, indent=2, default=default) + "\n"
    try:
        Path(path).write_text(text)
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot write: {exc.strerror or exc}") from exc


def write_json_atomic(path: str | Path, data: Any) -> None:
    """``path`` ← ``data`` as JSON through a temp file in the same folder, fsync, rename:
    a reader (or a run killed with ``kill -9`` mid-write) sees the old file or the new
    one, never half of one."""
    path = Path(path)
    tmp = path.with_name(f".tmp-{path.name}")
    with open(tmp, "w") as fh:
        fh.write(json.dumps(data, indent=2, allow_nan=False) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
