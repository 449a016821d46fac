"""AprilTag 3 families: their bit layouts, exact artwork, and nested (recursive) rigs.

The layouts are read through ``ctypes`` from the AprilTag 3 shared library that
``pupil_apriltags`` ships (``tag36h11_create()`` … return ``apriltag_family_t*``; struct
layout from AprilTag 3 ``apriltag.h``, the same one ``pupil_apriltags.bindings`` uses), so
the codes are exactly those the detector decodes.

Cells, sizes and the detected quad
----------------------------------
A family is drawn on a ``total_width`` × ``total_width`` grid of cells (row 0 at the top,
the tag read upright). The detector finds the *border* square of ``width_at_border``
cells, centred in the grid, and reports its four corners:

* **classic families** (``tag16h5``, ``tag25h9``, ``tag36h11``; ``reversed_border`` false):
  a white ring of 1 cell (the quiet zone) around a black square of ``width_at_border``
  cells that holds the data bits. The printed element is the black square, so the
  element's ``size_m`` is the black square's side and the detected quad *is* that square
  (tag36h11: 8 of the 10 cells).
* **reversed-border families** (``tagStandard41h12``, ``tagStandard52h13``,
  ``tagCustom48h12``, ``tagCircle*``): data bits lie both inside and *outside* the border.
  The border is a white ring whose outer edge is the detected quad, framed by a black
  ring; outside that ring sits a ring of data bits. Nothing of the tag may be cut off, so
  the printed element is the whole ``total_width`` grid and ``size_m`` is its side. The
  detected quad is the outer edge of the white ring, ``width_at_border / total_width`` of
  ``size_m`` (tagCustom48h12: 6 of 10 cells, so a 100 mm tag has a 60 mm quad;
  tagStandard41h12: 5 of 9).

:attr:`TagLayout.quad_fraction` is that ratio; the tracker solves poses with the quad's
side ``size_m · quad_fraction``.

Nesting
-------
``tagCustom48h12`` leaves a 2 × 2-cell hole in its centre (cells 4–5 of 10): no bits, no
border. A child tag printed there is detected on its own (AprilTag 3 does not suppress
quads inside quads). The artwork paints the hole white, so a classic-border child (which
needs a white quiet zone) works too; a reversed-border child fills the hole edge to edge.
:func:`nested_rig` builds such a rig recursively.
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge import ConfigError
from edge.markers import CellGrid, Rig, RigElement, render_cells

FAMILY_KEY = "apriltag"
FAMILIES: tuple[str, ...] = (
    "tag16h5",
    "tag25h9",
    "tag36h11",
    "tagCircle21h7",
    "tagCircle49h12",
    "tagCustom48h12",
    "tagStandard41h12",
    "tagStandard52h13",
)


class _ApriltagFamily(ctypes.Structure):
    """``apriltag_family_t`` of AprilTag 3 (``apriltag.h``)."""

    _fields_ = [
        ("ncodes", ctypes.c_uint32),
        ("codes", ctypes.POINTER(ctypes.c_uint64)),
        ("width_at_border", ctypes.c_int),
        ("total_width", ctypes.c_int),
        ("reversed_border", ctypes.c_bool),
        ("nbits", ctypes.c_uint32),
        ("bit_x", ctypes.POINTER(ctypes.c_uint32)),
        ("bit_y", ctypes.POINTER(ctypes.c_uint32)),
        ("h", ctypes.c_int32),
        ("name", ctypes.c_char_p),
    ]


@functools.cache
def library() -> ctypes.CDLL:
    """The AprilTag 3 shared library bundled with ``pupil_apriltags`` (loaded once)."""
    import pupil_apriltags

    base = Path(pupil_apriltags.__file__).parent
    for sub in ("lib", "lib64"):
        for pattern in ("libapriltag*.so*", "libapriltag*.dylib", "*apriltag*.dll"):
            for hit in sorted((base / sub).glob(pattern)):
                return ctypes.CDLL(str(hit))
    raise ConfigError(f"pupil_apriltags installation has no AprilTag library under {base}")


def check_family(name: str) -> str:
    """``name`` if it is a supported AprilTag 3 family, else one :class:`ConfigError`."""
    if name not in FAMILIES:
        raise ConfigError(
            f"unknown AprilTag family {name!r}; valid families: {', '.join(FAMILIES)}"
        )
    return name


@dataclass(frozen=True, eq=False)
class TagLayout:
    """One AprilTag family's codes and bit layout (copied out of the C struct).

    ``bit_x``/``bit_y`` are cell offsets (may be negative for reversed-border families)
    from the border square's top-left cell; bit ``i`` of a code is its
    ``(nbits - 1 - i)``-th bit counted from the least significant end (AprilTag order).
    """

    name: str
    codes: np.ndarray  # uint64, one per id
    bit_x: np.ndarray  # int
    bit_y: np.ndarray  # int
    width_at_border: int
    total_width: int
    reversed_border: bool
    hamming: int

    @property
    def ncodes(self) -> int:
        return int(self.codes.shape[0])

    @property
    def nbits(self) -> int:
        return int(self.bit_x.shape[0])

    @property
    def border_start(self) -> int:
        """Grid cell where the border square starts (row and column)."""
        return (self.total_width - self.width_at_border) // 2

    @property
    def printed_width(self) -> int:
        """Cells across the printed element (what ``size_m`` spans)."""
        return self.total_width if self.reversed_border else self.width_at_border

    @property
    def printed_start(self) -> int:
        """Grid cell where the printed element starts."""
        return (self.total_width - self.printed_width) // 2

    @property
    def quad_fraction(self) -> float:
        """Side of the detected quad / ``size_m`` (1.0 for classic, < 1 for reversed)."""
        return self.width_at_border / self.printed_width

    def check_id(self, tag_id: int | str) -> int:
        if not isinstance(tag_id, int | np.integer) or not 0 <= int(tag_id) < self.ncodes:
            raise ConfigError(
                f"AprilTag {self.name}: id {tag_id!r} out of range 0..{self.ncodes - 1}"
            )
        return int(tag_id)

    def grid(self, tag_id: int) -> np.ndarray:
        """The full ``total_width``² cell image of ``tag_id`` (uint8, 0 black, 255 white).

        The algorithm of AprilTag 3's ``apriltag_to_image``: start black; draw the white
        ring (for classic families the outer quiet-zone ring around the black square, for
        reversed families the ring of ``width_at_border`` cells); set every 1-bit white.
        (The copy of ``apriltag_to_image`` in the bundled library misplaces the white
        ring of classic families by one cell, so it is not called.)
        """
        code = int(self.codes[self.check_id(tag_id)])
        n = self.total_width
        img = np.zeros((n, n), np.uint8)
        ring = self.width_at_border + (0 if self.reversed_border else 2)
        a = (n - ring) // 2
        b = a + ring - 1
        img[a, a : b + 1] = 255
        img[b, a : b + 1] = 255
        img[a : b + 1, a] = 255
        img[a : b + 1, b] = 255
        bs = self.border_start
        nb = self.nbits
        for i in range(nb):
            if (code >> (nb - 1 - i)) & 1:
                img[self.bit_y[i] + bs, self.bit_x[i] + bs] = 255
        return img

    def structure_mask(self) -> np.ndarray:
        """``total_width``² bool: cells that carry a bit or belong to the border rings
        (classic: the white quiet ring and the black ring; reversed: the black ring and
        the white ring of the border square)."""
        n = self.total_width
        r, c = np.mgrid[0:n, 0:n]
        ring = np.minimum(np.minimum(r, c), np.minimum(n - 1 - r, n - 1 - c))
        bs = self.border_start
        used = np.isin(ring, (bs - 1, bs)) if self.reversed_border else np.isin(ring, (0, 1))
        used[self.bit_y + bs, self.bit_x + bs] = True
        return used

    def hole(self) -> tuple[int, int] | None:
        """The largest centred square of free cells: ``(first cell, width)`` in the
        printed element's cells, or None when the family has no hole."""
        used = self.structure_mask()
        n = self.total_width
        best = None
        for w in range(n % 2 or 2, n, 2):
            a = (n - w) // 2
            if used[a : a + w, a : a + w].any():
                break
            best = (a - self.printed_start, w)
        return best

    def upright(self, tag_id: int) -> np.ndarray:
        """:meth:`grid` turned to this project's upright reading (OpenCV's): by 180°.

        OpenCV draws its ``DICT_APRILTAG_*`` dictionaries (``cv2.aruco``) as the AprilTag
        library's image turned by 180°. This project reads every AprilTag family the
        OpenCV way, so a printed tag36h11 gives the same MCS to the ``aruco`` tracker
        (``DICT_APRILTAG_36h11``) and to this one: MCS +y points to the top row of
        :meth:`upright`, +x to its right.
        """
        return np.ascontiguousarray(self.grid(tag_id)[::-1, ::-1])

    def cells_printed(self, tag_id: int, fill_hole: bool = True) -> np.ndarray:
        """The printed element in cells (``printed_width``², uint8, upright reading), the
        nesting hole painted white."""
        g = self.upright(tag_id)
        if fill_hole:
            h = self.hole()
            if h is not None:
                a = h[0] + self.printed_start
                g[a : a + h[1], a : a + h[1]] = 255
        p = self.printed_start
        return g[p : p + self.printed_width, p : p + self.printed_width].copy()

    def render(self, tag_id: int, side_px: int, fill_hole: bool = True) -> np.ndarray:
        """The printed element as a ``side_px``² uint8 image, edge to edge, area-sampled
        (:func:`edge.markers.cells.render_cells`): every cell edge at its exact place at
        any size (nearest-cell sampling put them up to half a pixel off, which at 300 dpi
        made the printed tagCustom48h12 quad 0.03 % too large)."""
        if side_px < 1:
            raise ConfigError(f"AprilTag artwork: side must be at least 1 px, got {side_px}")
        return render_cells(self.cells_printed(tag_id, fill_hole) / 255.0, side_px)


@functools.cache
def layout(name: str) -> TagLayout:
    """The layout of family ``name`` (read from the C library once, cached)."""
    check_family(name)
    lib = library()
    create = getattr(lib, f"{name}_create")
    create.restype = ctypes.POINTER(_ApriltagFamily)
    ptr = create()
    fam = ptr.contents
    nb = int(fam.nbits)
    codes = np.ctypeslib.as_array(fam.codes, shape=(int(fam.ncodes),)).astype(np.uint64)
    bx = np.ctypeslib.as_array(fam.bit_x, shape=(nb,)).astype(np.uint32).view(np.int32)
    by = np.ctypeslib.as_array(fam.bit_y, shape=(nb,)).astype(np.uint32).view(np.int32)
    out = TagLayout(
        name=name,
        codes=codes.copy(),
        bit_x=bx.astype(int),
        bit_y=by.astype(int),
        width_at_border=int(fam.width_at_border),
        total_width=int(fam.total_width),
        reversed_border=bool(fam.reversed_border),
        hamming=int(fam.h),
    )
    destroy = getattr(lib, f"{name}_destroy")
    destroy.restype = None
    destroy(ptr)
    return out


def split_family(family: str) -> str:
    """The AprilTag family of a rig element's ``family`` (``"apriltag:tag36h11"``)."""
    key, _, variant = family.partition(":")
    if key != FAMILY_KEY:
        raise ConfigError(f"{family!r} is not an AprilTag family (expected 'apriltag:NAME')")
    return check_family(variant or "tag36h11")


class AprilTagFamily:
    """AprilTag 3 tags (``apriltag:tag36h11`` …), exact artwork from the library's codes.

    ``size_m`` of an element is the printed square's side: the black square for classic
    families, the whole tag (outer data ring included) for reversed-border ones.
    """

    name = FAMILY_KEY

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        """The element's printed square, uint8 grey, ``round(size_m · px_per_m)`` px on a
        side, edge to edge; a nesting hole is white (children are drawn separately)."""
        lay = layout(split_family(element.family))
        side = round(element.size_m * px_per_m)
        if side < 1:
            raise ConfigError(
                f"element {element.name!r}: {element.size_m} m at {px_per_m} px/m is "
                "smaller than one pixel"
            )
        return lay.render(int(element.marker_id), side)


def cell_grid(family: str, tag_id: int, *, nested_child: bool, has_child: bool) -> CellGrid:
    """The printed tag as an ``edge.markers.cells`` pattern (0 dark, 1 light, −1 unknown),
    with the detected quad's cell range: classic families (0, width at border) — the black
    square —, reversed-border ones the border square inside the printed data rings
    (tagCustom48h12: cells 2–8 of 10). ``has_child``: the central hole holds a nested tag
    (unknown here: it is its own element). ``nested_child``: the tag is printed in another
    tag's hole; a reversed-border child fills the hole edge to edge, so what lies beyond
    its grid is the parent's (unknown), else the white quiet zone."""
    lay = layout(check_family(family))
    g = (lay.cells_printed(lay.check_id(tag_id)) > 127).astype(np.int8)
    h = lay.hole()
    if has_child and h is not None:
        g[h[0] : h[0] + h[1], h[0] : h[0] + h[1]] = -1
    a = lay.border_start - lay.printed_start
    outside = -1 if nested_child and lay.reversed_border else 1
    return CellGrid(g, (a, a + lay.width_at_border), outside)


def quad_size_m(element: RigElement) -> float:
    """Side of the square the detector reports for ``element`` (metres)."""
    return element.size_m * layout(split_family(element.family)).quad_fraction


def hole_size_m(family: str, size_m: float) -> float:
    """Side of the central hole of an AprilTag of printed side ``size_m`` (metres)."""
    lay = layout(split_family(family))
    h = lay.hole()
    if h is None:
        raise ConfigError(f"AprilTag family {lay.name} has no central hole to nest a tag in")
    return size_m * h[1] / lay.printed_width


def nested_rig(
    ids: tuple[int, ...] = (0, 1),
    *,
    size_m: float = 0.100,
    families: tuple[str, ...] = ("tagCustom48h12", "tagCustom48h12"),
    names: tuple[str, ...] | None = None,
    name: str = "nestmarker-apriltag",
) -> Rig:
    """A recursively nested AprilTag rig: element ``k + 1`` is printed in the central hole
    of element ``k`` (concentric, coplanar, MCS at the common centre, z out of the face).

    ``size_m`` is the outermost tag's printed side. Every element but the last must be of
    a family with a hole (``tagCustom48h12``). A reversed-border child fills the hole edge
    to edge; a classic child leaves one cell of white quiet zone: its black square is
    ``hole · width_at_border / total_width``. Default: tagCustom48h12 id 0, 100 mm
    (detected quad 60 mm), with tagCustom48h12 id 1 of 20 mm (quad 12 mm) in its hole.
    Element names default to ``big``, ``small`` for two levels, ``level0`` … otherwise.
    """
    if len(families) != len(ids):
        raise ConfigError(f"nested_rig: {len(ids)} ids but {len(families)} families")
    if len(ids) < 1:
        raise ConfigError("nested_rig: needs at least one level")
    if names is None:
        names = ("big", "small") if len(ids) == 2 else tuple(f"level{k}" for k in range(len(ids)))
    if len(names) != len(ids):
        raise ConfigError(f"nested_rig: {len(ids)} ids but {len(names)} names")
    elements = []
    size = float(size_m)
    parent = None
    for k, (fam, tag_id, el_name) in enumerate(zip(families, ids, names)):
        lay = layout(check_family(fam))
        lay.check_id(tag_id)
        if k > 0:
            hole = hole_size_m(f"{FAMILY_KEY}:{families[k - 1]}", size)
            size = hole if lay.reversed_border else hole * lay.width_at_border / lay.total_width
        elements.append(
            RigElement(el_name, f"{FAMILY_KEY}:{fam}", int(tag_id), size, parent=parent)
        )
        parent = el_name
    return Rig(name=name, elements=tuple(elements))


def render_rig(rig: Rig, px_per_m: float, margin_m: float = 0.01) -> np.ndarray:
    """A concentric, coplanar AprilTag rig (like :func:`nested_rig`'s) drawn as one image:
    every element's artwork pasted at its MCS position, children over parents, on white
    with ``margin_m`` of quiet zone. uint8 grey; the MCS origin is the image centre and
    one pixel is ``1 / px_per_m`` metres. Elements must be in the MCS plane, unrotated.
    """
    fam = AprilTagFamily()
    extent = max(float(np.max(np.abs(e.corners_mcs()[:, :2]))) for e in rig.elements) + margin_m
    side = round(2 * extent * px_per_m)
    img = np.full((side, side), 255, np.uint8)
    c = side / 2.0
    for e in _parents_first(rig):
        if not np.allclose(e.R, np.eye(3)) or abs(float(e.t[2])) > 1e-12:
            raise ConfigError(f"render_rig: element {e.name!r} is not in the MCS plane")
        art = fam.artwork(e, px_per_m)
        n = art.shape[0]
        x0 = round(c + e.t[0] * px_per_m - n / 2.0)
        y0 = round(c - e.t[1] * px_per_m - n / 2.0)
        img[y0 : y0 + n, x0 : x0 + n] = art
    return img


def _parents_first(rig: Rig) -> list[RigElement]:
    depth: dict[str, int] = {}

    def d(e: RigElement) -> int:
        if e.name not in depth:
            depth[e.name] = 0 if e.parent is None else 1 + d(rig.element(e.parent))
        return depth[e.name]

    return sorted(rig.elements, key=d)


def warp_artwork(
    art: np.ndarray, H: np.ndarray, size: tuple[int, int], supersample: int = 4
) -> np.ndarray:
    """Artwork seen through homography ``H`` (artwork pixel → image pixel, OpenCV pixel
    centres) into an image of ``size = (width, height)``, area-averaged over
    ``supersample``² sub-pixels so edges are anti-aliased like a real camera's.
    Background white."""
    s = float(supersample)
    S = np.array([[s, 0, (s - 1) / 2.0], [0, s, (s - 1) / 2.0], [0, 0, 1.0]])
    big = cv2.warpPerspective(
        art,
        S @ H,
        (size[0] * supersample, size[1] * supersample),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=255,
    )
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)
