"""The per-object 3D feature map (issue 26), built hloc-style, one small module per stage.

From a WatchPose dataset (images, marker-derived poses, intrinsics) with no
structure-from-motion guesswork, every stage a function of arrays (metres, the dataset's
``pose_frame`` as world frame, OpenCV camera frame)::

    features.py     local features per view (OpenCV ORB or SIFT)
    pairs.py        view pairs chosen by their known poses (near, overlapping)
    matching.py     matches verified against the known epipolar geometry (Sampson distance)
    tracks.py       multi-view tracks (connected components of the verified matches)
    triangulate.py  multi-view DLT with the known poses; cheirality, reprojection, angle
    bundle.py       bundle adjustment of points AND poses, the labels as priors
                    (scipy.optimize.least_squares, sparse Jacobian, robust loss)
    mapfile.py      the map folder: manifest + npz + COLMAP text model, verified on load
    build.py        the whole chain: ``build_map(dataset, out_dir) -> MapReport``

Only OpenCV and scipy (the device is arm64: no pycolmap wheel).
"""

from edge.localization.featuremap.build import MapReport, build_map
from edge.localization.featuremap.bundle import PriorSigmas
from edge.localization.featuremap.features import (
    FEATURE_TYPES,
    FeatureParams,
    detect,
    make_detector,
)
from edge.localization.featuremap.mapfile import MANIFEST_NAME, MAP_FORMAT, FeatureMap, load_map

__all__ = [
    "FEATURE_TYPES",
    "MANIFEST_NAME",
    "MAP_FORMAT",
    "FeatureMap",
    "FeatureParams",
    "MapReport",
    "PriorSigmas",
    "build_map",
    "detect",
    "load_map",
    "make_detector",
]
