"""Config values checked against type annotations: the one rule for the host's config
tables (:mod:`edge.host.config`, their dataclass fields) and for the plugins' tables
(:mod:`edge.host.registry`, their factories' keyword parameters), and the kinds of plugin
table (``[camera.NAME]``, ``[tracker.NAME]`` …)."""

from __future__ import annotations

import inspect
import types
import typing
from pathlib import Path
from typing import Any

from edge.errors import ConfigError

# The plugin kinds: one registration hook each (edge.host.registry), one config table each.
KINDS = ("camera", "tracker", "sink", "estimator", "motion_source")


def coerce(value: Any, annotation: Any, where: str) -> Any:
    """Check ``value`` against a type annotation; convert the safe cases (int → float,
    str → Path). Raises :class:`ConfigError` naming ``where`` otherwise."""
    if annotation is inspect.Parameter.empty or annotation is Any:
        return value
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arm in typing.get_args(annotation):
            if arm is type(None):
                if value is None:
                    return None
                continue
            try:
                return coerce(value, arm, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is typing.Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed:
            raise ConfigError(
                f"{where}: {value!r} is not one of " + ", ".join(repr(a) for a in allowed)
            )
        return value
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__} {value!r}")
        args = typing.get_args(annotation)
        item = args[0] if args else Any
        items = [coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    if annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
    if annotation is Path:
        if isinstance(value, str | Path):
            return Path(value)
        raise ConfigError(f"{where}: expected a path, got {type(value).__name__} {value!r}")
    return value
