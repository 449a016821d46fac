"""ChArUco calibration boards: their definition, artwork and detection (OpenCV's aruco).

A board is ``cols × rows`` chessboard squares of ``square_m`` with an ArUco marker of
``marker_m`` in every white square, from ``dictionary``. Its inner chessboard corners
(``(cols − 1)·(rows − 1)`` of them, ids in OpenCV's order) are the calibration points:
board frame x right, y down the printed sheet, z into it, origin at the board's outer
top-left corner, metres.

The definition is stored as JSON (``<name>.charuco.json``, written by ``watchpose marker
make --charuco``), read by ``watchpose calibrate-camera --board``::

    {"format": "watchpose-charuco/1", "squares": [7, 5], "square_mm": 30.0,
     "marker_mm": 22.0, "dictionary": "DICT_5X5_100", "legacy": false}
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from edge.errors import ConfigError
from edge.files import read_json

FORMAT = "watchpose-charuco/1"


def aruco_dictionary(name: str) -> Any:
    """``cv2.aruco`` predefined dictionary by name (``"DICT_5X5_100"``)."""
    code = getattr(cv2.aruco, str(name), None)
    if not isinstance(code, int) or not str(name).startswith("DICT_"):
        raise ConfigError(
            f"ChArUco dictionary {name!r}: not an OpenCV aruco dictionary (e.g. DICT_5X5_100)"
        )
    return cv2.aruco.getPredefinedDictionary(code)


@dataclass(frozen=True)
class CharucoSpec:
    """A board definition (see the module docstring); lengths in metres."""

    cols: int
    rows: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ConfigError(f"ChArUco board {self.cols}x{self.rows}: needs at least 3x3 squares")
        if not 0 < self.marker_m < self.square_m:
            raise ConfigError(
                f"ChArUco board: marker ({self.marker_m * 1000:g} mm) must be smaller than the "
                f"square ({self.square_m * 1000:g} mm)"
            )
        n_markers = (self.cols * self.rows) // 2
        if n_markers > len(aruco_dictionary(self.dictionary).bytesList):
            raise ConfigError(
                f"ChArUco board {self.cols}x{self.rows} needs {n_markers} markers; {self.dictionary} has fewer"
            )

    @classmethod
    def parse(
        cls, squares: str, square_mm: float, marker_mm: float, dictionary: str = "DICT_5X5_100"
    ) -> CharucoSpec:
        """From a ``"7x5"`` string and millimetres (the command line's form)."""
        m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(squares))
        if not m:
            raise ConfigError(f"--charuco {squares!r}: expected COLSxROWS squares, e.g. 7x5")
        return cls(int(m[1]), int(m[2]), square_mm / 1000.0, marker_mm / 1000.0, dictionary)

    @property
    def size_m(self) -> tuple[float, float]:
        return self.cols * self.square_m, self.rows * self.square_m

    @property
    def name(self) -> str:
        return (
            f"charuco-{self.cols}x{self.rows}-{self.square_m * 1000:g}mm-{self.dictionary.lower()}"
        )

    def board(self) -> Any:
        b = cv2.aruco.CharucoBoard(
            (self.cols, self.rows), self.square_m, self.marker_m, aruco_dictionary(self.dictionary)
        )
        b.setLegacyPattern(self.legacy)
        return b

    def image(self, px_per_m: float) -> np.ndarray:
        """The board's artwork, edge to edge, uint8 grey."""
        w, h = (round(s * px_per_m) for s in self.size_m)
        return cast("np.ndarray", self.board().generateImage((w, h), marginSize=0, borderBits=1))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "squares": [self.cols, self.rows],
            "square_mm": self.square_m * 1000.0,
            "marker_mm": self.marker_m * 1000.0,
            "dictionary": self.dictionary,
            "legacy": self.legacy,
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CharucoSpec:
        data = read_json(path, "ChArUco board")
        try:
            if data.get("format") != FORMAT:
                raise ValueError(f"format is {data.get('format')!r}, expected {FORMAT!r}")
            cols, rows = (int(v) for v in data["squares"])
            return cls(
                cols,
                rows,
                float(data["square_mm"]) / 1000.0,
                float(data["marker_mm"]) / 1000.0,
                str(data["dictionary"]),
                bool(data.get("legacy", False)),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"ChArUco board {path}: {exc}") from None


@dataclass
class BoardView:
    """The board seen in one image: ``ids`` of the inner corners found, their board
    points (``object_points``, N×3, metres) and pixels (``image_points``, N×2)."""

    ids: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray
    name: str = ""


class CharucoDetector:
    """Finds the board's inner corners in grey images (``cv2.aruco.CharucoDetector``)."""

    def __init__(self, spec: CharucoSpec, min_corners: int = 8) -> None:
        self.spec = spec
        self.board = spec.board()
        self.detector = cv2.aruco.CharucoDetector(self.board)
        self.min_corners = min_corners

    def detect(self, image: np.ndarray, name: str = "") -> BoardView | None:
        """The view, or None when fewer than ``min_corners`` corners (or only collinear
        ones) were found."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        corners, ids, _mc, _mi = self.detector.detectBoard(gray)
        if ids is None or len(ids) < self.min_corners:
            return None
        if self.board.checkCharucoCornersCollinear(ids):
            return None
        obj, img = self.board.matchImagePoints(corners, ids)
        return BoardView(ids.ravel().astype(int), obj.reshape(-1, 3), img.reshape(-1, 2), name)
