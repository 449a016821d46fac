"""The dataset a collection session writes: a folder of images, an append-only journal of
samples (``samples.jsonl``) and a manifest. :mod:`~edge.dataset.format` fixes the format
(names, record encoding, units) and reads it back (:class:`Dataset`); the writer is the
``dataset`` sink plugin. Public: plugins may import this package.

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
    decode_record,
    encode_record,
    image_name,
    read_journal,
    read_manifest,
    read_posenet_txt,
)

__all__ = [
    "FORMAT",
    "IMAGES_DIR",
    "IMAGE_EXTENSIONS",
    "INDEX_DIGITS",
    "JOURNAL_NAME",
    "LOCK_NAME",
    "MANIFEST_NAME",
    "POSE_CONVENTION",
    "POSE_UNITS",
    "POSE_VECTOR",
    "TEMP_PREFIX",
    "UNITS",
    "Dataset",
    "DatasetRecord",
    "JournalScan",
    "LoadReport",
    "decode_record",
    "encode_record",
    "image_name",
    "read_journal",
    "read_manifest",
    "read_posenet_txt",
]
