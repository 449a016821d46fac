"""The plugin host: finds plugins, lists what they provide, builds them, isolates failures.

Plugins are loaded from the ``watchpose`` entry-point group (built-ins included). The
environment variable ``WATCHPOSE_LOAD_PLUGINS`` (comma-separated entry-point names, like
datasette's ``DATASETTE_LOAD_PLUGINS``) or the config key ``plugins.load`` limits which
load; an empty value loads none.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import logging
import os
import threading
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import pluggy

from edge.errors import ConfigError, PluginNotFound
from edge.host import hookspecs
from edge.host.hookspecs import PluginContext, Registration
from edge.host.schema import KINDS, coerce
from edge.host.text import first_sentence, plain_text

log = logging.getLogger("watchpose.plugins")

ENTRY_POINT_GROUP = "watchpose"
LOAD_ENV = "WATCHPOSE_LOAD_PLUGINS"
_KIND_HOOK = {
    "camera": "watchpose_register_cameras",
    "tracker": "watchpose_register_trackers",
    "sink": "watchpose_register_sinks",
    "estimator": "watchpose_register_estimators",
    "motion_source": "watchpose_register_motion_sources",
}
# An event hook that fails this many times in a row disables its plugin for the session.
MAX_CONSECUTIVE_FAILURES = 3


@dataclass(frozen=True)
class Provided:
    """A registration together with where it came from (for ``watchpose plugins``)."""

    kind: str
    registration: Registration
    plugin: str


@dataclass(frozen=True)
class Option:
    """One config option of a factory, read off its signature."""

    name: str
    annotation: Any
    default: Any

    @property
    def required(self) -> bool:
        return self.default is inspect.Parameter.empty

    def type_name(self) -> str:
        a = self.annotation
        return getattr(a, "__name__", None) or str(a).replace("typing.", "")


def factory_options(factory: Callable[..., Any]) -> list[Option]:
    """The keyword options of ``factory(ctx, **options)``, with resolved annotations."""
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # unresolved forward references: fall back to raw annotations
        hints = {}
    params = list(inspect.signature(factory).parameters.values())
    out = []
    for p in params[1:]:  # the first parameter is ctx
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        out.append(Option(p.name, hints.get(p.name, p.annotation), p.default))
    return out


def validate_options(
    kind: str, name: str, factory: Callable[..., Any], options: dict[str, Any]
) -> dict[str, Any]:
    """Options checked against the factory's signature; one clear error for the first wrong
    key or value."""
    known = {o.name: o for o in factory_options(factory)}
    out = {}
    for key, value in options.items():
        if key not in known:
            valid = ", ".join(sorted(known)) or "(none)"
            raise ConfigError(
                f"unknown key '{kind}.{name}.{key}'; valid keys for {kind} '{name}': {valid}"
            )
        out[key] = coerce(value, known[key].annotation, f"{kind}.{name}.{key}")
    return out


def _allow_list(explicit: Iterable[str] | None) -> tuple[set[str] | None, str]:
    """The allow-list (None: load all) and where it came from, for error messages."""
    if explicit is not None:
        return {n.strip() for n in explicit if n.strip()}, "plugins.load"
    env = os.environ.get(LOAD_ENV)
    if env is None:
        return None, ""
    return {n.strip() for n in env.split(",") if n.strip()}, LOAD_ENV


def _name_and_version(
    dist: importlib.metadata.Distribution | None, parsed: dict[int, tuple[str, str]]
) -> tuple[str, str]:
    """A distribution's name and version, its metadata parsed once per distribution
    (``entry_points()`` hands the entry points of one distribution the same object; the
    parse is most of a plugin host's start)."""
    if dist is None:
        return ("?", "?")
    if id(dist) not in parsed:
        meta = dist.metadata
        parsed[id(dist)] = (meta["Name"], meta["Version"]) if meta else ("?", "?")
    return parsed[id(dist)]


class PluginHost:
    """Owns the pluggy manager, the registrations and the failure bookkeeping."""

    def __init__(self, load: Iterable[str] | None = None, entry_points: bool = True) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.dist_of: dict[str, tuple[str, str]] = {}  # plugin name -> (distribution, version)
        self.load_errors: dict[str, str] = {}
        self._failures: dict[str, int] = {}
        self.error_counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._registry: dict[str, dict[str, Provided]] | None = None
        if entry_points:
            self._load_entry_points(*_allow_list(load))

    # -- discovery ---------------------------------------------------------------------

    def _load_entry_points(self, allow: set[str] | None, source: str = "") -> None:
        """Load the entry points (only those in ``allow`` when given); a name in ``allow``
        that no installed entry point has is a :class:`ConfigError` listing them."""
        eps = list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
        parsed: dict[int, tuple[str, str]] = {}  # one metadata parse per distribution
        unknown = sorted(allow - {ep.name for ep in eps}) if allow is not None else []
        if unknown:
            names = ", ".join(f"'{n}'" for n in unknown)
            installed = ", ".join(sorted({ep.name for ep in eps})) or "(none)"
            raise ConfigError(
                f"{source or 'plugins.load'}: no plugin named {names}; installed entry "
                f"points: {installed}"
            )
        for ep in eps:
            if allow is not None and ep.name not in allow:
                continue
            if self.pm.get_plugin(ep.name) is not None or self.pm.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
            except Exception as exc:  # a broken plugin must not stop the host
                self.load_errors[ep.name] = f"{type(exc).__name__}: {exc}"
                log.error("plugin %r failed to load and is skipped: %s", ep.name, exc)
                continue
            self.pm.register(plugin, name=ep.name)
            self.dist_of[ep.name] = _name_and_version(ep.dist, parsed)
            log.debug("plugin %r loaded from %s (%s %s)", ep.name, ep.value, *self.dist_of[ep.name])

    def register(self, plugin: object, name: str) -> None:
        """Register an in-process plugin (tests, embedding applications)."""
        self.pm.register(plugin, name=name)
        self.dist_of.setdefault(name, ("(in-process)", ""))
        self._registry = None

    # -- registrations -----------------------------------------------------------------

    def _collect(self) -> dict[str, dict[str, Provided]]:
        if self._registry is not None:
            return self._registry
        reg: dict[str, dict[str, Provided]] = {k: {} for k in KINDS}
        for kind, hook_name in _KIND_HOOK.items():
            for plugin_name, result in self.call_each(hook_name):
                for item in result or []:
                    if item.name in reg[kind]:
                        other = reg[kind][item.name].plugin
                        log.warning(
                            "%s %r from plugin %r shadows the one from %r",
                            kind,
                            item.name,
                            plugin_name,
                            other,
                        )
                    reg[kind][item.name] = Provided(kind, item, plugin_name)
        self._registry = reg
        return reg

    def available(self, kind: str) -> dict[str, Provided]:
        return dict(self._collect()[kind])

    def registration(self, kind: str, name: str) -> Registration:
        found = self._collect()[kind]
        if name not in found:
            valid = ", ".join(sorted(found)) or "(none installed)"
            hint = ""
            if os.environ.get(LOAD_ENV) is not None:
                hint = f" ({LOAD_ENV}={os.environ[LOAD_ENV]!r} limits which plugins load)"
            raise PluginNotFound(f"no {kind} plugin named '{name}'; installed: {valid}{hint}")
        return found[name].registration

    def create(
        self, kind: str, name: str, ctx: PluginContext, options: dict[str, Any] | None = None
    ) -> Any:
        """Build the named camera/tracker/sink/… with validated options."""
        reg = self.registration(kind, name)
        opts = validate_options(kind, name, reg.factory, options or {})
        return reg.factory(ctx, **opts)

    def marker_families(self) -> dict[str, Any]:
        fams: dict[str, Any] = {}
        for _plugin, result in self.call_each("watchpose_register_marker_families"):
            for fam in result or []:
                fams[fam.name] = fam
        return fams

    def marker_family(self, family: str) -> Any:
        key = family.split(":", 1)[0]
        fams = self.marker_families()
        if key not in fams:
            raise PluginNotFound(
                f"no marker family '{key}' (from '{family}'); installed: "
                + (", ".join(sorted(fams)) or "(none)")
            )
        return fams[key]

    # -- isolated hook calls ------------------------------------------------------------

    def call_each(self, hook_name: str, **kwargs: Any) -> list[tuple[str, Any]]:
        """Call every implementation of a hook on its own, isolating failures.

        Returns ``(plugin name, result)`` pairs of the implementations that succeeded. A
        failing implementation is logged with its plugin's name; after
        :data:`MAX_CONSECUTIVE_FAILURES` failures in a row its plugin is blocked for the
        rest of this host's life.
        """
        caller = getattr(self.pm.hook, hook_name)
        results = []
        for impl in reversed(caller.get_hookimpls()):
            name = impl.plugin_name
            if self.pm.is_blocked(name):
                continue
            try:
                args = {k: kwargs[k] for k in impl.argnames}
                res = impl.function(**args)
            except Exception as exc:
                self._failed(name, hook_name, exc)
                continue
            with self._lock:
                self._failures[name] = 0
            results.append((name, res))
        return results

    def fire(self, hook_name: str, **kwargs: Any) -> None:
        """Fire an event hook, isolating failures (see :meth:`call_each`)."""
        self.call_each(hook_name, **kwargs)

    def _failed(self, name: str, hook_name: str, exc: BaseException) -> None:
        with self._lock:
            self._failures[name] = self._failures.get(name, 0) + 1
            self.error_counts[name] = self.error_counts.get(name, 0) + 1
            n = self._failures[name]
        log.error("plugin %r raised in %s: %s: %s", name, hook_name, type(exc).__name__, exc)
        if n >= MAX_CONSECUTIVE_FAILURES:
            log.error(
                "plugin %r failed %d times in a row and is disabled for this session", name, n
            )
            plugin = self.pm.get_plugin(name)
            if plugin is not None:
                self.pm.unregister(plugin, name=name)
            self.pm.set_blocked(name)

    # -- listing -----------------------------------------------------------------------

    def describe(self) -> list[dict[str, Any]]:
        """One entry per loaded plugin: name, distribution, version, kinds, hooks."""
        provided: dict[str, list[dict[str, str]]] = {}
        for kind, items in self._collect().items():
            for item in items.values():
                provided.setdefault(item.plugin, []).append(
                    {
                        "kind": kind,
                        "name": item.registration.name,
                        "summary": plain_text(item.registration.summary),
                    }
                )
        for fam_plugin, result in self.call_each("watchpose_register_marker_families"):
            for fam in result or []:
                provided.setdefault(fam_plugin, []).append(
                    {
                        "kind": "marker_family",
                        "name": fam.name,
                        "summary": first_sentence(fam.__doc__),
                    }
                )
        out = []
        for name, plugin in self.pm.list_name_plugin():
            if plugin is None:
                continue
            dist, version = self.dist_of.get(name, ("?", "?"))
            hooks = sorted(h.name for h in self.pm.get_hookcallers(plugin) or [])
            provides = provided.get(name, [])
            out.append(
                {
                    "name": name,
                    "distribution": dist,
                    "version": version,
                    "kinds": sorted({i["kind"] for i in provides}),
                    "provides": provides,
                    "hooks": hooks,
                }
            )
        for name, err in self.load_errors.items():
            out.append({"name": name, "error": err, "kinds": [], "provides": [], "hooks": []})
        return sorted(out, key=lambda d: d["name"])
