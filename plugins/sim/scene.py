"""Simulated scenes: an industrial object of boxes and cylinders, a floor, walls, lights and
marker rigs lying flat on a homogeneous mat next to the object.

World frame: z up, floor at z = 0, metres, radians inside the code (the TOML file uses
degrees where a key ends in ``_deg``). A rig lies face up: its MCS z axis is the world z
axis, its MCS x axis is the world x axis turned by ``yaw_deg`` about z.

Scene file (TOML), every key documented in ``docs/simulator.md``::

    base = "pump-room"                     # optional: start from another scene, replace
                                           # the top-level keys / tables given here
    name = "pump-room"
    description = "..."
    ambient = 0.45                         # shading: ambient share (0..1)
    [reference]                            # object reference point = ball centre
    position_m = [0.0, 0.0, 0.45]
    yaw_deg = 0.0                          # object frame = world axes turned about z
    [bounds]                               # optional: where a camera may be (world, m)
    min_m = [-2.6, -2.6, 0.15]
    max_m = [2.6, 2.6, 2.4]
    [floor]
    size_m = [6.0, 6.0]                    # centred on the world origin
    colour = "#8a8a84"
    texture = "concrete"
    [[walls]]
    start_m = [-3.0, 3.0]                  # floor-plan segment
    end_m = [3.0, 3.0]
    height_m = 3.0
    colour = "#b8b4a8"
    texture = "wall"
    [[lights]]
    direction = [0.3, -0.4, 1.0]           # towards the light (world), normalised on load
    intensity = 0.6
    [[parts]]
    name = "tank"
    shape = "cylinder"                     # "box" | "cylinder" (axis = local z)
    radius_m = 0.25                        # cylinder
    length_m = 0.8                         # cylinder
    size_m = [0.4, 0.3, 0.2]               # box
    position_m = [0.0, 0.0, 0.4]           # centre of the part (world)
    rpy_deg = [0.0, 0.0, 0.0]              # roll, pitch, yaw (R = Rz·Ry·Rx)
    colour = "#3b6ea8"
    texture = "paint"                      # paint | rust | stripes | label | metal
    label = "P-101"                        # text of a "label" texture
    specular = 0.6                         # strength of the view-dependent highlight (0..1)
    [[rigs]]
    kind = "nestmarker"                    # or file = "my-rig.json" (edge.rig format)
    family_small = "aruco:DICT_4X4_50"
    family_big = "nested-aruco:DICT_4X4_50"
    id = 0
    position_m = [0.6, -0.2]               # MCS origin on the surface (x, y)
    surface_z_m = 0.0                      # height of the surface it lies on
    yaw_deg = 0.0
    mat_size_m = [0.16, 0.16]              # the homogeneous sheet it is printed on
    mat_colour = "#f4f4f0"

Colours are sRGB, written ``"#rrggbb"`` or ``[r, g, b]`` (0..255).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from edge import ConfigError, geometry
from edge.markers import Rig, nestmarker

if TYPE_CHECKING:
    from plugins.sim.trajectory import SceneLayout

SCENE_DIR = Path(__file__).resolve().parent / "scenes"
RIG_DIR = Path(__file__).resolve().parent / "rigs"
MAT_MARGIN_M = 0.03  # white sheet left around a replacing rig that outgrows the scene's mat
MAT_LIFT_M = 0.0005  # a mat is 0.5 mm thick: its face lies this far above its surface
SHAPES = ("box", "cylinder")
PART_TEXTURES = ("paint", "rust", "stripes", "label", "metal")
FLOOR_TEXTURES = ("concrete", "plain")
WALL_TEXTURES = ("wall", "plain")


def builtin_scenes() -> dict[str, Path]:
    """Built-in scene names and their TOML files."""
    return {p.stem: p for p in sorted(SCENE_DIR.glob("*.toml"))}


def builtin_rigs() -> dict[str, Path]:
    """Built-in rig names and their files: each tracker family's default Nestmarker
    (``aruco``, ``apriltag``, ``artoolkit``), shipped as ``watchpose-rig/1`` JSON so the
    simulator never imports a tracker plugin. ``tests/test_collect_trackers.py`` checks they
    equal the trackers' own defaults."""
    return {p.stem: p for p in sorted(RIG_DIR.glob("*.json"))}


def load_rig(spec: str | Path) -> Rig:
    """A rig by built-in name (:func:`builtin_rigs`) or rig file path."""
    text = str(spec)
    rigs = builtin_rigs()
    if text in rigs:
        return Rig.load(rigs[text])
    path = Path(text)
    if not path.is_file():
        raise ConfigError(f"rig {text!r}: not a built-in rig ({', '.join(rigs)}) and no such file")
    return Rig.load(path)


def parse_colour(value: Any, where: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` or ``[r, g, b]`` (sRGB 0..255) → BGR tuple (OpenCV order)."""
    if isinstance(value, str) and len(value) == 7 and value.startswith("#"):
        try:
            r, g, b = (int(value[i : i + 2], 16) for i in (1, 3, 5))
        except ValueError:
            raise ConfigError(f"{where}: colour {value!r} is not #rrggbb") from None
        return (b, g, r)
    if (
        isinstance(value, list | tuple)
        and len(value) == 3
        and all(isinstance(c, int | float) and 0 <= c <= 255 for c in value)
    ):
        r, g, b = (round(c) for c in value)
        return (b, g, r)
    raise ConfigError(f"{where}: colour must be '#rrggbb' or [r, g, b] in 0..255, got {value!r}")


def rotation_rpy(rpy_deg: np.ndarray) -> np.ndarray:
    """``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` from degrees."""
    r, p, y = np.radians(np.asarray(rpy_deg, dtype=np.float64).reshape(3))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return cast("np.ndarray", Rz @ Ry @ Rx)


def rot_z(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Part:
    """One solid of the object. ``size_m`` is the box's full extent along its local axes
    (x, y, z); a cylinder's local z is its axis, ``size_m = (2r, 2r, length)``.
    ``R``/``position_m`` give ``T_world←part`` (centre of the solid)."""

    name: str
    shape: str
    size_m: np.ndarray
    position_m: np.ndarray
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    colour_bgr: tuple[int, int, int] = (128, 128, 128)
    texture: str = "paint"
    label: str = ""
    specular: float = 0.0
    seed: int = 0

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounding box (min, max) in metres."""
        h = 0.5 * np.asarray(self.size_m)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        pts = corners @ self.R.T + self.position_m
        return pts.min(axis=0), pts.max(axis=0)


@dataclass
class Wall:
    """A vertical wall over the floor-plan segment ``start_m → end_m`` (x, y), from the floor
    up to ``height_m``; it faces the object's reference point."""

    start_m: np.ndarray
    end_m: np.ndarray
    height_m: float
    colour_bgr: tuple[int, int, int] = (168, 180, 184)
    texture: str = "wall"
    seed: int = 0


@dataclass
class Light:
    """A directional light: ``direction`` is the unit vector towards the light (world)."""

    direction: np.ndarray
    intensity: float


@dataclass(frozen=True)
class Sheet:
    """A flat homogeneous sheet that rig elements are printed on: ``T_MCS←sheet``
    (``R_mcs_sheet``, ``t_mcs_sheet``: the sheet's centre, its x and y axes along the sheet,
    z out of its face), ``size_m`` along the sheet's x and y, and the names of the elements
    printed on it."""

    name: str
    R_mcs_sheet: np.ndarray
    t_mcs_sheet: np.ndarray
    size_m: tuple[float, float]
    elements: tuple[str, ...]


def _on_sheet(e: Any, R_ms: np.ndarray, t_ms: np.ndarray, size: tuple[float, float]) -> str:
    """``"in"`` if element ``e`` lies flat on the sheet (``T_MCS←sheet`` = ``R_ms, t_ms``)
    inside it, ``"out"`` if it lies in the sheet's plane clear of it, ``"partly"`` if in the
    plane overlapping its edge, ``"off"`` if out of the plane."""
    c = (e.corners_mcs() - t_ms) @ R_ms  # corners in the sheet's frame
    R_local = R_ms.T @ np.asarray(e.R)
    if abs(R_local[2, 2] - 1.0) > 1e-9 or np.any(np.abs(c[:, 2]) > 1e-9):
        return "off"
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    if np.all(np.abs(c[:, 0]) <= hx + 1e-9) and np.all(np.abs(c[:, 1]) <= hy + 1e-9):
        return "in"
    if (c[:, 0].min() >= hx or c[:, 0].max() <= -hx) or (
        c[:, 1].min() >= hy or c[:, 1].max() <= -hy
    ):
        return "out"
    return "partly"


@dataclass
class RigPlacement:
    """A marker rig placed in the scene: ``T_world←MCS = (R_world_mcs, t_world_mcs)``, the
    MCS lying face up on a surface. The elements are printed on flat homogeneous sheets
    (:meth:`sheets`): the mat (``mat_size_m`` in MCS x, y, centred on the MCS origin) holds
    every element that lies inside it in the MCS plane; every other element (an extra
    marker elsewhere around the object, on another surface or upright) is printed on a
    sheet of its own, :data:`MAT_MARGIN_M` wider than the element on every side, together
    with the elements nested in it."""

    rig: Rig
    R_world_mcs: np.ndarray
    t_world_mcs: np.ndarray
    mat_size_m: tuple[float, float] = (0.16, 0.16)
    mat_colour_bgr: tuple[int, int, int] = (240, 244, 244)

    @property
    def T_world_mcs(self) -> np.ndarray:
        return geometry.to_matrix(self.R_world_mcs, self.t_world_mcs)

    def sheets(self) -> list[Sheet]:
        """The sheets the elements are printed on, the mat first (see the class doc).
        Raises :class:`ConfigError` for an element with an unknown pose, an element that
        overlaps the mat's edge in its plane, or a nested element that does not lie on its
        parent's sheet."""
        els = self.rig.elements
        for e in els:
            if not e.known:
                raise ConfigError(
                    f"element {e.name!r} has an unknown pose; the simulator needs every "
                    "element's pose to print it"
                )
        eye, zero = np.eye(3), np.zeros(3)
        where = {e.name: _on_sheet(e, eye, zero, self.mat_size_m) for e in els}
        for e in els:
            if where[e.name] == "partly":
                raise ConfigError(
                    f"element {e.name!r} sticks out of the mat "
                    f"({self.mat_size_m[0]} x {self.mat_size_m[1]} m)"
                )
        main = Sheet(
            "mat", eye, zero, self.mat_size_m, tuple(e.name for e in els if where[e.name] == "in")
        )
        out = [main]
        by_name = {e.name: e for e in els}

        def sheet_of(name: str) -> str:
            e = by_name[name]
            return name if e.parent is None or where[name] == "in" else sheet_of(e.parent)

        own: dict[str, list[str]] = {}
        for e in els:
            if where[e.name] != "in":
                own.setdefault(sheet_of(e.name), []).append(e.name)
        for root, names in own.items():
            r = by_name[root]
            if where[root] == "in":  # a nested element off its parent's sheet on the mat
                bad = next(n for n in names if n != root)
                raise ConfigError(f"element {bad!r} does not lie on its parent {root!r}'s sheet")
            side = r.size_m + 2.0 * MAT_MARGIN_M
            size = (side, side)
            R_ms, t_ms = np.asarray(r.R, np.float64), np.asarray(r.t, np.float64)
            for n in names:
                if _on_sheet(by_name[n], R_ms, t_ms, size) != "in":
                    raise ConfigError(
                        f"element {n!r} does not lie on its parent {root!r}'s sheet "
                        f"({side:g} x {side:g} m)"
                    )
            # the elements of the sheet in the rig's order (largest drawn first by the renderer)
            out.append(Sheet(root, R_ms, t_ms, size, tuple(n for n in by_name if n in names)))
        return out

    def markers_world(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """``(centre, normal, side)`` in the world (m) of every element that no other
        element of the rig contains (the squares an operator keeps in view)."""
        out = []
        for e in self.rig.elements:
            if e.parent is not None:
                continue
            R = self.R_world_mcs @ np.asarray(e.R)
            out.append((self.R_world_mcs @ np.asarray(e.t) + self.t_world_mcs, R[:, 2], e.size_m))
        return out


@dataclass
class Scene:
    """Everything the renderer draws and the trajectories must know. Units: metres."""

    name: str
    parts: list[Part]
    rigs: list[RigPlacement]
    reference_m: np.ndarray
    object_yaw_rad: float = 0.0
    floor_size_m: tuple[float, float] = (6.0, 6.0)
    floor_colour_bgr: tuple[int, int, int] = (132, 138, 138)
    floor_texture: str = "concrete"
    walls: list[Wall] = field(default_factory=list)
    lights: list[Light] = field(
        default_factory=lambda: [Light(np.array([0.3, -0.4, 0.87]) / 1.04, 0.6)]
    )
    ambient: float = 0.45
    bounds_min: np.ndarray | None = None
    bounds_max: np.ndarray | None = None
    description: str = ""
    seed: int = 0
    source: str = "(in code)"

    # -- frames -------------------------------------------------------------------------

    @property
    def T_world_object(self) -> np.ndarray:
        """Object frame: origin at the reference point (ball centre), axes = world axes
        turned by the object's yaw about z."""
        return geometry.to_matrix(rot_z(self.object_yaw_rad), self.reference_m)

    @property
    def primary(self) -> RigPlacement:
        return self.rigs[0]

    def with_primary_rig(self, rig: Rig) -> Scene:
        """A copy whose primary rig (``rigs[0]``) is ``rig``, lying at the same place
        (same ``T_world←MCS``) on the same mat; the mat grows (centred on the MCS origin,
        :data:`MAT_MARGIN_M` of sheet around the elements) if the rig's elements in the MCS
        plane do not fit it (elements out of that plane get sheets of their own).
        The scene's own rig (equal elements, e.g. loaded from the same file) keeps the
        scene's sheets. Other rigs are kept. Raises :class:`ConfigError` if an element
        cannot be printed (:meth:`RigPlacement.sheets`: an unknown pose, a nested element
        off its parent's sheet), or if the rig shares its name with another rig of the
        scene."""
        if not rig.elements:
            raise ConfigError(f"scene {self.name!r}: the printed rig {rig.name!r} has no elements")
        old = self.primary
        if rig.to_dict() == old.rig.to_dict():
            return replace(self, rigs=[replace(old, rig=rig), *self.rigs[1:]])
        others = {pl.rig.name for pl in self.rigs[1:]}
        if rig.name in others:
            raise ConfigError(
                f"scene {self.name!r}: the printed rig's name {rig.name!r} is already used "
                "by another rig of the scene (truth is keyed by rig name)"
            )
        mat = old.mat_size_m
        flat = [
            e
            for e in rig.elements
            if e.known and _on_sheet(e, np.eye(3), np.zeros(3), (np.inf, np.inf)) == "in"
        ]
        if flat and all(e.known for e in rig.elements):  # unknown: check_rig_fits says so
            corners = np.concatenate([e.corners_mcs() for e in flat])
            need = 2.0 * np.abs(corners[:, :2]).max(axis=0)
            if need[0] > mat[0] + 1e-9 or need[1] > mat[1] + 1e-9:
                mat = (
                    max(mat[0], float(need[0]) + 2 * MAT_MARGIN_M),
                    max(mat[1], float(need[1]) + 2 * MAT_MARGIN_M),
                )
        placement = replace(old, rig=rig, mat_size_m=mat)
        check_rig_fits(placement, f"scene {self.name!r}: printed rig {rig.name!r}")
        return replace(self, rigs=[placement, *self.rigs[1:]])

    def camera_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Where a camera may be (world AABB): the file's ``[bounds]`` or the floor/wall
        extent shrunk by 0.1 m, from 0.15 m to 2.5 m height."""
        if self.bounds_min is not None and self.bounds_max is not None:
            return self.bounds_min.copy(), self.bounds_max.copy()
        hx, hy = 0.5 * self.floor_size_m[0] - 0.1, 0.5 * self.floor_size_m[1] - 0.1
        return np.array([-hx, -hy, 0.15]), np.array([hx, hy, 2.5])

    def obstacles(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Axis-aligned boxes (min, max) a camera must not enter: every part and wall."""
        out = [p.aabb() for p in self.parts]
        for w in self.walls:
            lo = np.minimum(w.start_m, w.end_m)
            hi = np.maximum(w.start_m, w.end_m)
            out.append(
                (
                    np.array([lo[0] - 0.02, lo[1] - 0.02, 0.0]),
                    np.array([hi[0] + 0.02, hi[1] + 0.02, w.height_m]),
                )
            )
        return out

    def layout(self, shells_m: tuple[float, ...] | None = None) -> SceneLayout:
        """The :class:`plugins.sim.trajectory.SceneLayout` the trajectories need."""
        from plugins.sim.trajectory import SceneLayout

        lo, hi = self.camera_bounds()
        kw = {} if shells_m is None else {"shells_m": tuple(shells_m)}
        return SceneLayout(
            target_world=self.reference_m.copy(),
            T_world_mcs=self.primary.T_world_mcs,
            bounds_min=lo,
            bounds_max=hi,
            obstacles=self.obstacles(),
            markers=self.primary.markers_world(),
            **kw,
        )

    # -- loading ------------------------------------------------------------------------

    @classmethod
    def load(cls, name_or_path: str | Path) -> Scene:
        """A built-in scene by name (``pump-room``, ``narrow-bay`` …) or a TOML file path.

        A file with ``base = "<scene>"`` starts from that scene (a built-in name or a path
        relative to the file) and replaces each top-level key or table it gives itself
        (``[[rigs]]`` given: all the base's rigs are replaced)."""
        data, path = _read_scene(name_or_path)
        return cls.from_dict(data, source=str(path), base_dir=path.parent)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], source: str = "scene", base_dir: Path | None = None
    ) -> Scene:
        _check_keys(data, _TOP_KEYS, source)
        name = str(data.get("name", Path(source).stem))
        ref = data.get("reference", {})
        _check_keys(ref, {"position_m", "yaw_deg"}, f"{source} [reference]")
        reference = _vec(
            ref.get("position_m", [0.0, 0.0, 0.5]), 3, f"{source} reference.position_m"
        )
        parts = [
            _parse_part(p, f"{source} parts[{i}]", i) for i, p in enumerate(data.get("parts", []))
        ]
        if not parts:
            raise ConfigError(f"{source}: a scene needs at least one [[parts]] entry (the object)")
        rigs = [
            _parse_rig(r, f"{source} rigs[{i}]", base_dir)
            for i, r in enumerate(data.get("rigs", []))
        ]
        if not rigs:
            raise ConfigError(f"{source}: a scene needs at least one [[rigs]] entry (a marker)")
        floor = data.get("floor", {})
        _check_keys(floor, {"size_m", "colour", "texture"}, f"{source} [floor]")
        floor_tex = str(floor.get("texture", "concrete"))
        if floor_tex not in FLOOR_TEXTURES:
            raise ConfigError(
                f"{source} floor.texture: {floor_tex!r}; valid: {', '.join(FLOOR_TEXTURES)}"
            )
        walls = [
            _parse_wall(w, f"{source} walls[{i}]", i) for i, w in enumerate(data.get("walls", []))
        ]
        lights = []
        for i, li in enumerate(data.get("lights", [])):
            where = f"{source} lights[{i}]"
            _check_keys(li, {"direction", "intensity"}, where)
            d = _vec(li.get("direction", [0, 0, 1]), 3, f"{where}.direction")
            if np.linalg.norm(d) == 0:
                raise ConfigError(f"{where}.direction must not be zero")
            lights.append(Light(d / np.linalg.norm(d), float(li.get("intensity", 0.5))))
        bounds = data.get("bounds")
        bmin = bmax = None
        if bounds is not None:
            _check_keys(bounds, {"min_m", "max_m"}, f"{source} [bounds]")
            bmin = _vec(bounds.get("min_m"), 3, f"{source} bounds.min_m")
            bmax = _vec(bounds.get("max_m"), 3, f"{source} bounds.max_m")
            if np.any(bmin >= bmax):
                raise ConfigError(f"{source} [bounds]: min_m must be below max_m on every axis")
        kw: dict[str, Any] = {}
        if lights:
            kw["lights"] = lights
        return cls(
            name=name,
            description=str(data.get("description", "")),
            parts=parts,
            rigs=rigs,
            reference_m=reference,
            object_yaw_rad=math.radians(float(ref.get("yaw_deg", 0.0))),
            floor_size_m=tuple(_vec(floor.get("size_m", [6.0, 6.0]), 2, f"{source} floor.size_m")),
            floor_colour_bgr=parse_colour(floor.get("colour", "#8a8a84"), f"{source} floor.colour"),
            floor_texture=floor_tex,
            walls=walls,
            ambient=float(data.get("ambient", 0.45)),
            bounds_min=bmin,
            bounds_max=bmax,
            seed=int(data.get("seed", 0)),
            source=source,
            **kw,
        )


def _scene_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    text = str(name_or_path)
    builtins = builtin_scenes()
    if text in builtins:
        return builtins[text]
    path = Path(text)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if not path.is_file():
        raise ConfigError(
            f"scene {text!r}: not a built-in scene ({', '.join(builtins)}) and no such file"
        )
    return path


def _read_scene(
    name_or_path: str | Path, relative_to: Path | None = None, seen: tuple[Path, ...] = ()
) -> tuple[dict[str, Any], Path]:
    """The scene file's table with its ``base`` merged in (rig files of the base made
    absolute, so they resolve against the base's folder), and the file's path."""
    path = _scene_path(name_or_path, relative_to)
    if path.resolve() in seen:
        raise ConfigError(f"scene file {path}: its base chain comes back to it")
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"scene file {path}: cannot read: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scene file {path}: not valid TOML: {exc}") from exc
    base = data.pop("base", None)
    if base is None:
        return data, path
    if not isinstance(base, str):
        raise ConfigError(f"scene file {path}: base must be a scene name or file, got {base!r}")
    merged, base_path = _read_scene(base, path.parent, (*seen, path.resolve()))
    for rig in merged.get("rigs", []):
        if isinstance(rig, dict) and "file" in rig and not Path(rig["file"]).is_absolute():
            rig["file"] = str(base_path.parent / rig["file"])
    merged.update(data)
    return merged, path


_TOP_KEYS = {
    "name",
    "description",
    "ambient",
    "seed",
    "reference",
    "bounds",
    "floor",
    "walls",
    "lights",
    "parts",
    "rigs",
}
_PART_KEYS = {
    "name",
    "shape",
    "size_m",
    "radius_m",
    "length_m",
    "position_m",
    "rpy_deg",
    "colour",
    "texture",
    "label",
    "specular",
    "seed",
}
_RIG_KEYS = {
    "kind",
    "file",
    "name",
    "family_small",
    "family_big",
    "id",
    "inner_m",
    "outer_m",
    "position_m",
    "surface_z_m",
    "yaw_deg",
    "mat_size_m",
    "mat_colour",
}


def _check_keys(table: Any, valid: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - valid)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(sorted(valid))}"
        )


def _vec(value: Any, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(n)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected {n} numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: numbers must be finite, got {value!r}")
    return arr


def _parse_part(raw: dict[str, Any], where: str, index: int) -> Part:
    _check_keys(raw, _PART_KEYS, where)
    shape = raw.get("shape", "box")
    if shape not in SHAPES:
        raise ConfigError(f"{where}.shape: {shape!r}; valid: {', '.join(SHAPES)}")
    if shape == "box":
        size = _vec(raw.get("size_m"), 3, f"{where}.size_m")
    else:
        if "radius_m" not in raw or "length_m" not in raw:
            raise ConfigError(f"{where}: a cylinder needs radius_m and length_m")
        r = float(raw["radius_m"])
        size = np.array([2 * r, 2 * r, float(raw["length_m"])])
    if np.any(size <= 0):
        raise ConfigError(f"{where}: sizes must be positive metres")
    texture = str(raw.get("texture", "paint"))
    if texture not in PART_TEXTURES:
        raise ConfigError(f"{where}.texture: {texture!r}; valid: {', '.join(PART_TEXTURES)}")
    return Part(
        name=str(raw.get("name", f"part{index}")),
        shape=shape,
        size_m=size,
        position_m=_vec(raw.get("position_m"), 3, f"{where}.position_m"),
        R=rotation_rpy(_vec(raw.get("rpy_deg", [0, 0, 0]), 3, f"{where}.rpy_deg")),
        colour_bgr=parse_colour(raw.get("colour", "#808080"), f"{where}.colour"),
        texture=texture,
        label=str(raw.get("label", "")),
        specular=float(raw.get("specular", 0.0)),
        seed=int(raw.get("seed", index)),
    )


def _parse_wall(raw: dict[str, Any], where: str, index: int) -> Wall:
    _check_keys(raw, {"start_m", "end_m", "height_m", "colour", "texture"}, where)
    texture = str(raw.get("texture", "wall"))
    if texture not in WALL_TEXTURES:
        raise ConfigError(f"{where}.texture: {texture!r}; valid: {', '.join(WALL_TEXTURES)}")
    start = _vec(raw.get("start_m"), 2, f"{where}.start_m")
    end = _vec(raw.get("end_m"), 2, f"{where}.end_m")
    if np.linalg.norm(end - start) < 1e-3:
        raise ConfigError(f"{where}: start_m and end_m must differ")
    return Wall(
        start_m=start,
        end_m=end,
        height_m=float(raw.get("height_m", 3.0)),
        colour_bgr=parse_colour(raw.get("colour", "#b8b4a8"), f"{where}.colour"),
        texture=texture,
        seed=100 + index,
    )


def _parse_rig(raw: dict[str, Any], where: str, base_dir: Path | None) -> RigPlacement:
    _check_keys(raw, _RIG_KEYS, where)
    if "file" in raw:
        path = Path(raw["file"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        rig = Rig.load(path)
    else:
        kind = raw.get("kind", "nestmarker")
        if kind != "nestmarker":
            raise ConfigError(f"{where}.kind: {kind!r}; valid: nestmarker (or give file = ...)")
        rig = nestmarker(
            str(raw.get("family_small", "aruco:DICT_4X4_50")),
            str(raw.get("family_big", "nested-aruco:DICT_4X4_50")),
            raw.get("id", 0),
            inner_m=float(raw.get("inner_m", 0.040)),
            outer_m=float(raw.get("outer_m", 0.100)),
            name=str(raw.get("name", "nestmarker")),
        )
    xy = _vec(raw.get("position_m", [0.5, 0.0]), 2, f"{where}.position_m")
    z = float(raw.get("surface_z_m", 0.0)) + MAT_LIFT_M
    yaw = math.radians(float(raw.get("yaw_deg", 0.0)))
    mat = tuple(_vec(raw.get("mat_size_m", [0.16, 0.16]), 2, f"{where}.mat_size_m"))
    placement = RigPlacement(
        rig=rig,
        R_world_mcs=rot_z(yaw),
        t_world_mcs=np.array([xy[0], xy[1], z]),
        mat_size_m=(float(mat[0]), float(mat[1])),
        mat_colour_bgr=parse_colour(raw.get("mat_colour", "#f4f4f0"), f"{where}.mat_colour"),
    )
    check_rig_fits(placement, where)
    return placement


def check_rig_fits(placement: RigPlacement, where: str) -> None:
    """Every element must be printed flat on a sheet (:meth:`RigPlacement.sheets`): on the
    mat, or on a sheet of its own (a nested element on its parent's)."""
    try:
        placement.sheets()
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
