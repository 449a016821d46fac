"""Markers: the rig (defined in the core, :mod:`edge.rig`, re-exported here), the pose of a square and of a whole rig
(:mod:`~.pose`), sub-pixel corner refinement (:mod:`~.refine`), a decoded marker's
interior edges (:mod:`~.cells`), tracking a rig from a
tracker's detections (:mod:`~.tracking`), measuring a rig's layout from views
(:mod:`~.measure`) and exact synthetic marker views for tests and benchmarks
(:mod:`~.synth`). Public: trackers build on the names exported here.

May import the core (:mod:`edge.types`, :mod:`edge.errors`, :mod:`edge.geometry`,
:mod:`edge.files`) only. Frames: poses are ``T_cam←element`` / ``T_cam←MCS`` (OpenCV camera
axes, metres); corners are pixels, TL, TR, BR, BL.
"""

from edge.markers.cells import (
    EDGES_MAX_SIDE_PX,
    EDGES_OFF_SQUARE_PX,
    CellGrid,
    EdgeSet,
    element_edges,
    render_cells,
)
from edge.markers.measure import ElementEstimate, average_poses, measure_rig
from edge.markers.pose import (
    SquarePose,
    refine_on_edges,
    reliability_score,
    reprojection_rms,
    side_length_px,
    solve_rig,
    solve_square,
    square_fit_rms,
)
from edge.markers.refine import (
    DEFAULT_REFINE,
    REFINE_METHODS,
    QuadEdges,
    offset_quad,
    refine_corners,
    refine_lines,
)
from edge.markers.tracking import Detection, RigTracker
from edge.rig import RIG_FORMAT, Rig, RigElement, nestmarker, square_corners

__all__ = [
    "DEFAULT_REFINE",
    "EDGES_MAX_SIDE_PX",
    "EDGES_OFF_SQUARE_PX",
    "REFINE_METHODS",
    "RIG_FORMAT",
    "CellGrid",
    "Detection",
    "EdgeSet",
    "ElementEstimate",
    "QuadEdges",
    "Rig",
    "RigElement",
    "RigTracker",
    "SquarePose",
    "average_poses",
    "element_edges",
    "measure_rig",
    "nestmarker",
    "offset_quad",
    "refine_corners",
    "refine_lines",
    "refine_on_edges",
    "reliability_score",
    "render_cells",
    "reprojection_rms",
    "side_length_px",
    "solve_rig",
    "solve_square",
    "square_corners",
    "square_fit_rms",
]
