"""Build a trajectory by kind name (the sim camera's ``trajectory`` option)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any

from edge import ConfigError, NavigationHint
from plugins.sim.trajectory.base import HumanMotion, SceneLayout
from plugins.sim.trajectory.guided import GuidedOperator
from plugins.sim.trajectory.random_views import RandomViews
from plugins.sim.trajectory.scripted import ScriptedPath, load_waypoints
from plugins.sim.trajectory.traditional import TraditionalCapture

TRAJECTORY_KINDS = ("traditional", "random", "guided", "scripted")

_MOTION_KEYS = {f.name for f in fields(HumanMotion)}


def make_trajectory(
    kind: str,
    layout: SceneLayout | None,
    *,
    seed: int = 0,
    speed_mps: float | None = None,
    hint_source: Callable[[], NavigationHint | None] | None = None,
    **kw: Any,
) -> Any:
    """Build a trajectory of ``kind`` (one of :data:`TRAJECTORY_KINDS`) for ``layout``.

    ``speed_mps`` sets the mean move speed; other keywords are :class:`HumanMotion` fields
    (``tremor_m``, ``swing_rate_hz`` …), ``margin_m``, and the kind's own options:
    traditional ``fps`` (2), ``elevation_deg``, ``height_variation_deg``, ``shells_m``;
    random ``n_views`` (200), ``fps`` (1), ``distance_m``, ``elevation_deg``,
    ``aim_jitter_deg``, ``roll_jitter_deg``; guided ``fps``, ``max_step_deg``,
    ``start_shell_m``, ``aim_marker``, ``rush_prob``, ``rush_factor``, ``rush_jerk_rad``, ``rush_jerk_s``
    (and ``hint_source``); scripted ``waypoints`` (list) or ``path``
    (TOML/JSON file), ``interp``, ``frame``, ``fps``. ``layout`` may be None only for
    scripted paths. An unknown kind or keyword raises :class:`ConfigError`.
    """
    if kind not in TRAJECTORY_KINDS:
        raise ConfigError(f"unknown trajectory kind {kind!r}; valid: {', '.join(TRAJECTORY_KINDS)}")
    motion_kw = {k: kw.pop(k) for k in list(kw) if k in _MOTION_KEYS}
    if speed_mps is not None:
        motion_kw["speed_mps"] = speed_mps
    for k in ("tremor_band_hz", "pause_s"):
        if k in motion_kw:
            motion_kw[k] = tuple(motion_kw[k])
    motion = HumanMotion(**motion_kw)
    if layout is None and kind != "scripted":
        raise ConfigError(f"trajectory {kind!r} needs a scene layout")
    allowed = {
        "traditional": {"fps", "elevation_deg", "height_variation_deg", "shells_m", "margin_m"},
        "random": {
            "n_views",
            "fps",
            "distance_m",
            "elevation_deg",
            "aim_jitter_deg",
            "roll_jitter_deg",
            "margin_m",
        },
        "guided": {
            "fps",
            "max_step_deg",
            "start_shell_m",
            "margin_m",
            "aim_marker",
            "rush_prob",
            "rush_factor",
            "rush_jerk_rad",
            "rush_jerk_s",
        },
        "scripted": {"waypoints", "path", "interp", "frame", "fps", "margin_m"},
    }[kind]
    bad = sorted(set(kw) - allowed)
    if bad:
        raise ConfigError(
            f"unknown option(s) {', '.join(bad)} for trajectory {kind!r}; valid: "
            + ", ".join(sorted(allowed | _MOTION_KEYS | {"seed", "speed_mps"}))
        )
    if kind == "traditional":
        assert layout is not None
        return TraditionalCapture(layout, motion, seed=seed, **kw)
    if kind == "random":
        assert layout is not None
        for k in ("distance_m", "elevation_deg"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return RandomViews(layout, seed=seed, **kw)
    if kind == "guided":
        assert layout is not None
        return GuidedOperator(layout, motion, seed=seed, hint_source=hint_source, **kw)
    path = kw.pop("path", None)
    waypoints = kw.pop("waypoints", None)
    if (path is None) == (waypoints is None):
        raise ConfigError("scripted trajectory: give exactly one of 'waypoints' or 'path'")
    if path is not None:
        waypoints, frame = load_waypoints(path)
        kw.setdefault("frame", frame)
    return ScriptedPath(waypoints, layout, motion, seed=seed, **kw)
