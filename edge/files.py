"""Reading the project's small JSON files with one clear error naming the file."""

from __future__ import annotations

import json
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
