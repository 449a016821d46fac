"""What every writer of an existing dataset shares: the writer lock (the one a collection
session holds) and the manifest's atomic write. The dataset tools (:mod:`~.tools`) and the
label sets (:mod:`~.labels`) both use them, and neither imports the other for it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from edge.dataset.format import LOCK_NAME, MANIFEST_NAME
from edge.errors import ConfigError
from edge.files import write_bytes_atomic


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold the dataset's writer lock; :class:`ConfigError` if a session holds it."""
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise ConfigError(f"{root} is being written by a session; try again after it") from exc
        yield
    finally:
        os.close(fd)


def write_manifest(root: Path, manifest: dict[str, Any], fsync: bool = True) -> None:
    """``root/manifest.json`` ← ``manifest``, atomically (:mod:`edge.files`)."""
    data = (json.dumps(manifest, indent=2, allow_nan=False) + "\n").encode()
    write_bytes_atomic(root / MANIFEST_NAME, data, fsync=fsync)
