"""Live localization, the device's third use: an image-only pose model (ONNX) regresses the
camera pose of every frame; where the marker is visible its pose is the ground truth and
the live error is shown, and viewpoints with large errors are marked "collect more here".

Public (plugins may import the names in :data:`__all__`): the ONNX pose-model contract
(:mod:`~.contract`: metadata, checks, the preprocessing shared by training and inference),
the registry of model cards (:mod:`~.registry`), the paper's error figures
(:mod:`~.evaluation`) and the labelled image sets models are
trained and evaluated on (:mod:`~.posedata`). The per-frame processor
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
from edge.localization.posedata import IMAGE_KINDS, LabelledImages, open_labelled
from edge.localization.registry import (
    CARD_FORMAT,
    CARD_NAME,
    ModelCard,
    default_registry,
    scan_registry,
)

__all__ = [
    "CARD_FORMAT",
    "CARD_NAME",
    "FORMAT",
    "IMAGE_KINDS",
    "POSE_VECTOR",
    "THRESHOLDS",
    "ErrorSummary",
    "Evaluation",
    "InputSpec",
    "LabelledImages",
    "ModelCard",
    "OutputSpec",
    "PoseModelContract",
    "area_resize",
    "crop_box",
    "crop_resize",
    "default_registry",
    "input_intrinsics",
    "mean_pose",
    "normalise",
    "open_labelled",
    "parse_contract",
    "position_errors_mm",
    "rotation_errors_deg",
    "scan_registry",
    "summarise",
]
