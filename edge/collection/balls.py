"""Virtual balls: distance shells, viewpoints, the λ gate and live coverage (paper §3.2).

A camera position ``x`` (metres, in the MCS or the object frame) is mapped to

* its **shell**: the ball whose distance interval holds ``‖x − c‖`` (``c`` = ball centre,
  the object's reference point); default radii 0.5, 1.0, 2.0 m;
* its **viewpoint**: the unit direction ``(x − c) / ‖x − c‖`` on that ball (ball axes are
  the axes of the frame ``x`` is given in).

**λ** is a chord distance on the unit ball: a viewpoint is kept only if it is at least λ
from every viewpoint already kept on the same ball (λ = 0 keeps everything). Chord ``d``
and great-circle angle ``θ`` relate by ``d = 2 sin(θ / 2)``.

**Coverage** of a ball is the share of an even set of target directions (a Fibonacci
sphere restricted to the reachable region) that lie within ``reach`` (chord) of a kept
viewpoint. It is updated incrementally: an insert marks only the targets near the new
viewpoint (found through a grid), so the cost per insert is O(targets in reach).

Both neighbour searches use :class:`SphereGrid`, a spatial hash of unit vectors on a
3-D grid whose cell edge is at least the search radius, so a query looks at the 27
cells around the query point — O(1) in the number of stored points.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np

from edge.errors import ConfigError

Region = Literal["full", "upper", "cone"]
_NEIGHBOURS = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]


def chord_from_angle(angle_rad: float) -> float:
    """Chord length on the unit sphere of a great-circle angle (radians)."""
    return 2.0 * math.sin(0.5 * angle_rad)


def angle_from_chord(chord: float) -> float:
    """Great-circle angle (radians) of a chord length on the unit sphere (0 … 2)."""
    return 2.0 * math.asin(min(1.0, 0.5 * chord))


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly evenly spread unit vectors (n×3, golden-angle spiral)."""
    if n < 1:
        raise ConfigError(f"coverage needs at least one target direction, got n={n}")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclass(frozen=True)
class RegionSpec:
    """The reachable part of the ball: ``full`` sphere, ``upper`` hemisphere (around
    ``axis``, default MCS +z: the side the marker faces) or a ``cone`` of ``half_angle_deg``
    around ``axis`` (object standing against a wall)."""

    kind: Region = "upper"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    half_angle_deg: float = 90.0

    def __post_init__(self) -> None:
        if self.kind not in ("full", "upper", "cone"):
            raise ConfigError(
                f"coverage region {self.kind!r} is not one of 'full', 'upper', 'cone'"
            )
        a = np.asarray(self.axis, dtype=np.float64)
        if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
            raise ConfigError(f"coverage region axis must be a non-zero 3-vector, got {self.axis}")
        if self.kind == "cone" and not 0.0 < self.half_angle_deg <= 180.0:
            raise ConfigError(
                f"coverage cone half angle must be in (0, 180] degrees, got {self.half_angle_deg}"
            )

    def contains(self, directions: np.ndarray) -> np.ndarray:
        """Boolean mask of the unit directions (N×3) inside the region."""
        d = np.atleast_2d(directions)
        if self.kind == "full":
            return np.ones(len(d), dtype=bool)
        axis = np.asarray(self.axis, dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        half = 90.0 if self.kind == "upper" else self.half_angle_deg
        return d @ axis >= math.cos(math.radians(half)) - 1e-12


class SphereGrid:
    """Spatial hash of unit vectors: cells of edge ``cell`` (≥ the largest search radius).

    Inserts are O(1); :meth:`nearest_within` and :meth:`indices_within` look at the 27
    cells around the query, so their cost does not grow with the number of stored points.
    """

    def __init__(self, cell: float) -> None:
        if not cell > 0:
            raise ConfigError(f"sphere grid cell size must be > 0, got {cell}")
        self.cell = float(cell)
        self._inv = 1.0 / self.cell
        self._cells: dict[tuple[int, int, int], list[int]] = {}
        self._points: list[tuple[float, float, float]] = []
        self._array = np.empty((64, 3), dtype=np.float64)  # the same points, for numpy

    def __len__(self) -> int:
        return len(self._points)

    def _key(self, v: Sequence[float] | np.ndarray) -> tuple[int, int, int]:
        inv = self._inv
        return (math.floor(v[0] * inv), math.floor(v[1] * inv), math.floor(v[2] * inv))

    def add(self, v: Sequence[float] | np.ndarray) -> int:
        """Store a unit vector; returns its index."""
        p = (float(v[0]), float(v[1]), float(v[2]))
        idx = len(self._points)
        self._points.append(p)
        if idx == len(self._array):
            self._array = np.concatenate([self._array, np.empty_like(self._array)])
        self._array[idx] = p
        self._cells.setdefault(self._key(p), []).append(idx)
        return idx

    def point(self, idx: int) -> tuple[float, float, float]:
        return self._points[idx]

    def points(self) -> np.ndarray:
        """All stored vectors (N×3, a read-only view; grows in place)."""
        view = self._array[: len(self._points)]
        view.flags.writeable = False
        return view

    def _candidates(self, v: Sequence[float] | np.ndarray) -> Iterable[int]:
        kx, ky, kz = self._key(v)
        cells = self._cells
        for dx, dy, dz in _NEIGHBOURS:
            bucket = cells.get((kx + dx, ky + dy, kz + dz))
            if bucket:
                yield from bucket

    def nearest_within(
        self, v: Sequence[float] | np.ndarray, radius: float
    ) -> tuple[int, float] | None:
        """The stored vector nearest to ``v`` if its chord distance is < ``radius``
        (``radius ≤ cell``), as ``(index, distance)``; otherwise None."""
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        best = -1
        best_d2 = radius * radius
        pts = self._points
        for i in self._candidates((x, y, z)):
            px, py, pz = pts[i]
            d2 = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
            if d2 < best_d2:
                best, best_d2 = i, d2
        return None if best < 0 else (best, math.sqrt(best_d2))

    def indices_within(self, v: Sequence[float] | np.ndarray, radius: float) -> list[int]:
        """Indices of stored vectors within chord ``radius`` (≤ ``cell``) of ``v``."""
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        r2 = radius * radius
        pts = self._points
        out = []
        for i in self._candidates((x, y, z)):
            px, py, pz = pts[i]
            if (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2 <= r2:
                out.append(i)
        return out


def nearest_brute_force(points: np.ndarray, v: np.ndarray) -> tuple[int, float] | None:
    """Reference: nearest of ``points`` (N×3) to ``v`` by exhaustive search."""
    if len(points) == 0:
        return None
    d = np.linalg.norm(points - np.asarray(v, dtype=np.float64), axis=1)
    i = int(np.argmin(d))
    return i, float(d[i])


@dataclass
class Ball:
    """One distance shell's virtual ball: kept viewpoints, λ, coverage targets.

    ``radius_m`` is the nominal shell distance, ``interval_m`` the ``[lo, hi)`` range of
    camera distances mapped onto it, ``lam`` the λ chord, ``reach`` the chord within
    which a kept viewpoint covers a target. ``blocked`` marks targets closer than λ to a
    kept viewpoint: a camera there would be refused by the λ gate, so the navigation hint
    avoids them (with λ > reach the nearest uncovered target can be such a trap).
    """

    radius_m: float
    interval_m: tuple[float, float]
    lam: float
    reach: float
    targets: np.ndarray  # T×3 unit vectors inside the region
    viewpoints: SphereGrid = field(init=False)
    covered: np.ndarray = field(init=False)
    blocked: np.ndarray = field(init=False)
    n_covered: int = field(init=False, default=0)
    _target_grid: SphereGrid = field(init=False)

    def __post_init__(self) -> None:
        self._rebuild(np.empty((0, 3)))

    def _rebuild(self, kept: np.ndarray) -> None:
        """Fresh grids for the current λ, then ``kept`` (N×3) added again in order."""
        # the cell edge is the λ query radius: 27 cells hold every neighbour closer than λ
        self.viewpoints = SphereGrid(self.lam if self.lam > 0 else 0.1)
        self._target_grid = SphereGrid(max(self.reach, self.lam, 0.05))
        for t in self.targets:
            self._target_grid.add(t)
        self.covered = np.zeros(len(self.targets), dtype=bool)
        self.blocked = np.zeros(len(self.targets), dtype=bool)
        self.n_covered = 0
        for v in kept:
            self.add(v)

    def set_lambda(self, lam: float) -> None:
        """Change λ (chord on the unit ball, [0, 2]) while collecting: the kept viewpoints
        stay, the λ gate and the targets it blocks follow the new value."""
        if not 0.0 <= lam <= 2.0:
            raise ConfigError(f"λ is a chord on the unit ball in [0, 2], got {lam}")
        kept = self.kept().copy()
        self.lam = float(lam)
        self._rebuild(kept)

    def reset(self) -> None:
        """Forget every kept viewpoint of this ball (coverage back to 0)."""
        self._rebuild(np.empty((0, 3)))

    @property
    def n_kept(self) -> int:
        return len(self.viewpoints)

    @property
    def coverage(self) -> float:
        """Share of the targets within reach of a kept viewpoint (0 … 1)."""
        return self.n_covered / len(self.targets) if len(self.targets) else 0.0

    def nearest(self, v: np.ndarray) -> tuple[int, float] | None:
        """Nearest kept viewpoint closer than λ (chord), or None when λ does not bite."""
        if self.lam <= 0:
            return None
        return self.viewpoints.nearest_within(v, self.lam)

    def passes_lambda(self, v: np.ndarray) -> bool:
        """True if ``v`` is at least λ from every kept viewpoint on this ball."""
        return self.nearest(v) is None

    def add(self, v: np.ndarray) -> int:
        """Keep viewpoint ``v`` and mark the targets it covers (and those it blocks for the
        λ gate); returns the number of newly covered targets."""
        self.viewpoints.add(v)
        if self.lam > 0:
            pts = self._target_grid
            for i in pts.indices_within(v, self.lam):
                p = pts.point(i)
                if (p[0] - v[0]) ** 2 + (p[1] - v[1]) ** 2 + (p[2] - v[2]) ** 2 < self.lam**2:
                    self.blocked[i] = True
        new = 0
        if self.reach > 0:
            for i in self._target_grid.indices_within(v, self.reach):
                if not self.covered[i]:
                    self.covered[i] = True
                    new += 1
        self.n_covered += new
        return new

    def kept(self) -> np.ndarray:
        """The kept viewpoints (N×3)."""
        return self.viewpoints.points()

    def uncovered(self) -> np.ndarray:
        """Target directions not yet within reach of a kept viewpoint (M×3)."""
        return cast("np.ndarray", self.targets[~self.covered])


def shell_intervals(
    radii: Sequence[float],
    mode: str = "geometric",
    explicit: Sequence[Sequence[float]] | None = None,
) -> list[tuple[float, float]]:
    """Distance intervals ``[lo, hi)`` (metres) of each shell.

    ``geometric`` (default) splits at the geometric mean of neighbouring radii and extends
    the outer ones by the same ratio (0.5/1/2 m → [0.354, 0.707), [0.707, 1.414),
    [1.414, 2.828)); ``midpoints`` splits at arithmetic midpoints and extends the outer
    shells by half the neighbouring gap; ``explicit`` gives one ``[lo, hi]`` per shell.
    """
    r = [float(x) for x in radii]
    if not r:
        raise ConfigError("collect.shells (--shells) needs at least one shell radius")
    if any(x <= 0 for x in r) or any(b <= a for a, b in itertools.pairwise(r)):
        raise ConfigError(f"collect.shells (--shells) must be positive and increasing, got {r}")
    if explicit:
        if len(explicit) != len(r):
            raise ConfigError(
                f"collect.shell_intervals_m has {len(explicit)} entries for {len(r)} shells"
            )
        out = []
        for radius, iv in zip(r, explicit):
            if len(iv) != 2 or not 0 <= iv[0] < iv[1]:
                raise ConfigError(f"collect.shell_intervals_m: bad interval {list(iv)}")
            if not iv[0] <= radius <= iv[1]:
                raise ConfigError(
                    f"collect.shell_intervals_m: interval {list(iv)} does not hold its shell "
                    f"radius {radius} m"
                )
            out.append((float(iv[0]), float(iv[1])))
        for (_, hi), (lo, _) in itertools.pairwise(out):
            if lo < hi:
                raise ConfigError("collect.shell_intervals_m: intervals overlap")
        return out
    if mode == "geometric":
        if len(r) == 1:
            return [(r[0] / math.sqrt(2.0), r[0] * math.sqrt(2.0))]
        cuts = [math.sqrt(a * b) for a, b in itertools.pairwise(r)]
        lo0 = r[0] * r[0] / cuts[0]
        hi_n = r[-1] * r[-1] / cuts[-1]
    elif mode == "midpoints":
        if len(r) == 1:
            return [(r[0] / 2.0, r[0] * 1.5)]
        cuts = [(a + b) / 2.0 for a, b in itertools.pairwise(r)]
        lo0 = max(0.0, r[0] - (cuts[0] - r[0]))
        hi_n = r[-1] + (r[-1] - cuts[-1])
    else:
        raise ConfigError(f"collect.shell_bounds {mode!r} is not one of 'geometric', 'midpoints'")
    edges = [lo0, *cuts, hi_n]
    return [(edges[i], edges[i + 1]) for i in range(len(r))]


class VirtualBalls:
    """All shells' balls around one centre (metres, in the frame positions are given in)."""

    def __init__(
        self,
        radii: Sequence[float] = (0.5, 1.0, 2.0),
        lambdas: Sequence[float] = (0.2,),
        reach: float = 0.25,
        region: RegionSpec | None = None,
        n_targets: int = 2000,
        centre: Sequence[float] = (0.0, 0.0, 0.0),
        bounds: str = "geometric",
        intervals: Sequence[Sequence[float]] | None = None,
    ) -> None:
        intervals_m = shell_intervals(radii, bounds, intervals)
        lams = [float(x) for x in lambdas]
        if len(lams) == 1:
            lams = lams * len(intervals_m)
        if len(lams) != len(intervals_m):
            raise ConfigError(
                f"collect.lambdas (--lambda) has {len(lams)} values for {len(intervals_m)} shells "
                "(give one value for all, or one per shell)"
            )
        if any(not 0.0 <= x <= 2.0 for x in lams):
            raise ConfigError(
                f"collect.lambdas (--lambda) are chords on the unit ball in [0, 2], got {lams}"
            )
        if not 0.0 < reach <= 2.0:
            raise ConfigError(f"collect.reach is a chord on the unit ball in (0, 2], got {reach}")
        self.region = region or RegionSpec()
        allt = fibonacci_sphere(n_targets)
        targets = allt[self.region.contains(allt)]
        self.centre = np.asarray(centre, dtype=np.float64).reshape(3)
        self.balls = [
            Ball(float(r), iv, lam, float(reach), targets)
            for r, iv, lam in zip(radii, intervals_m, lams)
        ]

    def shell_of(self, distance_m: float) -> int | None:
        """Index of the shell whose interval holds ``distance_m``, or None."""
        for i, b in enumerate(self.balls):
            lo, hi = b.interval_m
            if lo <= distance_m < hi:
                return i
        return None

    def nearest_shell(self, distance_m: float) -> int:
        """Index of the shell whose radius is closest to ``distance_m`` (log scale)."""
        d = max(distance_m, 1e-9)
        return int(np.argmin([abs(math.log(d / b.radius_m)) for b in self.balls]))

    def locate(self, position: np.ndarray) -> tuple[int | None, np.ndarray, float]:
        """``(shell index or None, unit viewpoint, distance in metres)`` of a position."""
        rel = np.asarray(position, dtype=np.float64).reshape(3) - self.centre
        dist = float(np.linalg.norm(rel))
        if dist < 1e-9:
            return None, np.array([0.0, 0.0, 1.0]), dist
        return self.shell_of(dist), rel / dist, dist

    def add(self, shell: int, viewpoint: np.ndarray) -> int:
        return self.balls[shell].add(viewpoint)

    def add_position(self, position: np.ndarray) -> bool:
        """Put an already-kept camera position's viewpoint on its ball (no λ gate: it
        was kept before); False when the position lies outside every shell."""
        shell, viewpoint, _ = self.locate(position)
        if shell is None:
            return False
        self.add(shell, viewpoint)
        return True

    def coverage(self) -> dict[str, dict[str, Any]]:
        """Per shell: coverage share, kept viewpoints, targets, λ and reach."""
        return {
            shell_key(b.radius_m): {
                "radius_m": b.radius_m,
                "interval_m": list(b.interval_m),
                "coverage": round(b.coverage, 6),
                "kept": b.n_kept,
                "targets": len(b.targets),
                "covered_targets": b.n_covered,
                "lambda": b.lam,
                "reach": b.reach,
            }
            for b in self.balls
        }


def shell_key(radius_m: float) -> str:
    """The name of a shell in reports: ``"1.0m"``."""
    return f"{radius_m:g}m" if radius_m != int(radius_m) else f"{radius_m:.1f}m"
