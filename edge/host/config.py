"""Configuration: a TOML file plus command-line overrides, validated before anything starts.

Layout of the file (every table optional)::

    [session]                 # the frame loop: see SessionConfig
    camera = "sim"
    tracker = "aruco"
    [plugins]
    load = ["sim", "aruco"]   # allow-list of entry-point names (absent: load all)
    [camera.sim]              # options of the camera named "sim" (its factory's keywords)
    scene = "pump-room"
    [tracker.aruco]           # likewise for [sink.NAME], [estimator.NAME], [motion_source.NAME]
    [collect]                 # the collection session's settings (edge.collection.processor)

Tables are dataclasses: their fields are the valid keys and their annotations the types.
The host's own (``[session]``, ``[plugins]``) are known here; a wing's table is added by
its owner when the host starts (:func:`add_section`, called from
:func:`edge.cli.startup.register_config_sections`), never as a side effect of an import,
so what validates does not depend on what happens to be imported. A wrong key or value
raises one :class:`ConfigError` naming the key and what would be valid.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

from edge.errors import ConfigError
from edge.host.schema import KINDS, coerce

T = TypeVar("T")
SECTION_ATTR = "__config_section__"


def register_section(name: str) -> Callable[[type[T]], type[T]]:
    """Class decorator that names a dataclass the schema of config table ``[name]``. A
    marker only: it registers nothing; the table's owner registers the class when the
    host starts, with :func:`add_section`."""

    def deco(cls: type[T]) -> type[T]:
        setattr(cls, SECTION_ATTR, name)
        return cls

    return deco


def add_section(cls: type, name: str | None = None) -> None:
    """Make dataclass ``cls`` the schema of config table ``[name]`` (default: the name its
    :func:`register_section` marker gives). Called by the table's owner at host start-up;
    adding the same class again changes nothing, another class under a taken name is a
    ``ValueError``."""
    name = name or getattr(cls, SECTION_ATTR, None)
    if not name:
        raise ValueError(f"{cls.__name__}: no table name (give one, or mark the class)")
    if not dataclasses.is_dataclass(cls):
        raise ValueError(f"[{name}]: {cls.__name__} is not a dataclass")
    known = _SECTIONS.get(name)
    if known is not None and known is not cls:
        raise ValueError(
            f"[{name}] is {known.__qualname__}'s table already, not {cls.__qualname__}'s"
        )
    _SECTIONS[name] = cls


def sections() -> dict[str, type]:
    """The config tables known now (name → dataclass), the host's first."""
    return dict(_SECTIONS)


@register_section("session")
@dataclass
class SessionConfig:
    """The frame loop.

    ``queue_size`` bounds the capture→processing queue (frames); ``max_frames`` and
    ``duration_s`` end the session on their own (0 = no limit); ``rig`` and
    ``intrinsics`` are files overriding what the camera or tracker would use;
    ``motion_source`` names a motion source plugin (IMU: ``sim-imu``, ``wt901``; options
    in ``[motion_source.NAME]``) whose samples feed the motion monitor ("" = none).
    """

    camera: str = "sim"
    tracker: str = ""
    sinks: list[str] = field(default_factory=list)
    motion_source: str = ""
    rig: str = ""
    intrinsics: str = ""
    out: str = ""
    max_frames: int = 0
    duration_s: float = 0.0
    queue_size: int = 8
    sink_queue_size: int = 16
    status_interval_s: float = 2.0

    def validate(self) -> None:
        """Raise one :class:`ConfigError` naming the first bad value (and its flag)."""
        for key, flag in (("max_frames", "--max-frames"), ("duration_s", "--duration")):
            value = getattr(self, key)
            if not value >= 0:  # NaN too
                raise ConfigError(
                    f"session.{key} ({flag}) must be ≥ 0 (0 = no limit), got {value:g}"
                )
        for key in ("queue_size", "sink_queue_size"):
            if getattr(self, key) < 1:
                raise ConfigError(f"session.{key} must be ≥ 1, got {getattr(self, key)}")
        if not self.status_interval_s > 0:
            raise ConfigError(
                f"session.status_interval_s must be > 0, got {self.status_interval_s}"
            )


@register_section("plugins")
@dataclass
class PluginsConfig:
    """Which plugins load. ``load`` absent (None) loads every installed plugin."""

    load: list[str] | None = None


# The host's own tables; the wings' are added at start-up (add_section).
_SECTIONS: dict[str, type] = {"session": SessionConfig, "plugins": PluginsConfig}


@dataclass
class Config:
    """The effective configuration: validated host sections plus raw plugin tables."""

    sections: dict[str, Any]
    plugin_options: dict[str, dict[str, dict[str, Any]]]

    @property
    def session(self) -> SessionConfig:
        section: SessionConfig = self.sections["session"]
        return section

    def section(self, name: str) -> Any:
        if name not in self.sections:
            raise KeyError(
                f"no config table [{name}] in this config: it was loaded before its owner "
                "registered it (edge.cli.startup.register_config_sections() at start-up)"
            )
        return self.sections[name]

    def options(self, kind: str, name: str) -> dict[str, Any]:
        return dict(self.plugin_options.get(kind, {}).get(name, {}))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, value in self.sections.items():
            out[name] = {k: v for k, v in dataclasses.asdict(value).items() if v is not None}
        for kind, tables in self.plugin_options.items():
            if tables:
                out[kind] = {n: dict(t) for n, t in tables.items()}
        return out


def _section_from_dict(name: str, cls: type, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"[{name}] must be a table, got {type(raw).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in raw.items():
        if key not in fields:
            raise ConfigError(
                f"unknown key '{name}.{key}'; valid keys in [{name}]: " + ", ".join(sorted(fields))
            )
        values[key] = coerce(value, hints[key], f"{name}.{key}")
    obj = cls(**values)
    check = getattr(obj, "validate", None)
    if check is not None:
        check()
    return obj


def from_dict(raw: dict[str, Any]) -> Config:
    """Validate a parsed config (file + overrides merged)."""
    sections = {}
    plugin_options: dict[str, dict[str, dict[str, Any]]] = {k: {} for k in KINDS}
    for key in raw:
        if key not in _SECTIONS and key not in KINDS:
            valid = sorted([*_SECTIONS, *KINDS])
            raise ConfigError(f"unknown table '[{key}]'; valid tables: " + ", ".join(valid))
    for name, cls in _SECTIONS.items():
        sections[name] = _section_from_dict(name, cls, raw.get(name, {}))
    for kind in KINDS:
        tables = raw.get(kind, {})
        if not isinstance(tables, dict):
            raise ConfigError(f"[{kind}] must hold one table per plugin, like [{kind}.NAME]")
        for plugin_name, table in tables.items():
            if not isinstance(table, dict):
                raise ConfigError(
                    f"'{kind}.{plugin_name}' must be a table of options, got {table!r}"
                )
            plugin_options[kind][plugin_name] = dict(table)
    return Config(sections=sections, plugin_options=plugin_options)


def read_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"config file {path}: cannot read: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path}: not valid TOML (not UTF-8 text)") from None
    except RecursionError:  # arrays nested deeper than the parser's stack
        raise ConfigError(f"config file {path}: not valid TOML (nested too deeply)") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"camera.sim.scene=pump-room"`` → (``["camera", "sim", "scene"]``, ``"pump-room"``).

    The value is read as a TOML value (numbers, booleans, lists, quoted strings); anything
    that is not valid TOML is taken as a bare string.
    """
    if "=" not in text:
        raise ConfigError(
            f"override {text!r} must look like KEY=VALUE, e.g. session.max_frames=100"
        )
    key, value = text.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if len(parts) < 2:
        raise ConfigError(
            f"override key {key!r} needs a table and a key, e.g. "
            f"session.{key.strip() or 'max_frames'}"
        )
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        parsed = value
    return parts, parsed


def set_path(raw: dict[str, Any], parts: list[str], value: Any) -> None:
    node = raw
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {'.'.join(parts)}: '{p}' is not a table")
    node[parts[-1]] = value


def load(
    path: str | Path | None = None, overrides: list[str] | None = None, **session: Any
) -> Config:
    """File (optional) ← ``--set`` overrides ← explicit session keys (CLI flags)."""
    raw: dict[str, Any] = read_file(path) if path else {}
    for text in overrides or []:
        parts, value = parse_override(text)
        set_path(raw, parts, value)
    for key, value in session.items():
        if value is not None:
            set_path(raw, key.split("."), value)
    return from_dict(raw)


def dumps_toml(data: dict[str, Any]) -> str:
    """A TOML rendering of nested dicts of scalars and lists (for ``config show``)."""
    lines: list[str] = []

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        if isinstance(v, Path):
            v = str(v)
        return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'

    def table(prefix: str, d: dict[str, Any]) -> None:
        plain = {k: v for k, v in d.items() if not isinstance(v, dict)}
        nested = {k: v for k, v in d.items() if isinstance(v, dict)}
        if plain or not nested:
            lines.append(f"[{prefix}]")
            lines.extend(f"{k} = {scalar(v)}" for k, v in plain.items())
            lines.append("")
        for k, v in nested.items():
            table(f"{prefix}.{k}", v)

    for name, value in data.items():
        table(name, value)
    return "\n".join(lines)
