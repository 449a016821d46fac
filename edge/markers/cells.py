"""Interior correspondences of a decoded square marker: its cell boundaries.

Four outer corners of a 30-px square cannot pin its tilt: most of a marker's edges are
inside it, between its cells. Once a marker is decoded its cell pattern is known (a
:class:`CellGrid`: dark, light or unknown per cell), so every grid line of the pattern
(the lines between cell columns and between cell rows) can be found in the image the way
:func:`edge.markers.refine.refine_corners` (``"lines"``) finds the outer edges: grey
profiles across each cell boundary where the colour changes, the half-contrast crossing
on each. Every crossing is a 2-D point on the image of a known 3-D line (a grid line of
the marker): an extra correspondence for the pose (:func:`element_edges`,
:func:`edge.markers.pose.refine_on_edges`), as ArUco's fractal markers and ChArUco boards
use their interior corners. (Intersecting lines fitted per grid line into "cell corners"
was measured too and was worse: a grid line crossed by only a few boundaries extrapolates
badly to its intersections; docs/trackers.md.)

Why the crossings are unbiased at range: the cells are only ~3 px wide at 3 m, so a
profile cannot reach the ink and paper plateaus; its half level is taken from the quad's
outer edges instead (:func:`quad_levels`, the same plateau logic as the ``lines``
refinement), and for a symmetric blur the blurred image of a cell boundary crosses that
level on the boundary as long as the next boundary is ≳ 2.5 blur widths away.

Frames and units: grid coordinates are ``(column, row)`` in cells, row 0 at the marker's
top in its upright reading, ``(0, 0)`` the grid's top-left corner; pixels follow OpenCV's
pixel-centre convention.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import InputError
from edge.markers import refine
from edge.markers.pose import check_points, side_length_px

DARK, LIGHT, UNKNOWN = 0, 1, -1
# Half length of a profile across an interior cell boundary, in cells: below half a cell
# so that it never reaches the next boundary (the nested markers' 5 mm gap is 0.4 cell).
PROFILE_HALF_CELLS = 0.35
# Profiles per cell boundary (at these fractions of the boundary).
PROFILE_FRACTIONS = (0.25, 0.5, 0.75)
# A grid line is used only with this many crossings, over at least this many cells.
MIN_LINE_POINTS = 4
MIN_LINE_SPAN_CELLS = 1.5
# Profiles keep this far from the ends of a straight edge run (px, and cells).
RUN_END_PX = 2.0
RUN_END_CELLS = 0.2
# Trackers measure the edge crossings only in frames whose quads are at most this wide
# (px): nearer, the corners alone are already at ~0.01 % of the distance and the crossings
# of a big quad cost the most (docs/trackers.md).
EDGES_MAX_SIDE_PX = 120.0
# ... or where a quad's refined corners miss the image of a square by more than this (px
# RMS, :func:`edge.markers.pose.square_fit_rms`): a sheet that is not flat or a camera
# model that does not fit; there 4 corners mislead and the many crossings do better (the
# real Hiro photo: 1.19 px from its corners, 0.82 px from its edges). Flat markers' lines
# corners fit a square to ≤ 0.1 px on the bench's views.
EDGES_OFF_SQUARE_PX = 0.5
# Profiles are not used below this many pixels per cell (the pattern is not resolved).
MIN_CELL_PX = 2.5


@dataclass(frozen=True)
class CellGrid:
    """A marker's printed pattern as cells: ``cells`` (n×n int8: :data:`DARK`,
    :data:`LIGHT` or :data:`UNKNOWN` — a nested child's area, an unknown pattern), row 0
    at the top; ``quad`` = ``(a, b)``: the detected quad's corners are the grid points
    ``(a, a)``, ``(b, a)``, ``(b, b)``, ``(a, b)`` (TL, TR, BR, BL). Cells beyond the grid
    are ``outside`` (:data:`LIGHT`: the quiet zone, or :data:`UNKNOWN`)."""

    cells: np.ndarray
    quad: tuple[int, int]
    outside: int = LIGHT

    def __post_init__(self) -> None:
        c = np.asarray(self.cells)
        a, b = self.quad
        if c.ndim != 2 or c.shape[0] != c.shape[1] or not 0 <= a < b <= c.shape[0]:
            raise InputError(f"CellGrid: bad grid {c.shape} or quad {self.quad}")

    @property
    def n(self) -> int:
        return int(np.asarray(self.cells).shape[0])

    def grid_to_element(self, points: np.ndarray, size_m: float) -> np.ndarray:
        """Grid points ``(column, row)`` (N×2, cells) → element frame (N×3, metres: x right,
        y up, z out of the face, origin at the quad's centre) for a quad of side
        ``size_m``."""
        a, b = self.quad
        s = size_m / (b - a)
        c = 0.5 * (a + b)
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([(p[:, 0] - c) * s, (c - p[:, 1]) * s, np.zeros(len(p))])

    def boundaries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every cell boundary where dark meets light: ``(segments, dark_side, runs)``
        (computed once per grid: :attr:`_boundaries`).

        ``segments`` is M×3 int ``(axis, k, j)``: axis 0 = on the vertical grid line
        ``column = k`` between rows ``j`` and ``j + 1``; axis 1 = on the horizontal line
        ``row = k`` between columns ``j`` and ``j + 1``. ``dark_side`` is −1 where the dark
        cell is on the lower-index side (left / above), +1 otherwise. ``runs`` (M×2,
        cells along the line) is the stretch of consecutive boundaries the segment belongs
        to: the edge is straight there (a polarity change along it is a checkerboard
        crossing, whose blurred half level stays on the line), and ends at the run's ends
        (an edge corner, which blur rounds off). The quad's own edges are left out (they
        are refined on their own)."""
        return self._boundaries

    @functools.cached_property
    def _boundaries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.asarray(self.cells, dtype=np.int8)
        n = c.shape[0]
        pad = np.full((n + 2, n + 2), self.outside, np.int8)
        pad[1:-1, 1:-1] = c
        segs, side, runs = [], [], []
        a, b = self.quad
        for axis in (0, 1):
            g = pad if axis == 0 else pad.T  # g[row, col]; axis 1: transposed (rows ↔ cols)
            before, after = g[1:-1, :-1], g[1:-1, 1:]  # cells left / right of line k = col
            diff = (before != after) & (before != UNKNOWN) & (after != UNKNOWN)
            for kk in range(n + 1):
                if kk in (a, b):
                    continue
                col = diff[:, kk]
                jj = 0
                while jj < n:
                    if not col[jj]:
                        jj += 1
                        continue
                    start = jj
                    while jj < n and col[jj]:
                        jj += 1
                    for j in range(start, jj):
                        segs.append((axis, kk, j))
                        side.append(-1 if before[j, kk] == DARK else 1)
                        runs.append((start, jj))
        return (
            np.array(segs, dtype=np.int64).reshape(-1, 3),
            np.array(side, dtype=np.int64),
            np.array(runs, dtype=np.float64).reshape(-1, 2),
        )


def _roi(gray: np.ndarray, corners: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    """A float32 copy of the quad's neighbourhood (``pad`` px around it) and its origin
    (px): profiles are sampled there, not on a float copy of the whole frame."""
    x0 = int(max(0, np.floor(corners[:, 0].min() - pad)))
    y0 = int(max(0, np.floor(corners[:, 1].min() - pad)))
    x1 = int(min(gray.shape[1], np.ceil(corners[:, 0].max() + pad) + 1))
    y1 = int(min(gray.shape[0], np.ceil(corners[:, 1].max() + pad) + 1))
    return gray[y0:y1, x0:x1].astype(np.float32), np.array([x0, y0], dtype=np.float64)


def quad_levels(
    gray: np.ndarray, corners_px: np.ndarray, light_inside: bool = False
) -> tuple[float, float] | None:
    """``(dark, light)`` grey levels of ink and paper at a dark square's outer edges (a
    light one's with ``light_inside``): the medians over profiles across its 4 edges of
    the plateau levels the ``lines`` refinement uses (:func:`edge.markers.refine.edge_levels`).
    ``None`` if the quad is too small."""
    c = check_points(corners_px, 4, "quad_levels corners")
    side = side_length_px(c)
    if side < 8.0:
        return None
    r_in = min(max(side / 9.0, 1.5), 6.0)
    r_out = min(max(side / 10.0, 1.5), 6.0)
    steps = np.arange(-r_in, r_out + 0.5 * refine.PROFILE_STEP_PX, refine.PROFILE_STEP_PX)
    s_par = np.linspace(0.15, 0.85, int(min(max(side / 2.0, 6.0), 40.0)))
    img, origin = _roi(gray, c, max(r_in, r_out) + 3.0)
    if light_inside:
        img = 255.0 - img
    prof, _base, _nrm = refine.edge_profiles(img, c - origin, steps, s_par)
    _k, dark, light, _b = refine.edge_levels(prof, steps, groups=4)
    if light_inside:
        return 255.0 - float(np.median(light)), 255.0 - float(np.median(dark))
    return float(np.median(dark)), float(np.median(light))


def boundary_crossings(
    gray: np.ndarray,
    corners_px: np.ndarray,
    grid: CellGrid,
    levels: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Half-level crossings on the interior cell boundaries of ``grid`` (see the module
    docstring) for a quad with refined ``corners_px`` (4×2, TL, TR, BR, BL):
    ``(points_px N×2, normals N×2, axis N, k N)`` — each point lies on the vertical grid
    line ``column = k`` (axis 0) or the horizontal one ``row = k`` (axis 1); its normal is
    the unit image direction across the boundary from the dark cell to the light one.
    ``None`` if the pattern is not resolved (cells under :data:`MIN_CELL_PX` pixels) or has
    no boundary."""
    c = check_points(corners_px, 4, "boundary_crossings corners")
    if gray.ndim != 2:
        raise InputError(f"boundary_crossings: needs a grey image, got shape {gray.shape}")
    a, b = grid.quad
    cell_px = side_length_px(c) / (b - a)
    if cell_px < MIN_CELL_PX:
        return None
    if levels is None:
        levels = quad_levels(gray, c)
        if levels is None:
            return None
    half = 0.5 * (levels[0] + levels[1])
    if levels[1] - levels[0] < 10.0:
        return None
    src = np.array([[a, a], [b, a], [b, b], [a, b]], dtype=np.float64)
    H = cv2.getPerspectiveTransform(src.astype(np.float32), c.astype(np.float32)).astype(np.float64)
    segs, dark_side, runs = grid.boundaries()
    if len(segs) == 0:
        return None
    f = np.asarray(PROFILE_FRACTIONS)
    m = len(f)
    # grid coordinates of every profile centre, and of a point a little along the line and
    # a little across it (towards higher index), to get the image direction there
    axis, k, j = segs[:, 0], segs[:, 1].astype(np.float64), segs[:, 2].astype(np.float64)
    along = (j[:, None] + f[None, :]).ravel()
    kk = np.repeat(k, m)
    ax = np.repeat(axis, m)
    ds = np.repeat(dark_side, m)
    run = np.repeat(runs, m, axis=0)
    u = np.where(ax == 0, kk, along)  # column
    v = np.where(ax == 0, along, kk)  # row
    eps = 0.05
    du = np.where(ax == 0, eps, 0.0)
    dv = np.where(ax == 0, 0.0, eps)

    def proj(uu: np.ndarray, vv: np.ndarray) -> np.ndarray:
        w = H[2, 0] * uu + H[2, 1] * vv + H[2, 2]
        return np.column_stack(
            [
                (H[0, 0] * uu + H[0, 1] * vv + H[0, 2]) / w,
                (H[1, 0] * uu + H[1, 1] * vv + H[1, 2]) / w,
            ]
        )

    p0 = proj(u, v)
    across = proj(u + du, v + dv) - proj(u - du, v - dv)  # towards higher index, image px
    scale = np.hypot(across[:, 0], across[:, 1]) / (2 * eps)  # px per cell across the line
    nrm = across / np.hypot(across[:, 0], across[:, 1])[:, None]
    nrm *= -ds[:, None]  # from the dark cell towards the light one
    half_len = np.clip(PROFILE_HALF_CELLS * scale, 1.0, 6.0)
    step = refine.PROFILE_STEP_PX
    n_steps = int(np.ceil(float(half_len.max()) / step))
    offs = np.arange(-n_steps, n_steps + 1) * step  # px; masked beyond each half_len
    # the whole grid's neighbourhood (a reversed-border AprilTag's grid reaches 2 cells
    # beyond its quad)
    n = grid.n
    extent = proj(np.array([0.0, n, n, 0.0]), np.array([0.0, 0.0, n, n]))
    img, origin = _roi(gray, extent, 8.0)
    grid_xy = (p0 - origin)[:, None, :] + offs[None, :, None] * nrm[:, None, :]
    prof = cv2.remap(
        img,
        grid_xy.astype(np.float32),
        None,
        cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    inside = np.abs(offs)[None, :] <= half_len[:, None]
    # crossings of the half level, dark → light, the one nearest the expected edge
    above = prof >= half
    up = (above[:, 1:] & ~above[:, :-1]) & inside[:, 1:] & inside[:, :-1]
    mid = 0.5 * (offs[1:] + offs[:-1])
    dist = np.where(up, np.abs(mid)[None, :], np.inf)
    kbest = np.argmin(dist, axis=1)
    rows = np.arange(len(prof))
    # keep clear of the run's ends, where the edge turns a corner: blur rounds it off
    to_end = np.minimum(along - run[:, 0], run[:, 1] - along) * scale  # px
    clear = to_end >= np.maximum(RUN_END_PX, RUN_END_CELLS * scale)
    ok = np.isfinite(dist[rows, kbest]) & (scale >= MIN_CELL_PX) & clear
    q0, q1 = prof[rows, kbest], prof[rows, kbest + 1]
    frac = np.clip((half - q0) / np.where(q1 != q0, q1 - q0, 1.0), 0.0, 1.0)
    pos = offs[kbest] + frac * step
    pts = p0 + pos[:, None] * nrm
    if not ok.any():
        return None
    return pts[ok], nrm[ok], ax[ok], kk[ok].astype(np.int64)


def render_cells(grid: np.ndarray, side_px: int) -> np.ndarray:
    """Exact area-sampled rendering of a cell grid (n×n, values 0 … 1: 0 black, 1 white)
    as ``side_px``² uint8 grey, edge to edge: each output pixel is the mean of the grid
    over its footprint, so a side that is not a multiple of the cell count still has its
    cell edges at the exact physical positions (a marker's printed artwork)."""
    n = np.asarray(grid).shape[0]
    if side_px < 1:
        raise InputError(f"artwork of {side_px} px requested: px_per_m too small")
    edges_px = np.arange(side_px + 1) * (n / side_px)  # pixel edges in cell units
    W = np.zeros((side_px, n))
    for j in range(n):
        lo = np.clip(edges_px[:-1], j, j + 1)
        hi = np.clip(edges_px[1:], j, j + 1)
        W[:, j] = (hi - lo) * (side_px / n)
    img = W @ np.asarray(grid, dtype=np.float64) @ W.T
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class EdgeSet:
    """Edge crossings of one detected element, for :func:`edge.markers.pose.refine_on_edges`:
    ``points_px`` (N×2, image pixels as observed), ``normals`` (N×2 unit image vectors
    from the dark side to the light one), ``lines`` (U×2×3: two points of each distinct
    straight model edge, in *quad units* — the detected quad is the square of side 1
    centred at the origin, x right, y up, z = 0 — so the rig tracker scales them by the
    element's side) and ``line_of`` (N ints: the line each crossing lies on)."""

    points_px: np.ndarray
    normals: np.ndarray
    lines: np.ndarray
    line_of: np.ndarray

    def __len__(self) -> int:
        return len(self.points_px)


# The quad's corners in quad units (TL, TR, BR, BL), as edge.rig.square_corners(1).
_UNIT_SQUARE = np.array([[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, -0.5, 0.0]])


def element_edges(
    gray: np.ndarray,
    corners_px: np.ndarray,
    outer: refine.QuadEdges | None,
    grid: CellGrid | None = None,
    levels: tuple[float, float] | None = None,
) -> EdgeSet | None:
    """The :class:`EdgeSet` of a detected element: the outer edges' crossings of its
    ``lines`` refinement (``outer``: :func:`edge.markers.refine.refine_lines`) and, with a
    ``grid``, the crossings on its interior cell boundaries (:func:`boundary_crossings`).
    ``corners_px`` are the refined corners (TL, TR, BR, BL). ``None`` without crossings."""
    c = check_points(corners_px, 4, "element_edges corners")
    light_inside = outer is not None and outer.light_inside
    pts, nrms, line_of = [], [], []
    lines = [np.stack([_UNIT_SQUARE, np.roll(_UNIT_SQUARE, -1, axis=0)], axis=1)]  # 4 edges
    if outer is not None and len(outer.points):
        e = np.asarray(outer.edge, dtype=np.int64)
        pts.append(np.asarray(outer.points, dtype=np.float64).reshape(-1, 2))
        out_n = refine.outward_normals(c)[e]
        nrms.append(-out_n if light_inside else out_n)
        line_of.append(e)
    if grid is not None:
        if levels is None and outer is not None:
            levels = outer.levels  # the refinement's own ink and paper levels
        if levels is None:
            levels = quad_levels(gray, c, light_inside)
        found = boundary_crossings(gray, c, grid, levels) if levels is not None else None
        if found is not None:
            p, nrm, ax, kk = found
            n = grid.n
            keys, idx = np.unique(ax * (n + 1) + kk, return_inverse=True)
            k = (keys % (n + 1)).astype(np.float64)
            zero, full = np.zeros(len(k)), np.full(len(k), float(n))
            vertical = (keys // (n + 1) == 0)[:, None]
            g0 = np.where(vertical, np.column_stack([k, zero]), np.column_stack([zero, k]))
            g1 = np.where(vertical, np.column_stack([k, full]), np.column_stack([full, k]))
            lines.append(
                np.stack([grid.grid_to_element(g0, 1.0), grid.grid_to_element(g1, 1.0)], axis=1)
            )
            pts.append(p)
            nrms.append(nrm)
            line_of.append(4 + idx.reshape(-1))
    if not pts:
        return None
    return EdgeSet(np.vstack(pts), np.vstack(nrms), np.concatenate(lines), np.concatenate(line_of))
