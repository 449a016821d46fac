"""Live localization, the device's third use: an image-only pose model (ONNX) regresses the
camera pose of every frame; where the marker is visible its pose is the ground truth and
the live error is shown, and viewpoints with large errors are marked "collect more here".

Public (plugins may import the names in :data:`__all__`): the ONNX pose-model contract
(:mod:`~.contract`: metadata, checks, the preprocessing shared by training and inference),
the registry of model cards and its search path (:mod:`~.registry`), the paper's error
figures (:mod:`~.evaluation`), the labelled image sets models are
trained and evaluated on (:mod:`~.posedata`), the per-object 3D feature map
(:mod:`~.featuremap`: ``build_map``, ``load_map``, ``FeatureMap``) and the estimators'
result (``PoseEstimate``, from :mod:`edge.types`). The per-frame processor
(:mod:`~.processor`), the smoothing (:mod:`~.smoothing`) and the "collect more here" map
(:mod:`~.needs`) are internal.

May import the core, :mod:`edge.host`, :mod:`edge.markers`, :mod:`edge.dataset` and
:mod:`edge.collection` (the virtual balls and the AR overlay's box drawing).
"""

from edge.localization.contract import (
    FORMAT,
    POSE_VECTOR,
    InputSpec,
    OutputSpec,
    PoseModelContract,
    area_resize,
    crop_box,
    crop_resize,
    input_intrinsics,
    normalise,
    parse_contract,
)
from edge.localization.evaluation import (
    THRESHOLDS,
    ErrorSummary,
    Evaluation,
    mean_pose,
    position_errors_mm,
    rotation_errors_deg,
    summarise,
)
from edge.localization.featuremap import MANIFEST_NAME as MAP_MANIFEST_NAME
from edge.localization.featuremap import (
    MAP_FORMAT,
    FeatureMap,
    FeatureParams,
    MapReport,
    PriorSigmas,
    build_map,
    load_map,
    make_detector,
)
from edge.localization.featuremap import detect as detect_features
from edge.localization.posedata import IMAGE_KINDS, LabelledImages, open_labelled
from edge.localization.registry import (
    CARD_FORMAT,
    CARD_NAME,
    ModelCard,
    card_files,
    confined_file,
    default_registry,
    find_cards,
    find_entry,
    registry_search_path,
    scan_registry,
    sha256_file,
    shipped_registry,
    user_registry,
)
from edge.types import POSE_SOURCES as SOURCES
from edge.types import PoseEstimate

__all__ = [
    "CARD_FORMAT",
    "CARD_NAME",
    "FORMAT",
    "IMAGE_KINDS",
    "MAP_FORMAT",
    "MAP_MANIFEST_NAME",
    "POSE_VECTOR",
    "SOURCES",
    "THRESHOLDS",
    "ErrorSummary",
    "Evaluation",
    "FeatureMap",
    "FeatureParams",
    "InputSpec",
    "LabelledImages",
    "MapReport",
    "ModelCard",
    "OutputSpec",
    "PoseEstimate",
    "PoseModelContract",
    "PriorSigmas",
    "area_resize",
    "build_map",
    "card_files",
    "confined_file",
    "crop_box",
    "crop_resize",
    "default_registry",
    "detect_features",
    "find_cards",
    "find_entry",
    "input_intrinsics",
    "load_map",
    "make_detector",
    "mean_pose",
    "normalise",
    "open_labelled",
    "parse_contract",
    "position_errors_mm",
    "registry_search_path",
    "rotation_errors_deg",
    "scan_registry",
    "sha256_file",
    "shipped_registry",
    "summarise",
    "user_registry",
]
