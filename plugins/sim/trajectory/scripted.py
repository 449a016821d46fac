"""The ``scripted`` trajectory: a free path through waypoints read from TOML/JSON or given
in code."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from edge import ConfigError
from plugins.sim.trajectory.base import HandheldTrajectory, HumanMotion, SceneLayout, minimum_jerk


@dataclass(frozen=True)
class Waypoint:
    """A scripted waypoint: time ``t`` (s), camera ``position`` and ``look_at`` point (m)."""

    t: float
    position: np.ndarray
    look_at: np.ndarray


def load_waypoints(path: str | Path) -> tuple[list[Waypoint], str]:
    """Read waypoints from TOML (``[[waypoint]]`` tables) or JSON (``{"waypoints": [...]}``);
    each has ``t``, ``position`` and ``look_at``. An optional top-level ``frame`` is
    ``"world"`` (default) or ``"mcs"``. Returns ``(waypoints, frame)``."""
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read scripted trajectory: {exc}") from exc
    items = data.get("waypoint", data.get("waypoints"))
    if not isinstance(items, list):
        raise ConfigError(f"{path}: expected a list of waypoints under 'waypoint' or 'waypoints'")
    return parse_waypoints(items, where=str(path)), str(data.get("frame", "world"))


def parse_waypoints(items: Sequence[Any], where: str = "waypoints") -> list[Waypoint]:
    """Waypoints from dicts ``{t, position, look_at}`` or :class:`Waypoint`; checked."""
    out = []
    for i, it in enumerate(items):
        if isinstance(it, Waypoint):
            out.append(it)
            continue
        try:
            pos = np.asarray(it["position"], dtype=np.float64).reshape(3)
            look = np.asarray(it["look_at"], dtype=np.float64).reshape(3)
            out.append(Waypoint(float(it["t"]), pos, look))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"{where}[{i}]: a waypoint needs t (s), position [x, y, z] and look_at [x, y, z] "
                f"(metres): {exc}"
            ) from exc
    if len(out) < 2:
        raise ConfigError(f"{where}: a scripted path needs at least 2 waypoints, got {len(out)}")
    for i in range(1, len(out)):
        if out[i].t <= out[i - 1].t:
            raise ConfigError(
                f"{where}[{i}]: waypoint times must increase ({out[i - 1].t} → {out[i].t})"
            )
    for i, w in enumerate(out):
        if np.linalg.norm(w.look_at - w.position) < 1e-6:
            raise ConfigError(f"{where}[{i}]: look_at equals position")
    return out


class ScriptedPath(HandheldTrajectory):
    """A free path through waypoints (world frame, or MCS with ``frame="mcs"``).

    ``interp="minjerk"`` (default) moves between consecutive waypoints with a minimum-jerk
    profile, stopping at each (two waypoints at the same place make a pause);
    ``interp="spline"`` passes through them with a C² cubic spline, at rest at the first
    and last one. Tremor, jitter and swings as :class:`HumanMotion` (pass
    ``tremor_m=0`` … to switch them off). With a layout the path is checked against the
    room and a path that leaves it is refused with the time where it does.
    """

    def __init__(
        self,
        waypoints: Sequence[Any],
        layout: SceneLayout | None,
        motion: HumanMotion,
        seed: int = 0,
        margin_m: float = 0.05,
        interp: str = "minjerk",
        fps: float = 30.0,
        frame: str = "world",
    ) -> None:
        super().__init__(layout, motion, seed, margin_m)
        wps = parse_waypoints(waypoints)
        if frame not in ("world", "mcs"):
            raise ConfigError(f"scripted trajectory: frame must be 'world' or 'mcs', got {frame!r}")
        if frame == "mcs":
            if layout is None:
                raise ConfigError("scripted trajectory: frame='mcs' needs a scene layout")
            wps = [
                replace(
                    w,
                    position=layout.mcs_to_world(w.position),
                    look_at=layout.mcs_to_world(w.look_at),
                )
                for w in wps
            ]
        if interp not in ("minjerk", "spline"):
            raise ConfigError(
                f"scripted trajectory: interp must be 'minjerk' or 'spline', got {interp!r}"
            )
        self.interp = interp
        self.fps = float(fps)
        self.waypoints = wps
        self._t = np.array([w.t for w in wps])
        self._p = np.stack([w.position for w in wps])
        self._look = np.stack([w.look_at for w in wps])
        self.t_offset = float(self._t[0])
        self.duration_s = float(self._t[-1])
        if interp == "spline":
            from scipy.interpolate import CubicSpline

            self._sp = CubicSpline(self._t, self._p, bc_type="clamped")
            self._sl = CubicSpline(self._t, self._look, bc_type="clamped")
        if layout is not None:
            for tt in np.arange(self._t[0], self._t[-1], 0.02):
                p, _ = self._base(float(tt))
                if not layout.is_free(p, margin_m):
                    raise ConfigError(
                        f"scripted trajectory leaves the free space of the scene at t = {tt:.2f} s "
                        f"(position {np.round(p, 3).tolist()} m)"
                    )

    def _base(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        t = min(max(t, float(self._t[0])), float(self._t[-1]))
        if self.interp == "spline":
            return np.asarray(self._sp(t)), np.asarray(self._sl(t))
        i = int(np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2))
        s = minimum_jerk((t - self._t[i]) / (self._t[i + 1] - self._t[i]))
        return (
            self._p[i] + (self._p[i + 1] - self._p[i]) * s,
            self._look[i] + (self._look[i + 1] - self._look[i]) * s,
        )
