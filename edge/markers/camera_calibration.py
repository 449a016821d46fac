"""Camera intrinsics from views of a ChArUco board (``cv2.calibrateCameraExtended``), with
the coverage bookkeeping that tells the operator where the board has not been yet.

* :class:`CoverageGrid` splits the image into ``cols × rows`` cells and counts the board
  corners seen in each; :meth:`CoverageGrid.hint` names the empty cells ("top left,
  bottom right"). Good intrinsics need corners near the image edges and corners, where
  distortion is largest, and views at several tilts.
* :func:`calibrate` solves K and the distortion (OpenCV's 5-coefficient model by default,
  ``model = "rational"`` for 8) and returns the RMS reprojection error and the error of
  every view. Views whose RMS is above ``3 ×`` the median (a blurred or misdetected view)
  are dropped once and the solve repeated; they stay in the report, marked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from edge.errors import InputError
from edge.markers.charuco import BoardView
from edge.types import Intrinsics

CELL_NAMES_V = ("top", "middle", "bottom")
CELL_NAMES_U = ("left", "centre-left", "centre-right", "right")


class CoverageGrid:
    """Board corners seen per image cell (``cols × rows`` cells over ``size``)."""

    def __init__(self, size: tuple[int, int], cols: int = 4, rows: int = 3, need: int = 4) -> None:
        self.size = size
        self.cols, self.rows = cols, rows
        self.need = need
        self.counts = np.zeros((rows, cols), int)

    def cells_of(self, pts: np.ndarray) -> np.ndarray:
        w, h = self.size
        cu = np.clip((pts[:, 0] / w * self.cols).astype(int), 0, self.cols - 1)
        cv = np.clip((pts[:, 1] / h * self.rows).astype(int), 0, self.rows - 1)
        return cast("np.ndarray", cv * self.cols + cu)

    def new_cells(self, view: BoardView) -> int:
        """How many cells still short of ``need`` corners this view would add to."""
        cells = np.unique(self.cells_of(view.image_points))
        return int(np.sum(self.counts.ravel()[cells] < self.need))

    def add(self, view: BoardView) -> None:
        np.add.at(self.counts.ravel(), self.cells_of(view.image_points), 1)

    @property
    def covered(self) -> float:
        """Share of cells with at least ``need`` corners."""
        return float(np.mean(self.counts >= self.need))

    def missing(self) -> list[str]:
        out = []
        for r in range(self.rows):
            for c in range(self.cols):
                if self.counts[r, c] < self.need:
                    vn = CELL_NAMES_V[min(2, round(r * 2 / max(1, self.rows - 1)))]
                    un = CELL_NAMES_U[min(3, round(c * 3 / max(1, self.cols - 1)))]
                    out.append(f"{vn} {un}")
        return out

    def hint(self) -> str:
        miss = self.missing()
        if not miss:
            return "every part of the image has board corners: now vary the tilt"
        return "move the board to: " + ", ".join(miss)


@dataclass
class CalibrationResult:
    """The solved intrinsics, the RMS reprojection error (px) of the views used and a
    report per view (``name``, ``corners``, ``rms_px``, ``used``)."""

    intrinsics: Intrinsics
    rms_px: float
    views: list[dict[str, Any]] = field(default_factory=list)
    model: str = "opencv5"
    std_intrinsics: list[float] = field(default_factory=list)

    def report(self) -> dict[str, Any]:
        return {
            "units": "pixels",
            "model": self.model,
            "rms_px": self.rms_px,
            "views_used": sum(1 for v in self.views if v["used"]),
            "views": self.views,
            "intrinsics": self.intrinsics.to_dict(),
            "std_fx_fy_cx_cy_px": self.std_intrinsics[:4],
        }


def _solve(views: list[BoardView], size: tuple[int, int], flags: int) -> tuple[Any, ...]:
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    K0 = np.eye(3)
    d0 = np.zeros(14 if flags & cv2.CALIB_RATIONAL_MODEL else 5)
    return cv2.calibrateCameraExtended(obj, img, size, K0, d0, flags=flags, criteria=crit)


def calibrate(
    views: list[BoardView], size: tuple[int, int], model: str = "opencv5", min_views: int = 6
) -> CalibrationResult:
    """Intrinsics from ``views`` of images of ``size`` = (width, height); one
    :class:`InputError` when there are too few usable views."""
    if len(views) < min_views:
        raise InputError(
            f"camera calibration: {len(views)} usable board view(s); at least {min_views} are "
            "needed (more, from many positions and tilts, give better intrinsics)"
        )
    flags = cv2.CALIB_RATIONAL_MODEL if model == "rational" else 0
    used = list(range(len(views)))
    rms, K, dist, _r, _t, std_in, _std_ex, per_view = _solve(views, size, flags)
    errs = per_view.ravel()
    keep = [i for i in used if errs[i] <= 3.0 * float(np.median(errs)) + 1e-9]
    if len(keep) < len(used) and len(keep) >= min_views:
        sub = [views[i] for i in keep]
        rms, K, dist, _r, _t, std_in, _std_ex, per_sub = _solve(sub, size, flags)
        errs = errs.copy()
        for j, i in enumerate(keep):
            errs[i] = per_sub.ravel()[j]
        used = keep
    report = [
        {"name": v.name, "corners": len(v.ids), "rms_px": float(errs[i]), "used": i in used}
        for i, v in enumerate(views)
    ]
    intr = Intrinsics(K=K, dist=dist.ravel(), size=size)
    return CalibrationResult(intr, float(rms), report, model, [float(x) for x in std_in.ravel()])


def write_opencv_yaml(path: str | Path, intr: Intrinsics, rms_px: float) -> None:
    """OpenCV FileStorage YAML (``camera_matrix``, ``distortion_coefficients``,
    ``image_width``, ``image_height``, ``avg_reprojection_error``): what
    :meth:`edge.Intrinsics.load` and OpenCV's own tools read."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(intr.width))
    fs.write("image_height", int(intr.height))
    fs.write("camera_matrix", intr.K)
    fs.write("distortion_coefficients", intr.dist.reshape(1, -1))
    fs.write("avg_reprojection_error", float(rms_px))
    fs.release()
