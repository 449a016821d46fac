"""Marker families of the ``aruco`` plugin: plain ``cv2.aruco`` markers and the nested
ArUco outer marker. Both draw exact printable artwork (uint8 grey, 0 = black, 255 = white,
edge to edge, no quiet zone).

**Nested ArUco** (family ``nested-aruco:<inner dictionary>``): the outer (big) marker is an
8×8 grid of cells (12.5 mm cells on the default 100 mm marker)::

    row 0 and 7, column 0 and 7   black border (28 cells)
    ring of 20 cells (rows/cols 1..6 outside the centre)   the outer id's 20 code bits
    centre 4×4 cells (50 mm)      white; the inner marker (40 mm, own ArUco id) is printed
                                  centred in it, leaving the 5 mm white gap on each side

The 20 ring bits carry the outer level's own identity (:data:`RING_CODES`, 64 codes, 8–12
white cells each, minimum Hamming distance 6 between any two codes in any of the 4
rotations and between a code and its own rotations, so 2 bit errors are corrected and the
orientation is unique). Bit 1 = white. Ring order: clockwise from the cell at row 1,
column 1 (see :data:`RING_CELLS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge import ConfigError
from edge.markers import RigElement, render_cells

OUTER_CELLS = 8
# (row, col) of the 20 ring cells, clockwise from the top-left ring cell
RING_CELLS: tuple[tuple[int, int], ...] = (
    *((1, c) for c in range(1, 7)),
    *((r, 6) for r in range(2, 7)),
    *((6, c) for c in range(5, 0, -1)),
    *((r, 1) for r in range(5, 1, -1)),
)
BORDER_CELLS: tuple[tuple[int, int], ...] = tuple(
    (r, c) for r in range(8) for c in range(8) if r in (0, 7) or c in (0, 7)
)
# Generated once by greedy search (seed 20261213) over balanced 20-bit words with a
# rotation-aware minimum Hamming distance of 6; bit 19 (MSB) is RING_CELLS[0].
RING_CODES: tuple[int, ...] = (
    476829,
    503918,
    790284,
    270582,
    971970,
    177223,
    126083,
    352679,
    1027122,
    463445,
    542690,
    975443,
    379820,
    515712,
    1004352,
    177083,
    486499,
    608533,
    663354,
    11207,
    894596,
    181644,
    935252,
    640225,
    34045,
    39215,
    110713,
    814001,
    314905,
    901300,
    736342,
    349486,
    565419,
    202570,
    228379,
    171799,
    746187,
    416267,
    463254,
    609803,
    240853,
    1041281,
    438212,
    324554,
    358963,
    408426,
    405138,
    516618,
    491833,
    127191,
    478042,
    333767,
    347334,
    945986,
    698673,
    227920,
    334701,
    767561,
    484374,
    157465,
    903112,
    308879,
    987800,
    348129,
)
RING_MIN_DISTANCE = 6
RING_MAX_CORRECTION = (RING_MIN_DISTANCE - 1) // 2


def code_bits(code: int) -> np.ndarray:
    """The 20 ring bits of a code word, ``RING_CELLS`` order (uint8 0/1)."""
    return np.array([(code >> (19 - i)) & 1 for i in range(20)], dtype=np.uint8)


def outer_grid(marker_id: int | str) -> np.ndarray:
    """8×8 cell grid (0 black, 1 white) of nested-aruco outer marker ``marker_id``."""
    if not isinstance(marker_id, int | np.integer) or not 0 <= int(marker_id) < len(RING_CODES):
        raise ConfigError(
            f"nested-aruco outer id {marker_id!r} out of range: valid ids are 0–"
            f"{len(RING_CODES) - 1}"
        )
    g = np.ones((OUTER_CELLS, OUTER_CELLS), np.uint8)
    for r, c in BORDER_CELLS:
        g[r, c] = 0
    for b, (r, c) in zip(code_bits(RING_CODES[int(marker_id)]), RING_CELLS):
        g[r, c] = b
    return g


def outer_cell_grid(marker_id: int) -> np.ndarray:
    """:func:`outer_grid` as an ``edge.markers.cells`` pattern (int8: 0 dark, 1 light, −1
    unknown): the centre 4×4 cells — the white gap and the inner marker, which is its own
    rig element — unknown (the gap is only 0.4 cell wide: its boundaries are not used)."""
    g = outer_grid(marker_id).astype(np.int8)
    g[2:6, 2:6] = -1
    return g


def ring_of(grid: np.ndarray) -> np.ndarray:
    """The ring bits read off an 8×8 grid (values in RING_CELLS order)."""
    return np.array([grid[r, c] for r, c in RING_CELLS])


# Ring bits of every code in each of the 4 rotations: _RING_TABLE[k, id] are the bits read
# off the grid after np.rot90(grid, k).
def _ring_table() -> np.ndarray:
    table = np.zeros((4, len(RING_CODES), 20), np.uint8)
    for i in range(len(RING_CODES)):
        g = outer_grid(i)
        for k in range(4):
            table[k, i] = ring_of(np.rot90(g, -k))
    return table


RING_TABLE = _ring_table()


def dictionary_names() -> list[str]:
    """Every predefined ``cv2.aruco`` dictionary name."""
    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n.upper() == n)


def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    """A predefined dictionary by name (``DICT_4X4_50`` …), or a custom one from a file:
    ``file:PATH`` (OpenCV FileStorage YAML/JSON written by ``Dictionary.writeDictionary``,
    with ``nmarkers``, ``markersize``, ``maxCorrectionBits``, ``marker_0`` …)."""
    if name.startswith("file:"):
        path = Path(name[5:])
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        if not fs.isOpened():
            raise ConfigError(f"aruco dictionary file {path}: cannot open")
        d = cv2.aruco.Dictionary()
        ok = d.readDictionary(fs.root())
        fs.release()
        if not ok or d.bytesList is None or len(d.bytesList) == 0:
            raise ConfigError(f"aruco dictionary file {path}: not an OpenCV aruco dictionary")
        return d
    if name not in dictionary_names():
        raise ConfigError(
            f"unknown ArUco dictionary {name!r}; valid: {', '.join(dictionary_names())} "
            "or file:PATH"
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def aruco_grid(dictionary: cv2.aruco.Dictionary, marker_id: int | str) -> np.ndarray:
    """(markerSize+2)² cell grid (0/1) of one ArUco marker with its 1-cell black border."""
    n = dictionary.markerSize + 2
    count = len(dictionary.bytesList)
    if not isinstance(marker_id, int | np.integer) or not 0 <= int(marker_id) < count:
        raise ConfigError(
            f"ArUco id {marker_id!r} out of range for this dictionary (0–{count - 1})"
        )
    img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), n, borderBits=1)
    return (img > 127).astype(np.uint8)


@dataclass
class ArucoFamily:
    """OpenCV ArUco markers: ``aruco:<DICT_NAME>`` (any predefined dictionary) or
    ``aruco:file:PATH``."""

    name: str = "aruco"

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        d = get_dictionary(element.family_variant or "DICT_4X4_50")
        return render_cells(aruco_grid(d, element.marker_id), round(element.size_m * px_per_m))


@dataclass
class NestedArucoFamily:
    """Nested ArUco outer marker: black border + 20-bit ring id around a white 50 % centre
    that holds an inner ``aruco`` marker (drawn separately as its own element)."""

    name: str = "nested-aruco"

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        return render_cells(outer_grid(element.marker_id), round(element.size_m * px_per_m))
