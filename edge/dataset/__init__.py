"""The dataset a collection session writes: a folder of images, an append-only journal of
samples (``samples.jsonl``) and a manifest. :mod:`~edge.dataset.format` fixes the format
(names, record encoding, units) and reads it back (:class:`Dataset`); the writer is the
``dataset`` sink plugin. :mod:`~edge.dataset.identity` resolves the object id and the
frames poses are in, :mod:`~edge.dataset.posetxt` writes pose lists (Cambridge
convention and ours), :mod:`~edge.dataset.labels` keeps label sets beside the
marker's (the feature map's ``refined`` poses), :mod:`~edge.dataset.tools` checks, edits, merges and packs
datasets. Public: plugins may import this package.

May import the core and :mod:`edge.markers`.
"""

from edge.dataset.format import (
    FORMAT,
    IMAGE_EXTENSIONS,
    IMAGES_DIR,
    INDEX_DIGITS,
    JOURNAL_NAME,
    LOCK_NAME,
    MANIFEST_NAME,
    POSE_CONVENTION,
    POSE_UNITS,
    POSE_VECTOR,
    TEMP_PREFIX,
    UNITS,
    Dataset,
    DatasetRecord,
    JournalScan,
    LoadReport,
    decode_image,
    decode_record,
    encode_record,
    image_name,
    read_journal,
    read_manifest,
    read_posenet_txt,
)
from edge.dataset.identity import (
    UNNAMED,
    ball_centre,
    check_object_id,
    frame_to_mcs,
    resolve_object_id,
)
from edge.dataset.labels import (
    LABEL_SETS,
    labelled_samples,
    read_label_set,
    with_labels,
    write_label_set,
)
from edge.dataset.posetxt import quat_conjugate, write_pose_txt

__all__ = [
    "FORMAT",
    "IMAGES_DIR",
    "IMAGE_EXTENSIONS",
    "INDEX_DIGITS",
    "JOURNAL_NAME",
    "LABEL_SETS",
    "LOCK_NAME",
    "MANIFEST_NAME",
    "POSE_CONVENTION",
    "POSE_UNITS",
    "POSE_VECTOR",
    "TEMP_PREFIX",
    "UNITS",
    "UNNAMED",
    "Dataset",
    "DatasetRecord",
    "JournalScan",
    "LoadReport",
    "ball_centre",
    "check_object_id",
    "decode_image",
    "decode_record",
    "encode_record",
    "frame_to_mcs",
    "image_name",
    "labelled_samples",
    "quat_conjugate",
    "read_journal",
    "read_label_set",
    "read_manifest",
    "read_posenet_txt",
    "resolve_object_id",
    "with_labels",
    "write_label_set",
    "write_pose_txt",
]
