"""A small exact renderer for planar textured faces (numpy + OpenCV only).

Geometry
--------
Every surface of a scene is a convex planar polygon with a texture whose texel grid is an
affine map of the face's plane. For a pinhole camera ``x ~ K·X_cam`` the texture-to-image
map is then exactly the homography ``H = K · [e_u·du, e_v·dv, O_cam + ½(e_u·du + e_v·dv)]``
(texel centre ``(i, j)`` ↔ face point ``O + e_u·(i+½)·du + e_v·(j+½)·dv``, OpenCV's
pixel-centre convention on both sides), so ``cv2.warpPerspective`` of the texture into the
face's bounding box is geometrically exact. Textures are pre-filtered: each face keeps a
pyramid (``cv2.INTER_AREA`` halvings) and the level whose texel footprint at the face's
visible centre is closest to one pixel is warped (mipmap-like anti-aliasing; marker edges
are texture edges, so marker corners come out with sub-pixel accuracy).

Occlusion
---------
A per-pixel inverse-depth buffer. For a plane ``n·X = d`` (camera frame) the inverse depth
``1/z = (n·K⁻¹·[u, v, 1]) / d`` is affine in the pixel coordinates, so each face's depth is
written exactly with one fused multiply-add over its bounding box (a large face: over
each 64-row band of it, cut to the polygon's extent there); a face's pixels win where
their ``1/z`` is larger than the buffer's (nearer). Faces are clipped against the near
plane (z = ``near_m``) in camera space before projection; back faces are culled. Faces
are drawn front to back, the room's shell (floor, walls) after every part and mat, so
that almost every pixel is warped once; a rectangle whose pixels are all hidden costs no
warp.

Speed (issue 3: 1024×768 in ≤ 25 ms on one core): everything per face that is not pixel
work — culling, level choice, homographies — is computed for all faces at once with
numpy; the per-face loop only fills the coverage mask, tests depth and warps.

Lens distortion: the view is rendered undistorted on a canvas large enough for the whole
distorted field, then remapped through the exact inverse of OpenCV's distortion model
(``cv2.undistortPointsIter`` per output pixel, computed once).

Shading: flat Lambert per face from the scene's directional lights, baked into the
texture, plus a per-frame view-dependent Blinn-Phong highlight on faces with ``specular``
(added over the face: bright glints on painted metal as in the paper's Figure 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import cv2
import numpy as np

from edge import ConfigError, Intrinsics, geometry
from edge.markers import RigElement
from plugins.sim import textures
from plugins.sim.scene import Part, RigPlacement, Scene, Sheet

PART_PX_PER_M = 600.0  # texture density of object parts (1.7 mm per texel)
MAX_PART_TEXELS = 1024
FLOOR_TILE_M = 2.0
FLOOR_PX_PER_M = 320.0  # floor and walls: 3.1 mm per texel
WALL_TILE_M = 2.0
WALL_PX_PER_M = 320.0
PAD = 1  # texels of replicated border around every pyramid level
LEVEL_SIGMA = 0.8  # texels: smoothing of every pyramid level (see pyramid())
MARKER_PX_PER_M = 5000.0  # marker sheets: 0.2 mm per texel
CYLINDER_FACETS = 24  # facets of a cylinder with radius ≥ 0.1 m (16 below)
SHININESS = 60.0
BACKGROUND_BGR = (40, 40, 40)
BAND = 64  # rows per depth-test / warp band of a large face
BAND_MIN_AREA = 60_000  # px: faces with a larger box are depth-tested and warped by bands


@dataclass
class Face:
    """One convex planar polygon with its texture (world frame, metres).

    ``origin`` is the texture's top-left texel corner, ``eu``/``ev`` the unit directions of
    increasing texel column/row, ``extent_m`` the lengths the *whole* texture covers along
    them, ``polygon`` the face's vertices and
    ``normal`` its outward unit normal (faces are seen from the side it points to).
    ``levels`` is the texture pyramid, each level with a :data:`PAD`-texel border.
    """

    name: str
    kind: str  # "floor" | "wall" | "part" | "mat"
    origin: np.ndarray
    eu: np.ndarray
    ev: np.ndarray
    extent_m: tuple[float, float]
    polygon: np.ndarray
    normal: np.ndarray
    levels: list[np.ndarray]
    clean_levels: list[np.ndarray] | None = None
    specular: float = 0.0

    @property
    def centre(self) -> np.ndarray:
        return cast("np.ndarray", self.polygon.mean(axis=0))


@dataclass
class ElementTruth:
    """A marker element as the truth needs it: ``T_world←element`` and the face it is
    printed on."""

    key: str  # "<rig>/<element>"
    rig: str
    element: RigElement
    R_world: np.ndarray
    t_world: np.ndarray
    face_index: int


def pyramid(img: np.ndarray, min_side: int = 4, max_levels: int = 10) -> list[np.ndarray]:
    """Level 0 = ``img``; each next level halves both sides with ``cv2.INTER_AREA`` (exact
    area average, no shift: texel ``i`` of level ``k+1`` covers texels ``2i, 2i+1``).

    Every level is then smoothed with a small symmetric Gaussian (σ = :data:`LEVEL_SIGMA`
    texels): bilinear sampling of a box-filtered step puts its 50 % crossing up to 0.1
    texel off the true edge, of a smooth step almost exactly on it, which is what keeps
    marker corners sub-pixel exact at every distance. Each level is returned with a
    :data:`PAD`-texel replicated border (so that warping with a constant border, OpenCV's
    fast path, never darkens a face's edge pixels)."""
    levels = [img]
    while len(levels) < max_levels:
        h, w = levels[-1].shape[:2]
        if min(w, h) // 2 < min_side:
            break
        levels.append(cv2.resize(levels[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    out = []
    for lv in levels:
        smooth = cv2.GaussianBlur(lv, (0, 0), LEVEL_SIGMA, borderType=cv2.BORDER_REPLICATE)
        out.append(cv2.copyMakeBorder(smooth, PAD, PAD, PAD, PAD, cv2.BORDER_REPLICATE))
    return out


def _shade(scene: Scene, normal: np.ndarray) -> float:
    s = scene.ambient + sum(
        li.intensity * max(0.0, float(normal @ li.direction)) for li in scene.lights
    )
    return min(1.3, s)


def _shaded(img: np.ndarray, factor: float) -> np.ndarray:
    return cv2.convertScaleAbs(img, alpha=factor)


def _rect_face(
    name: str,
    kind: str,
    centre: np.ndarray,
    eu: np.ndarray,
    ev: np.ndarray,
    lu: float,
    lv: float,
    normal: np.ndarray,
    tex: np.ndarray,
    *,
    specular: float = 0.0,
    clean: np.ndarray | None = None,
) -> Face:
    origin = centre - 0.5 * lu * eu - 0.5 * lv * ev
    poly = np.array([origin, origin + lu * eu, origin + lu * eu + lv * ev, origin + lv * ev])
    return Face(
        name=name,
        kind=kind,
        origin=origin,
        eu=eu,
        ev=ev,
        extent_m=(lu, lv),
        polygon=poly,
        normal=normal,
        levels=pyramid(tex),
        clean_levels=pyramid(clean) if clean is not None else None,
        specular=specular,
    )


def _part_texture(part: Part, size: tuple[int, int], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = part.colour_bgr
    if part.texture == "rust":
        return textures.rust(rng, size, c)
    if part.texture == "stripes":
        return textures.stripes(rng, size, c)
    if part.texture == "label":
        return textures.label(rng, size, c, part.label)
    if part.texture == "metal":
        return textures.metal(rng, size, c)
    return textures.paint(rng, size, c)


def _tex_size(lu: float, lv: float) -> tuple[int, int]:
    w = int(np.clip(round(lu * PART_PX_PER_M), 4, MAX_PART_TEXELS))
    h = int(np.clip(round(lv * PART_PX_PER_M), 4, MAX_PART_TEXELS))
    return w, h


def box_faces(scene: Scene, part: Part, seed: int) -> list[Face]:
    """Six faces of a box part; side faces read upright (texture rows go down)."""
    R, p = part.R, part.position_m
    hx, hy, hz = 0.5 * np.asarray(part.size_m)
    up = R[:, 2]
    faces = []
    specs = [  # (local normal, half-depth along it, local u axis, u length, v axis, v length)
        (0, +1, hx),
        (0, -1, hx),
        (1, +1, hy),
        (1, -1, hy),
        (2, +1, hz),
        (2, -1, hz),
    ]
    half = (hx, hy, hz)
    for k, (axis, sign, depth) in enumerate(specs):
        n = sign * R[:, axis]
        texture_part = part
        if axis == 2:
            if part.texture in ("stripes", "label"):  # hazard bands / plates on sides only
                texture_part = Part(**{**part.__dict__, "texture": "paint"})
            eu = R[:, 0]
            ev = -sign * R[:, 1]
            lu, lv = 2 * half[0], 2 * half[1]
        else:
            eu = np.cross(-n, up)
            ev = -up
            other = 1 - axis
            lu, lv = 2 * half[other], 2 * half[2]
        centre = p + depth * n
        size = _tex_size(lu, lv)
        tex = _shaded(_part_texture(texture_part, size, seed * 16 + k), _shade(scene, n))
        faces.append(
            _rect_face(
                f"{part.name}.{k}", "part", centre, eu, ev, lu, lv, n, tex, specular=part.specular
            )
        )
    return faces


def cylinder_faces(scene: Scene, part: Part, seed: int, facets: int | None = None) -> list[Face]:
    """A cylinder (axis = the part's local z) as ``facets`` flat side strips and two caps.

    The side texture wraps once around the circumference; each strip gets its own slice,
    shaded for its own normal (a smooth gradient with a highlight band under specular)."""
    R, p = part.R, part.position_m
    r = 0.5 * float(part.size_m[0])
    if facets is None:
        facets = CYLINDER_FACETS if r >= 0.1 else 16
    length = float(part.size_m[2])
    axis = R[:, 2]
    chord = 2 * r * math.sin(math.pi / facets)
    w_total = int(np.clip(round(2 * math.pi * r * PART_PX_PER_M), facets * 4, 2048))
    h_tex = int(np.clip(round(length * PART_PX_PER_M), 4, MAX_PART_TEXELS))
    side = _part_texture(part, (w_total, h_tex), seed * 16)
    cols = np.round(np.linspace(0, w_total, facets + 1)).astype(int)
    faces = []
    for k in range(facets):
        a0, a1 = 2 * math.pi * k / facets, 2 * math.pi * (k + 1) / facets
        am = 0.5 * (a0 + a1)
        n = R @ np.array([math.cos(am), math.sin(am), 0.0])
        v0 = R @ np.array([r * math.cos(a0), r * math.sin(a0), 0.0])
        v1 = R @ np.array([r * math.cos(a1), r * math.sin(a1), 0.0])
        eu = (v1 - v0) / np.linalg.norm(v1 - v0)
        centre = p + 0.5 * (v0 + v1)
        strip = np.ascontiguousarray(side[:, cols[k] : cols[k + 1]])
        tex = _shaded(strip, _shade(scene, n))
        faces.append(
            _rect_face(
                f"{part.name}.side{k}",
                "part",
                centre,
                eu,
                -axis,
                chord,
                length,
                n,
                tex,
                specular=part.specular,
            )
        )
    cap_px = int(np.clip(round(2 * r * PART_PX_PER_M), 4, MAX_PART_TEXELS))
    for sign in (+1, -1):
        n = sign * axis
        centre = p + sign * 0.5 * length * axis
        eu = R[:, 0]
        ev = -sign * R[:, 1]
        tex = _shaded(_part_texture(part, (cap_px, cap_px), seed * 16 + 7 + sign), _shade(scene, n))
        face = _rect_face(
            f"{part.name}.cap{sign:+d}",
            "part",
            centre,
            eu,
            ev,
            2 * r,
            2 * r,
            n,
            tex,
            specular=part.specular,
        )
        # The cap polygon is the inscribed facet ring (same vertices as the side strips).
        ang = 2 * math.pi * np.arange(facets) / facets
        if sign < 0:
            ang = ang[::-1]
        ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros(facets)], axis=1)
        face.polygon = ring @ R.T + centre
        faces.append(face)
    return faces


def _tiled(tile: np.ndarray, width: int, height: int) -> np.ndarray:
    th, tw = tile.shape[:2]
    reps = (math.ceil(height / th), math.ceil(width / tw), 1)
    return np.ascontiguousarray(np.tile(tile, reps)[:height, :width])


def floor_face(scene: Scene) -> Face:
    """The floor rectangle (centred on the world origin), a repeating 2 m concrete tile."""
    sx, sy = scene.floor_size_m
    rng = np.random.default_rng(scene.seed * 7 + 1)
    tile_px = round(FLOOR_TILE_M * FLOOR_PX_PER_M)
    if scene.floor_texture == "concrete":
        tile = textures.concrete(rng, (tile_px, tile_px), scene.floor_colour_bgr)
    else:
        tile = textures.paint(rng, (tile_px, tile_px), scene.floor_colour_bgr, variation=0.02)
    n = np.array([0.0, 0.0, 1.0])
    tex = _tiled(
        _shaded(tile, _shade(scene, n)), round(sx * FLOOR_PX_PER_M), round(sy * FLOOR_PX_PER_M)
    )
    return _rect_face(
        "floor", "floor", np.zeros(3), np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), sx, sy, n, tex
    )


def wall_faces(scene: Scene) -> list[Face]:
    """Each wall as one face towards the reference point, a 2 m wide repeating tile."""
    faces = []
    for i, w in enumerate(scene.walls):
        a = np.array([w.start_m[0], w.start_m[1], 0.0])
        b = np.array([w.end_m[0], w.end_m[1], 0.0])
        along = (b - a) / np.linalg.norm(b - a)
        n = np.cross(np.array([0.0, 0.0, 1.0]), along)
        if n @ (scene.reference_m - a) < 0:  # face the object
            n = -n
        eu = np.cross(-n, np.array([0.0, 0.0, 1.0]))  # right when looking at the wall
        length = float(np.linalg.norm(b - a))
        rng = np.random.default_rng(w.seed)
        tile_w = round(WALL_TILE_M * WALL_PX_PER_M)
        h_px = round(w.height_m * WALL_PX_PER_M)
        if w.texture == "wall":
            tile = textures.wall(rng, (tile_w, h_px), w.colour_bgr, w.height_m)
        else:
            tile = textures.paint(rng, (tile_w, h_px), w.colour_bgr)
        tex = _tiled(_shaded(tile, _shade(scene, n)), round(length * WALL_PX_PER_M), h_px)
        centre = 0.5 * (a + b) + np.array([0.0, 0.0, 0.5 * w.height_m])
        faces.append(
            _rect_face(
                f"wall{i}",
                "wall",
                centre,
                eu,
                np.array([0.0, 0.0, -1.0]),
                length,
                w.height_m,
                n,
                tex,
            )
        )
    return faces


def mat_textures(
    placement: RigPlacement, host: Any, px_per_m: float, seed: int, sheet: Sheet | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A sheet of the rig (default: the mat) with its printed marker elements, and the clean
    sheet (BGR), ``px_per_m`` texels per metre. Elements are drawn largest first so nested
    children land on top.

    Texel ``(i, j)`` centre ↔ sheet point ``(-Lx/2 + (i+½)/ppm, Ly/2 - (j+½)/ppm, 0)``
    (``T_MCS←sheet`` maps it to the MCS; for the mat that is the identity)."""
    if sheet is None:
        sheet = placement.sheets()[0]
    lx, ly = sheet.size_m
    w, h = round(lx * px_per_m), round(ly * px_per_m)
    rng = np.random.default_rng(seed)
    clean = textures.mat(rng, (w, h), placement.mat_colour_bgr)
    grey = np.full((h, w), 255, np.uint8)
    cover = np.zeros((h, w), np.uint8)
    sx, sy = w / lx, h / ly
    on_sheet = [e for e in placement.rig.elements if e.name in sheet.elements]
    for e in sorted(on_sheet, key=lambda el: -el.size_m):
        try:
            family = host.marker_family(e.family)
        except Exception as exc:
            raise ConfigError(
                f"scene rig {placement.rig.name!r}: element {e.name!r}: {exc}"
            ) from exc
        art = np.asarray(family.artwork(e, px_per_m))
        if art.ndim == 3:
            art = cv2.cvtColor(art, cv2.COLOR_BGR2GRAY)
        n = art.shape[0]
        if art.shape != (n, n) or art.dtype != np.uint8:
            raise ConfigError(
                f"marker family {e.family!r} returned artwork of shape {art.shape} "
                f"{art.dtype}; expected a square uint8 image"
            )
        s = e.size_m
        # artwork pixel centre (a, b) ↔ element-local (−s/2 + (a+½)s/n, s/2 − (b+½)s/n)
        # ↔ sheet = R·local + t ↔ texel (x·sx + Lx·sx/2 − ½, Ly·sy/2 − y·sy − ½)
        R_se = sheet.R_mcs_sheet.T @ np.asarray(e.R)
        t_se = sheet.R_mcs_sheet.T @ (np.asarray(e.t) - sheet.t_mcs_sheet)
        R = R_se[:2, :2]
        t = t_se[:2]
        A_local = np.array([[s / n, 0.0, -s / 2 + 0.5 * s / n], [0.0, -s / n, s / 2 - 0.5 * s / n]])
        M_mcs = np.eye(3)
        M_mcs[:2, :2] = R @ A_local[:, :2]
        M_mcs[:2, 2] = R @ A_local[:, 2] + t
        T_tex = np.array(
            [[sx, 0.0, 0.5 * lx * sx - 0.5], [0.0, -sy, 0.5 * ly * sy - 0.5], [0, 0, 1]]
        )
        A = (T_tex @ M_mcs)[:2]
        ident = np.allclose(A[:, :2], np.eye(2), atol=1e-9) and np.allclose(
            A[:, 2], np.round(A[:, 2]), atol=1e-6
        )
        if ident:
            x0, y0 = round(A[0, 2]), round(A[1, 2])
            grey[y0 : y0 + n, x0 : x0 + n] = art
            cover[y0 : y0 + n, x0 : x0 + n] = 255
        else:
            warped = cv2.warpAffine(art, A, (w, h), flags=cv2.INTER_AREA, borderValue=255)
            m = cv2.warpAffine(np.full_like(art, 255), A, (w, h), flags=cv2.INTER_LINEAR)
            alpha = m.astype(np.float32) / 255.0
            grey = (grey * (1 - alpha) + warped * alpha + 0.5).astype(np.uint8)
            cover = np.maximum(cover, m)
    # Printed ink over the sheet: black stays black, white paper shows the sheet colour.
    ink = grey.astype(np.float32)[..., None] / 255.0
    printed = clean.astype(np.float32) * ink
    alpha = cover.astype(np.float32)[..., None] / 255.0
    img = clean.astype(np.float32) * (1 - alpha) + printed * alpha
    return np.clip(img + 0.5, 0, 255).astype(np.uint8), clean


@dataclass
class SceneModel:
    """A scene turned into textured faces, plus the marker elements' world poses."""

    scene: Scene
    faces: list[Face]
    elements: list[ElementTruth]
    mat_faces: dict[str, int] = field(default_factory=dict)  # rig name → face index

    @classmethod
    def build(cls, scene: Scene, host: Any, marker_px_per_m: float = MARKER_PX_PER_M) -> SceneModel:
        """Faces of floor, walls, every part and every rig's mat (artwork from the marker
        families registered on ``host``)."""
        faces = [floor_face(scene), *wall_faces(scene)]
        for i, part in enumerate(scene.parts):
            seed = scene.seed * 1000 + part.seed * 37 + i
            if part.shape == "box":
                faces += box_faces(scene, part, seed)
            else:
                faces += cylinder_faces(scene, part, seed)
        elements: list[ElementTruth] = []
        mat_faces: dict[str, int] = {}
        for k, pl in enumerate(scene.rigs):
            by_name = {e.name: e for e in pl.rig.elements}
            for j, sheet in enumerate(pl.sheets()):
                seed = scene.seed * 31 + k + 1009 * j  # j = 0: the mat, seeded as before
                tex, clean = mat_textures(pl, host, marker_px_per_m, seed, sheet)
                R_ws, t_ws = geometry.compose(
                    pl.R_world_mcs, pl.t_world_mcs, sheet.R_mcs_sheet, sheet.t_mcs_sheet
                )
                n = R_ws[:, 2]
                shade = _shade(scene, n)
                lx, ly = sheet.size_m
                name = f"mat:{pl.rig.name}" + ("" if j == 0 else f"/{sheet.name}")
                face = _rect_face(
                    name, "mat", t_ws, R_ws[:, 0], -R_ws[:, 1], lx, ly, n,
                    _shaded(tex, shade), clean=_shaded(clean, shade),
                )  # fmt: skip
                faces.append(face)
                if j == 0:
                    mat_faces[pl.rig.name] = len(faces) - 1
                for en in sheet.elements:
                    e = by_name[en]
                    R, t = geometry.compose(pl.R_world_mcs, pl.t_world_mcs, e.R, e.t)
                    elements.append(
                        ElementTruth(
                            f"{pl.rig.name}/{e.name}", pl.rig.name, e, R, t, len(faces) - 1
                        )
                    )
        order = {
            f"{pl.rig.name}/{e.name}": i for pl in scene.rigs for i, e in enumerate(pl.rig.elements)
        }
        rig_index = {pl.rig.name: k for k, pl in enumerate(scene.rigs)}
        elements.sort(key=lambda el: (rig_index[el.rig], order[el.key]))
        return cls(scene, faces, elements, mat_faces)


@dataclass
class RenderOutput:
    """One rendered view. ``image`` BGR uint8 at the camera's size (distorted if the
    intrinsics have distortion); ``inv_depth`` float32 ``1/z`` (1/m, 0 = nothing) on the
    undistorted canvas whose intrinsics are ``canvas_K`` (same as ``K`` without distortion).
    """

    image: np.ndarray
    inv_depth: np.ndarray
    canvas_K: np.ndarray
    canvas_offset: tuple[int, int]


@dataclass
class _ViewFaces:
    """Every face of the model in the camera frame for one view (see
    :meth:`Renderer._view_faces`). Per vertex: ``Vc`` (camera frame, m), ``uv`` and
    ``pts16`` (canvas px, and in 1/16 px for ``cv2.fillConvexPoly``). Per face: the canvas
    box ``umin``…``vmax`` (px), ``needs_clip`` (crosses the near plane), camera-frame
    ``normals``, ``origins``, texture axes ``eus``/``evs`` and ``centroids``,
    ``depth_planes`` (a, b, c with 1/z = a·u + b·v + c) and ``glints``. ``todo`` are the faces
    to draw in drawing order; ``H``/``tex`` their homographies and pyramid levels."""

    Vc: np.ndarray
    uv: np.ndarray
    pts16: np.ndarray
    umin: np.ndarray
    umax: np.ndarray
    vmin: np.ndarray
    vmax: np.ndarray
    needs_clip: np.ndarray
    todo: np.ndarray
    normals: np.ndarray
    origins: np.ndarray
    eus: np.ndarray
    evs: np.ndarray
    centroids: np.ndarray
    depth_planes: np.ndarray
    glints: np.ndarray
    H: np.ndarray
    tex: list[np.ndarray]


@dataclass
class _FaceWindow:
    """Where one face lands on the canvas: the box ``x0, y0, width, height`` (px), the
    polygon's vertices relative to it in 1/16 px, its centroid (camera frame, m) and
    whether it was clipped against the near plane."""

    x0: int
    y0: int
    width: int
    height: int
    pts16: np.ndarray
    centroid: np.ndarray
    clipped: bool


class Renderer:
    """Renders a :class:`SceneModel` for one :class:`Intrinsics`.

    ``render(R_world_cam, position)`` takes the camera pose in the world (OpenCV camera
    axes, metres) and returns a :class:`RenderOutput`."""

    def __init__(self, model: SceneModel, intrinsics: Intrinsics, near_m: float = 0.02) -> None:
        self.model = model
        self.intrinsics = intrinsics
        self.near_m = near_m
        self.K = intrinsics.K.copy()
        self.distorted = bool(np.any(np.abs(intrinsics.dist) > 0))
        w, h = intrinsics.size
        self._maps = None
        off = (0, 0)
        cw, ch = w, h
        if self.distorted:
            self._maps, off, (cw, ch) = self._distortion_maps()
        self.canvas_size = (cw, ch)
        self.canvas_offset = off
        self.canvas_K = self.K.copy()
        self.canvas_K[0, 2] += off[0]
        self.canvas_K[1, 2] += off[1]
        self.Kinv = np.linalg.inv(self.canvas_K)
        self._background = np.empty((ch, cw, 3), np.uint8)
        self._background[:] = BACKGROUND_BGR
        self._U = np.ascontiguousarray(
            np.broadcast_to(np.arange(cw, dtype=np.float32)[None, :], (ch, cw))
        )
        self._V = np.ascontiguousarray(
            np.broadcast_to(np.arange(ch, dtype=np.float32)[:, None], (ch, cw))
        )

    def _distortion_maps(
        self,
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[int, int], tuple[int, int]]:
        w, h = self.intrinsics.size
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x name of the overload
            und = cv2.undistortPointsIter(pts, self.K, self.intrinsics.dist, None, self.K, crit)
        else:
            und = cv2.undistortPoints(
                pts, self.K, self.intrinsics.dist, R=None, P=self.K, criteria=crit
            )
        und = und.reshape(h, w, 2)
        lo = np.floor(und.reshape(-1, 2).min(axis=0)) - 2
        hi = np.ceil(und.reshape(-1, 2).max(axis=0)) + 2
        off = (int(max(0, -lo[0])), int(max(0, -lo[1])))
        cw = int(max(w, hi[0] + 1)) + off[0]
        ch = int(max(h, hi[1] + 1)) + off[1]
        mx = (und[..., 0] + off[0]).astype(np.float32)
        my = (und[..., 1] + off[1]).astype(np.float32)
        m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        return (m1, m2), off, (cw, ch)

    def view(self, R_world_cam: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``T_cam←world`` as ``(R, t)``."""
        R_cw = np.asarray(R_world_cam, dtype=np.float64).T
        return R_cw, -R_cw @ np.asarray(position, dtype=np.float64).reshape(3)

    def _pack(self) -> None:
        """All faces' vertices in one array, for the vectorised culling pre-pass."""
        faces = self.model.faces
        self._verts = np.concatenate([f.polygon for f in faces])
        counts = np.array([len(f.polygon) for f in faces])
        self._starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self._counts = counts
        self._normals = np.array([f.normal for f in faces])
        self._origins = np.array([f.origin for f in faces])
        self._eus = np.array([f.eu for f in faces])
        self._evs = np.array([f.ev for f in faces])
        self._centres = np.array([f.centre for f in faces])
        self._specular = np.array([f.specular for f in faces])
        self._shell = np.array([f.kind in ("floor", "wall") for f in faces])
        # texel size (du, dv) per pyramid level, m; the pyramid levels carry a PAD border
        self._texel = [
            [
                (f.extent_m[0] / (lv.shape[1] - 2 * PAD), f.extent_m[1] / (lv.shape[0] - 2 * PAD))
                for lv in f.levels
            ]
            for f in faces
        ]
        self._texel_clean = [
            None
            if f.clean_levels is None
            else [
                (f.extent_m[0] / (lv.shape[1] - 2 * PAD), f.extent_m[1] / (lv.shape[0] - 2 * PAD))
                for lv in f.clean_levels
            ]
            for f in faces
        ]
        # The same as arrays for the vectorised level choice: (faces, levels, 2), NaN-padded.
        n_lev = max(len(t) for t in self._texel)
        n_lev = max([n_lev] + [len(t) for t in self._texel_clean if t is not None])
        self._texels = np.full((len(faces), n_lev, 2), np.nan)
        self._texels_clean = np.full((len(faces), n_lev, 2), np.nan)
        self._nlev = np.array([len(t) for t in self._texel])
        self._nlev_clean = self._nlev.copy()
        self._has_clean = np.array([t is not None for t in self._texel_clean])
        for i, (tx, tc) in enumerate(zip(self._texel, self._texel_clean, strict=True)):
            self._texels[i, : len(tx)] = tx
            tc = tx if tc is None else tc
            self._texels_clean[i, : len(tc)] = tc
            self._nlev_clean[i] = len(tc)

    def render(
        self, R_world_cam: np.ndarray, position: np.ndarray, *, clean: bool = False
    ) -> RenderOutput:
        """Render the view from camera pose ``R_world←cam``, ``position`` (world, m).
        ``clean`` draws the marker sheets without their printed markers.

        The steps: every face in the camera frame at once, culled and sorted front to back
        (:meth:`_view_faces`); each face drawn into the canvas and its depth buffer
        (:meth:`_draw_face`); the canvas remapped through the lens distortion
        (:meth:`_distort`)."""
        if not hasattr(self, "_verts"):
            self._pack()
        cw, ch = self.canvas_size
        img = self._background.copy()  # (``img[:] = colour`` broadcasts slowly: 7 ms)
        zbuf = np.zeros((ch, cw), np.float32)
        vf = self._view_faces(R_world_cam, position, clean)
        first = True  # nothing drawn yet: the first face needs no depth test
        for k_face, index in enumerate(vf.todo):
            if self._draw_face(img, zbuf, vf, k_face, index, first, clean):
                first = False
        return RenderOutput(self._distort(img), zbuf, self.canvas_K, self.canvas_offset)

    def _view_faces(self, R_world_cam: np.ndarray, position: np.ndarray, clean: bool) -> _ViewFaces:
        """Every face in the camera frame for one view, vectorised over all faces: the
        culling pre-pass (back faces, faces behind the camera, faces off the canvas), the
        drawing order, the depth planes, the glints and each face's pyramid level and
        homography (canvas px ← padded texels) from the texel footprint at its centroid
        (clipped faces: redone on the clipped polygon when drawn)."""
        cw, ch = self.canvas_size
        R_cw, t_cw = self.view(R_world_cam, position)
        C = np.asarray(position, dtype=np.float64).reshape(3)
        Kc = self.canvas_K
        fx, fy, cx, cy = Kc[0, 0], Kc[1, 1], Kc[0, 2], Kc[1, 2]
        near = self.near_m
        front = np.einsum("ij,ij->i", C - self._origins, self._normals) > 1e-9
        Vc = self._verts @ R_cw.T + t_cw
        z = Vc[:, 2]
        zc = np.maximum(z, near)
        u = fx * Vc[:, 0] / zc + cx
        v = fy * Vc[:, 1] / zc + cy
        st = self._starts
        zmin = np.minimum.reduceat(z, st)
        zmax = np.maximum.reduceat(z, st)
        umin, umax = np.minimum.reduceat(u, st), np.maximum.reduceat(u, st)
        vmin, vmax = np.minimum.reduceat(v, st), np.maximum.reduceat(v, st)
        needs_clip = zmin < near
        on_canvas = needs_clip | ((umax >= -1) & (umin <= cw) & (vmax >= -1) & (vmin <= ch))
        todo = np.nonzero(front & (zmax >= near) & on_canvas)[0]
        # Front to back, the room's shell (floor, walls) last: it can hide no part, and a
        # floor drawn early (its near edge is close) would be overdrawn by every part on it.
        order = np.lexsort((np.maximum(zmin[todo], near), self._shell[todo]))
        todo = todo[order]
        nc_all = self._normals @ R_cw.T
        oc_all = self._origins @ R_cw.T + t_cw
        eu_all = self._eus @ R_cw.T
        ev_all = self._evs @ R_cw.T
        centroids = np.add.reduceat(Vc, st, axis=0) / self._counts[:, None]
        uv_all = np.stack([u, v], axis=1)
        d_all = np.einsum("ij,ij->i", nc_all, oc_all)
        abc_all = (nc_all @ self.Kinv) / d_all[:, None]  # 1/z = a·u + b·v + c per face
        H_all, tex_all = self._homographies(todo, centroids, nc_all, oc_all, eu_all, ev_all, clean)
        return _ViewFaces(
            Vc=Vc,
            uv=uv_all,
            pts16=np.round(uv_all * 16.0).astype(np.int32),
            umin=umin,
            umax=umax,
            vmin=vmin,
            vmax=vmax,
            needs_clip=needs_clip,
            todo=todo,
            normals=nc_all,
            origins=oc_all,
            eus=eu_all,
            evs=ev_all,
            centroids=centroids,
            depth_planes=abc_all,
            glints=self._glints(C),
            H=H_all,
            tex=tex_all,
        )

    def _glints(self, C: np.ndarray) -> np.ndarray:
        """The view-dependent Blinn-Phong glint of every face (0..255 added) seen from the
        camera centre ``C`` (world, m)."""
        glints = np.zeros(len(self.model.faces))
        shiny = np.nonzero(self._specular > 0)[0]
        if len(shiny):
            vdir = C - self._centres[shiny]
            vdir /= np.linalg.norm(vdir, axis=1, keepdims=True)
            spec = np.zeros(len(shiny))
            for li in self.model.scene.lights:
                hv = li.direction + vdir
                hv /= np.linalg.norm(hv, axis=1, keepdims=True)
                cosang = np.einsum("ij,ij->i", self._normals[shiny], hv)
                spec += li.intensity * np.maximum(cosang, 0.0) ** SHININESS
            glints[shiny] = 255.0 * self._specular[shiny] * spec
        return glints

    def _face_window(self, vf: _ViewFaces, index: int) -> _FaceWindow | None:
        """Where face ``index`` lands on the canvas: its polygon's pixels (clipped against
        the near plane first if it crosses it), their bounding box and the polygon's
        centroid (camera frame); None if nothing of it is on the canvas."""
        cw, ch = self.canvas_size
        s0, cnt = self._starts[index], self._counts[index]
        clipped = bool(vf.needs_clip[index])
        if clipped:
            poly = geometry.clip_near(vf.Vc[s0 : s0 + cnt], self.near_m)
            if len(poly) < 3:
                return None
            uvw = poly @ self.canvas_K.T
            uv = uvw[:, :2] / uvw[:, 2:3]
            x0 = max(0, math.floor(uv[:, 0].min()))
            x1 = min(cw, math.floor(uv[:, 0].max()) + 2)
            y0 = max(0, math.floor(uv[:, 1].min()))
            y1 = min(ch, math.floor(uv[:, 1].max()) + 2)
            centroid = poly.mean(axis=0)
        else:
            uv = vf.uv[s0 : s0 + cnt]
            x0 = max(0, math.floor(vf.umin[index]))
            x1 = min(cw, math.floor(vf.umax[index]) + 2)
            y0 = max(0, math.floor(vf.vmin[index]))
            y1 = min(ch, math.floor(vf.vmax[index]) + 2)
            centroid = vf.centroids[index]
        if x0 >= x1 or y0 >= y1:
            return None
        if clipped:
            pts = np.round((uv - (x0, y0)) * 16.0).astype(np.int32)
        else:
            pts = vf.pts16[s0 : s0 + cnt] - np.array([16 * x0, 16 * y0], np.int32)
        return _FaceWindow(x0, y0, x1 - x0, y1 - y0, pts, centroid, clipped)

    @staticmethod
    def _coverage(win: _FaceWindow) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
        """The face's coverage mask in its window and the rectangles to draw it by: the
        whole window, or for a large face one per row band, cut to the polygon's extent in
        it (so a hidden part of a face costs no warp and no depth write)."""
        ww, hh = win.width, win.height
        mask = np.zeros((hh, ww), np.uint8)
        cv2.fillConvexPoly(mask, win.pts16, 255, cv2.LINE_8, 4)
        if ww * hh > BAND_MIN_AREA:
            rects = []
            for by in range(0, hh, BAND):
                bx, sy, bw, bh = cv2.boundingRect(mask[by : by + BAND])
                if bw:
                    rects.append((bx, by + sy, bw, bh))
        else:
            rects = [(0, 0, ww, hh)]
        return mask, rects

    def _draw_face(
        self,
        img: np.ndarray,
        zbuf: np.ndarray,
        vf: _ViewFaces,
        k_face: int,
        index: int,
        first: bool,
        clean: bool,
    ) -> bool:
        """Draw face ``index`` (the ``k_face``-th in drawing order) into the canvas ``img``
        and the inverse-depth buffer ``zbuf``, rectangle by rectangle: the depth test
        (skipped for the ``first`` face drawn), the warp of its texture and the writes.
        Returns True if any pixel of it was drawn."""
        win = self._face_window(vf, index)
        if win is None:
            return False
        mask, rects = self._coverage(win)
        a, b, c = (float(v) for v in vf.depth_planes[index])
        H = None
        glint = vf.glints[index]
        drawn = False
        for rx, ry, rw, rh in rects:
            ax, ay = win.x0 + rx, win.y0 + ry
            m = mask[ry : ry + rh, rx : rx + rw]
            invz = cv2.addWeighted(
                self._U[ay : ay + rh, ax : ax + rw],
                a,
                self._V[ay : ay + rh, ax : ax + rw],
                b,
                c,
            )
            zroi = zbuf[ay : ay + rh, ax : ax + rw]
            if not first:
                closer = cv2.compare(invz, zroi, cv2.CMP_GT)
                cv2.bitwise_and(closer, m, dst=m)
            vx, vy, vw, vh = cv2.boundingRect(m)
            if vw == 0:
                continue
            if H is None:
                if win.clipped:
                    H, tex = self._face_homography(
                        index,
                        self.model.faces[index],
                        win.centroid,
                        vf.normals[index],
                        vf.origins[index],
                        vf.eus[index],
                        vf.evs[index],
                        clean,
                    )
                else:
                    H, tex = vf.H[k_face], vf.tex[k_face]
            sub = m[vy : vy + vh, vx : vx + vw]
            ox, oy = ax + vx, ay + vy
            Hs = np.array(((1.0, 0.0, -ox), (0.0, 1.0, -oy), (0.0, 0.0, 1.0))) @ H
            warped = cv2.warpPerspective(
                tex, Hs, (vw, vh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
            )
            if glint >= 1.0:
                cv2.convertScaleAbs(warped, dst=warped, alpha=1.0, beta=glint)
            cv2.copyTo(warped, sub, img[oy : oy + vh, ox : ox + vw])
            cv2.copyTo(invz, m, zroi)
            drawn = True
        return drawn

    def _distort(self, img: np.ndarray) -> np.ndarray:
        """The undistorted canvas remapped to the camera's distorted image (the canvas
        itself without distortion)."""
        if self._maps is None:
            return img
        return cv2.remap(
            img, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )

    def _homographies(
        self,
        todo: np.ndarray,
        centroids: np.ndarray,
        nc_all: np.ndarray,
        oc_all: np.ndarray,
        eu_all: np.ndarray,
        ev_all: np.ndarray,
        clean: bool,
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Vectorised :meth:`_face_homography` for the faces ``todo`` at their unclipped
        centroids: homographies (n×3×3) and the chosen pyramid level of each."""
        if not len(todo):
            return np.zeros((0, 3, 3)), []
        use_clean = self._has_clean[todo] if clean else np.zeros(len(todo), bool)
        texels = np.where(use_clean[:, None, None], self._texels_clean[todo], self._texels[todo])
        nlev = np.where(use_clean, self._nlev_clean[todo], self._nlev[todo])
        Kc = self.canvas_K
        cen = centroids[todo]
        n_c = nc_all[todo]
        cz = np.maximum(cen[:, 2], self.near_m)
        ndot = np.abs(np.einsum("ij,ij->i", n_c, cen))
        px_area = Kc[0, 0] * Kc[1, 1] * texels[:, 0, 0] * texels[:, 0, 1] * ndot / cz**3
        level = np.floor(-0.5 * np.log2(px_area + 1e-30) + 0.5).astype(np.int64)
        level = np.minimum(np.maximum(level, 0), nlev - 1)
        duv = texels[np.arange(len(todo)), level]
        M = np.empty((len(todo), 3, 3))
        M[:, :, 0] = eu_all[todo] * duv[:, 0:1]
        M[:, :, 1] = ev_all[todo] * duv[:, 1:2]
        M[:, :, 2] = oc_all[todo] + (0.5 - PAD) * (M[:, :, 0] + M[:, :, 1])
        H = np.einsum("ij,njk->nik", Kc, M)
        faces = self.model.faces
        tex = [
            (faces[i].clean_levels if u else faces[i].levels)[lv]
            for i, u, lv in zip(todo.tolist(), use_clean.tolist(), level.tolist(), strict=True)
        ]
        return H, tex

    def _face_homography(
        self,
        index: int,
        face: Face,
        centroid: np.ndarray,
        n_c: np.ndarray,
        o_c: np.ndarray,
        eu_c: np.ndarray,
        ev_c: np.ndarray,
        clean: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pyramid level of face ``index`` for this view and the homography (canvas pixels ←
        padded texels of that level); camera-frame normal, origin and texture axes."""
        clean_texel = self._texel_clean[index] if clean else None
        if clean_texel is not None and face.clean_levels is not None:
            levels, texel = face.clean_levels, clean_texel
        else:
            levels, texel = face.levels, self._texel[index]
        Kc = self.canvas_K
        # Texel footprint at the visible part's centroid picks the pyramid level:
        # pixel area of one texel = f² · du·dv · |n·r̂| / (|r|² · r̂_z³) = f²·du·dv·|n·r|/z³.
        cx_, cy_, cz_ = centroid
        ndot = abs(n_c[0] * cx_ + n_c[1] * cy_ + n_c[2] * cz_)
        px_area = Kc[0, 0] * Kc[1, 1] * texel[0][0] * texel[0][1] * ndot / cz_**3
        level = min(max(math.floor(-0.5 * math.log2(px_area + 1e-30) + 0.5), 0), len(levels) - 1)
        du, dv = texel[level]
        M = np.empty((3, 3))
        M[:, 0] = eu_c * du
        M[:, 1] = ev_c * dv
        M[:, 2] = o_c + (0.5 - PAD) * (M[:, 0] + M[:, 1])
        return Kc @ M, levels[level]

    # -- truth helpers -----------------------------------------------------------------

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (n×3, m) to distorted image pixels (n×2), OpenCV model."""
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.intrinsics.dist)
        return uv.reshape(-1, 2)

    def unoccluded(
        self,
        out: RenderOutput,
        points_cam: np.ndarray,
        face_index: int,
        R_cw: np.ndarray,
        t_cw: np.ndarray,
        rel_tol: float = 2e-4,
    ) -> np.ndarray:
        """For points lying on face ``face_index``: True where the face itself is what the
        rendered view shows at the point's pixel (in view, in front, not hidden)."""
        face = self.model.faces[face_index]
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        ok = pts[:, 2] > self.near_m
        uvw = pts @ out.canvas_K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3]
        ch, cw = out.inv_depth.shape
        res = np.zeros(len(pts), bool)
        n_c = R_cw @ face.normal
        d = float(n_c @ (R_cw @ face.origin + t_cw))
        if abs(d) < 1e-12:
            return res
        abc = (n_c @ np.linalg.inv(out.canvas_K)) / d
        for i in np.nonzero(ok)[0]:
            u, v = round(uv[i, 0]), round(uv[i, 1])
            if not (0 <= u < cw and 0 <= v < ch):
                continue
            expected = abc[0] * u + abc[1] * v + abc[2]
            res[i] = (
                expected > 0 and abs(float(out.inv_depth[v, u]) - expected) <= rel_tol * expected
            )
        return res
