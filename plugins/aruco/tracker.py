"""The ``aruco`` tracker: ``cv2.aruco`` markers and nested ArUco outer markers.

Per frame: one ``ArucoDetector.detectMarkers`` call finds the inner-dictionary markers and
returns every undecoded dark quad as a rejected candidate; the nested-aruco outer markers
are decoded from those candidates (:mod:`plugins.aruco.nested`). Corners of both are
refined with :func:`edge.markers.refine.refine_corners` and handed to :class:`edge.markers.tracking.RigTracker`
(per-element IPPE pose, joint rig pose, temporal flip handling).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edge import ConfigError, Frame, InputError, Intrinsics, PluginContext, Tracking
from edge.markers import (
    EDGES_MAX_SIDE_PX,
    CellGrid,
    Detection,
    Rig,
    RigTracker,
    element_edges,
    nestmarker,
    refine_corners,
    refine_lines,
    side_length_px,
)
from plugins.aruco import nested
from plugins.aruco.families import aruco_grid, get_dictionary, outer_cell_grid

# Detector defaults that differ from OpenCV's: our own corner refinement runs afterwards.
_PARAM_DEFAULTS: dict[str, Any] = {"cornerRefinementMethod": cv2.aruco.CORNER_REFINE_NONE}


def detector_parameters(overrides: dict[str, Any]) -> cv2.aruco.DetectorParameters:
    """``cv2.aruco.DetectorParameters`` with attribute overrides; unknown names → one
    :class:`ConfigError` listing the valid ones."""
    params = cv2.aruco.DetectorParameters()
    valid = sorted(
        n for n in dir(params) if not n.startswith("_") and not callable(getattr(params, n))
    )
    for key, value in {**_PARAM_DEFAULTS, **overrides}.items():
        if key not in valid:
            raise ConfigError(
                f"tracker.aruco.detector: unknown ArUco detector parameter {key!r}; valid: "
                + ", ".join(valid)
            )
        try:
            setattr(params, key, type(getattr(params, key))(value))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"tracker.aruco.detector.{key}: bad value {value!r}: {exc}") from exc
    return params


# index rows of np.roll(q, k, axis=0) for k = 0..3 (row k, column i: q[(i - k) % 4])
_CYCLIC_SHIFTS = np.array([[(i - k) % 4 for i in range(4)] for k in range(4)])


def _same_quad(a: np.ndarray, b: np.ndarray) -> bool:
    """True if two 4×2 quads cover the same square (corner sets within 15 % of a side,
    in any cyclic order)."""
    side = side_length_px(a)
    # all 4 cyclic shifts of b at once: shifted[k] = np.roll(b, k, axis=0)
    shifted = np.asarray(b, dtype=np.float64)[_CYCLIC_SHIFTS]  # 4×4×2
    d = shifted - np.asarray(a, dtype=np.float64)[None]
    mean_dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]).mean(axis=1)
    return bool(np.any(mean_dist < 0.15 * side))


class ArucoTracker:
    """Tracks ArUco and nested-ArUco rig elements; see the module docstring.

    Rig: ``ctx.rig`` if the session has one, else the ``rig`` file, else the default
    Nestmarker ``nestmarker("aruco:<dictionary>", "nested-aruco:<dictionary>", marker_id)``
    (40 mm inner ArUco in a 100 mm nested-aruco outer marker). ``erosion_max_px``: the
    largest common edge shift (px) the joint solve may undo when both elements are seen
    (:class:`edge.markers.tracking.RigTracker`; 0 turns it off). ``edges`` (with ``refine =
    "lines"``): measure every decoded marker's edge crossings — its outer edges and its
    interior cell boundaries — and refine the joint pose on them
    (:func:`edge.markers.cells.element_edges`), in frames where every quad is at most
    :data:`edge.markers.cells.EDGES_MAX_SIDE_PX` wide.
    """

    def __init__(
        self,
        ctx: PluginContext | None = None,
        dictionary: str = "DICT_4X4_50",
        rig: str = "",
        marker_id: int = 0,
        marker_size_m: float = 0.05,
        refine: Literal["none", "subpix", "lines"] = "lines",
        outer_candidates: Literal["auto", "aruco", "contours", "both"] = "auto",
        nested: bool = True,
        min_outer_contrast: float = 20.0,
        detector: dict[str, Any] | None = None,
        erosion_max_px: float = 1.0,
        edges: bool = True,
    ) -> None:
        if marker_size_m <= 0:
            raise ConfigError(f"tracker.aruco.marker_size_m must be positive, got {marker_size_m}")
        if not 0.0 <= erosion_max_px <= 3.0:
            raise ConfigError(
                f"tracker.aruco.erosion_max_px must be in [0, 3] px, got {erosion_max_px}"
            )
        self.dictionary_name = dictionary
        self.dictionary = get_dictionary(dictionary)
        self.family = f"aruco:{dictionary}"
        self.nested_family = f"nested-aruco:{dictionary}"
        if ctx is not None and ctx.rig is not None:
            self.rig: Rig | None = ctx.rig
        elif rig:
            self.rig = Rig.load(Path(rig))
        else:
            self.rig = nestmarker(self.family, self.nested_family, marker_id)
        for e in self.rig.elements:
            if e.family_name not in ("aruco", "nested-aruco"):
                raise ConfigError(
                    f"rig {self.rig.name!r}: element {e.name!r} has family {e.family!r}, which "
                    "the aruco tracker cannot detect (families: aruco:<DICT>, nested-aruco:<DICT>)"
                )
            if e.family_variant and e.family_variant != dictionary:
                raise ConfigError(
                    f"rig {self.rig.name!r}: element {e.name!r} uses dictionary "
                    f"{e.family_variant!r} but tracker.aruco.dictionary is {dictionary!r}"
                )
        self.want_nested = nested and any(
            e.family_name == "nested-aruco" for e in self.rig.elements
        )
        self.refine = refine
        self.edges = bool(edges) and refine == "lines"
        self._grids: dict[tuple[str, int], CellGrid] = {}
        self.outer_candidates = outer_candidates
        self.min_outer_contrast = min_outer_contrast
        self.params = detector_parameters(detector or {})
        self.detector = cv2.aruco.ArucoDetector(self.dictionary, self.params)
        self.default_intrinsics = ctx.intrinsics if ctx is not None else None
        # nested-aruco pairs: the joint solve undoes the common inward shift that a clipped
        # (over-exposed) white surround gives every edge (edge.markers.tracking, erosion_max_px)
        self.rig_tracker = RigTracker(
            self.rig, "aruco", default_size_m=marker_size_m, erosion_max_px=erosion_max_px
        )

    def detect(self, gray: np.ndarray) -> list[Detection]:
        """Raw detections (corners refined) of one grey uint8 image."""
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise InputError(
                f"aruco tracker: needs a grey uint8 image, got {gray.dtype} {gray.shape}"
            )
        corners, ids, rejected = self.detector.detectMarkers(gray)
        found: list[tuple[str, int, np.ndarray, dict[str, Any]]] = []  # family, id, quad, extra
        quads: list[np.ndarray] = []  # unrefined quads of decoded ArUco markers
        if ids is not None:
            # the same marker may come twice (contours from two threshold windows): keep
            # the larger quad of each such pair
            order = sorted(
                range(len(corners)),
                key=lambda j: -cv2.contourArea(corners[j].reshape(4, 2).astype(np.float32)),
            )
            for j in order:
                c4 = corners[j].reshape(4, 2).astype(np.float64)
                if any(_same_quad(c4, q) for q in quads):
                    continue
                quads.append(c4)
                found.append((self.family, int(ids.ravel()[j]), c4, {"level": "aruco"}))
        if self.want_nested:
            mode = self.outer_candidates
            cands: list[np.ndarray] = []
            if mode in ("aruco", "both", "auto"):
                cands += [r.reshape(4, 2).astype(np.float64) for r in rejected]
            if mode in ("contours", "both"):
                cands += nested.find_quads(gray)
            outers = nested.detect_outer(gray, cands, self.min_outer_contrast, known=quads)
            if mode == "auto" and not outers:
                # ArUco's "too close candidates" filter drops the outer quad of steep or
                # blurred views (it keeps the contour of the border's inner edge); our own
                # contour pass on a half-size copy finds it (~2 ms on a textured 1024×768
                # scene; measured on the simulator, docs/trackers.md)
                outers = nested.detect_outer(
                    gray, nested.find_quads(gray, scale=0.5), self.min_outer_contrast, known=quads
                )
            for od in outers:
                if any(_same_quad(od.corners, q) for q in quads):
                    continue  # an inner ArUco marker read as an outer grid: not an outer

                extra = {"level": "nested-outer", "bit_errors": od.bit_errors}
                found.append((self.nested_family, od.marker_id, od.corners, extra))
        # edge crossings only where they pay: all quads small enough (far from the
        # camera the corners alone leave the pose noisy; near it they do not, and the
        # crossings of a big quad cost the most)
        edges = self.edges and all(
            side_length_px(q) <= EDGES_MAX_SIDE_PX for _f, _i, q, _e in found
        )
        return [self._refined(gray, q, f, i, e, edges) for f, i, q, e in found]

    def _grid(self, family: str, marker_id: int) -> CellGrid:
        """The cell pattern of a decoded marker (cached)."""
        key = (family, marker_id)
        if key not in self._grids:
            if family == self.nested_family:
                cells = outer_cell_grid(marker_id)
            else:
                cells = aruco_grid(self.dictionary, marker_id).astype(np.int8)
            self._grids[key] = CellGrid(cells, (0, cells.shape[0]))
        return self._grids[key]

    def _refined(
        self,
        gray: np.ndarray,
        quad: np.ndarray,
        family: str,
        marker_id: int,
        extra: dict[str, Any],
        edges: bool,
    ) -> Detection:
        """A detection with refined corners (always ``lines`` with ``edges``), the edges'
        contrast wherever the ``lines`` refinement ran and, with ``edges``, its crossings."""
        if not edges and self.refine != "lines":
            return Detection(family, marker_id, refine_corners(gray, quad, self.refine), extra)
        q, outer = refine_lines(gray, quad)
        crossings = element_edges(gray, q, outer, self._grid(family, marker_id)) if edges else None
        contrast = outer.contrast if outer is not None else None
        return Detection(family, marker_id, q, extra, edges=crossings, edge_contrast=contrast)

    def track(self, frame: Frame) -> Tracking:
        intr: Intrinsics | None = frame.intrinsics or self.default_intrinsics
        if intr is None:
            raise InputError(
                "aruco tracker: the frame has no intrinsics; calibrate the camera or pass "
                "--intrinsics FILE"
            )
        return self.rig_tracker.update(self.detect(frame.gray), intr, t_ns=frame.t_ns)

    def close(self) -> None:
        self.rig_tracker.reset()
