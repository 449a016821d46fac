"""Reading a WatchPose dataset back (and the on-disk format constants the writer shares).

A dataset is one folder (see ``docs/dataset.md`` for every field)::

    DATASET/
      manifest.json      units, frames, pose convention, intrinsics, rig, gates, sessions
      samples.jsonl      the append-only journal: one JSON object per kept sample
      images/000000.png  one image per sample, named by its sample index
      .lock              held (flock) by the writer while a session runs

The journal is the source of truth: a sample exists when its line is complete. A line is
appended only after its image is durable, so a writer killed at any moment leaves at
most a torn last line (ignored here, with a warning) and images without a line (orphans:
ignored and reported).

Poses in the journal are ``[x, y, z, qw, qx, qy, qz]``: the camera position in the world
frame (MCS, or the object frame once calibrated; per record ``pose_frame``) in the
manifest's ``pose_unit`` (millimetres by default) and the camera-to-world rotation as a
unit quaternion, scalar first, ``w ≥ 0``. Inside the code (``Dataset.samples()``) poses
are :class:`edge.types.CameraPose` in metres, as everywhere in :mod:`edge`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.dataset import schema
from edge.dataset.posetxt import write_pose_txt
from edge.errors import InputError
from edge.files import TEMP_PREFIX as TEMP_PREFIX
from edge.files import read_inside, stat_inside
from edge.rig import Rig
from edge.types import CameraPose, Intrinsics, Sample

log = logging.getLogger("watchpose.dataset")

FORMAT = schema.FORMAT
MANIFEST_NAME = "manifest.json"
JOURNAL_NAME = schema.JOURNAL_NAME
IMAGES_DIR = schema.IMAGES_DIR
LOCK_NAME = ".lock"
# Temporary files (images and manifest being written) start with TEMP_PREFIX (edge.files's,
# imported above and shared); a reader ignores them and the writer deletes stale ones
# when it resumes.
INDEX_DIGITS = 6
IMAGE_EXTENSIONS = {"png": ".png", "jpeg": ".jpg"}
POSE_UNITS = {"m": 1.0, "mm": 1000.0}
POSE_VECTOR = ("x", "y", "z", "qw", "qx", "qy", "qz")

_IMAGE_NAME = re.compile(rf"^(\d{{{INDEX_DIGITS},}})\.(png|jpg)$")

POSE_CONVENTION = {
    "vector": list(POSE_VECTOR),
    "position": (
        "x, y, z: the camera centre in the world frame, x = -R^T t where (R, t) = T_cam<-world "
        "as solvePnP returns it; in pose_unit"
    ),
    "orientation": (
        "qw, qx, qy, qz: unit quaternion of R^T (camera-to-world rotation R_world<-cam), "
        "scalar first, canonicalised to qw >= 0"
    ),
    "world_frame": (
        "per sample 'pose_frame': 'mcs' = marker coordinate system (origin at the Nestmarker "
        "centre, z out of the marker face, x right and y up when the marker reads upright); "
        "'object' = object frame from the object calibration (identity until calibrated)"
    ),
    "camera_frame": "OpenCV camera frame: x right, y down, z forward (optical axis)",
}

UNITS = {
    "pose_position": "see pose_unit ('mm' or 'm')",
    "pose_orientation": "unit quaternion (w, x, y, z), dimensionless",
    "t_ns": "nanoseconds of the camera's monotonic clock (middle of exposure)",
    "shell_m": "metres (radius of the distance shell / virtual ball)",
    "viewpoint": "unit vector from the ball centre to the camera, world-frame axes",
    "reprojection_error_px": "pixels (RMS over marker corners)",
    "reliability": "dimensionless in [0, 1] (1 = sure)",
    "blur": "Crete et al. no-reference blur metric in [0, 1] (1 = blurriest)",
    "motion": "per key: the key's suffix names the unit (_rad_s, _m_s, _px …)",
    "bytes": "bytes of the image file",
    "crc32": "zlib CRC-32 of the image file's bytes (unsigned)",
}


def decode_image(data: bytes) -> np.ndarray | None:
    """PNG/JPEG bytes → uint8 image as stored (BGR or grey); ``None`` if they do not decode
    (quietly: OpenCV's own error line about a broken file would be a second line beside
    the one the caller reports)."""
    import cv2

    logging_ = cv2.utils.logging
    level = logging_.getLogLevel()
    logging_.setLogLevel(logging_.LOG_LEVEL_SILENT)
    try:
        return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    finally:
        logging_.setLogLevel(level)


def image_name(index: int, image_format: str) -> str:
    """The image path of sample ``index`` relative to the dataset root."""
    return f"{IMAGES_DIR}/{index:0{INDEX_DIGITS}d}{IMAGE_EXTENSIONS[image_format]}"


def _num(value: Any) -> float | None:
    """A float for JSON, with NaN/inf written as null (JSON has no NaN)."""
    if value is None:
        return None
    f = float(value)
    return f if math.isfinite(f) else None


def encode_record(
    sample: Sample,
    *,
    index: int,
    image: str,
    session_id: str,
    pose_unit: str,
    nbytes: int,
    crc32: int,
) -> dict[str, Any]:
    """The journal object of one sample (the writer calls this; the reader inverts it)."""
    if pose_unit not in POSE_UNITS:
        raise ValueError(f"pose_unit must be one of {sorted(POSE_UNITS)}, got {pose_unit!r}")
    pose = sample.pose.as_vector(pose_unit)
    return {
        "index": int(index),
        "image": image,
        "session": session_id,
        "frame_index": int(sample.frame_index),
        "t_ns": int(sample.t_ns),
        "pose": [float(v) for v in pose],
        "pose_frame": sample.pose_frame,
        "shell_m": _num(sample.shell_m),
        "viewpoint": None
        if sample.viewpoint is None
        else [float(v) for v in np.asarray(sample.viewpoint, dtype=np.float64).reshape(3)],
        "tracker": sample.tracker,
        "elements": list(sample.elements),
        "reprojection_error_px": _num(sample.reprojection_error),
        "reliability": _num(sample.reliability),
        "blur": _num(sample.blur),
        "motion": {str(k): _num(v) for k, v in sample.motion.items()},
        "bytes": int(nbytes),
        "crc32": int(crc32),
    }


@dataclass(frozen=True)
class DatasetRecord:
    """One journalled sample: where its image is and the :class:`Sample` (metres)."""

    index: int
    image: str  # relative to the dataset root, '/'-separated
    session_id: str
    sample: Sample
    nbytes: int
    crc32: int
    # Only in post-processed datasets: intrinsics of this image when they differ from the
    # manifest's (focal-scaled zoom), and what was done to make it from its source sample.
    intrinsics: Intrinsics | None = None
    derived: dict[str, Any] | None = None


def decode_record(obj: dict[str, Any], pose_unit: str) -> DatasetRecord:
    """A journal object back to a :class:`DatasetRecord`; raises ``ValueError`` naming the
    first problem :func:`edge.dataset.schema.record_problems` finds if malformed."""
    scale = POSE_UNITS[pose_unit]
    problems = schema.record_problems(obj)
    if problems:
        raise ValueError(f"malformed journal record: {problems[0]}")
    try:
        vec = np.asarray(obj["pose"], dtype=np.float64).reshape(7)
        viewpoint = obj.get("viewpoint")
        nan = float("nan")
        sample = Sample(
            frame_index=int(obj["frame_index"]),
            t_ns=int(obj["t_ns"]),
            pose=CameraPose(position=vec[:3] / scale, quaternion=vec[3:]),
            pose_frame=str(obj.get("pose_frame", "mcs")),
            shell_m=None if obj.get("shell_m") is None else float(obj["shell_m"]),
            viewpoint=None if viewpoint is None else np.asarray(viewpoint, dtype=np.float64),
            tracker=str(obj.get("tracker", "")),
            elements=tuple(obj.get("elements", ())),
            reprojection_error=nan
            if obj.get("reprojection_error_px") is None
            else float(obj["reprojection_error_px"]),
            reliability=nan if obj.get("reliability") is None else float(obj["reliability"]),
            blur=None if obj.get("blur") is None else float(obj["blur"]),
            motion={k: (nan if v is None else float(v)) for k, v in obj.get("motion", {}).items()},
            index=int(obj["index"]),
        )
        own_k = obj.get("intrinsics")
        derived = obj.get("derived")
        return DatasetRecord(
            index=int(obj["index"]),
            image=str(obj["image"]),
            session_id=str(obj.get("session", "")),
            sample=sample,
            nbytes=int(obj.get("bytes", -1)),
            crc32=int(obj.get("crc32", -1)),
            intrinsics=None if own_k is None else Intrinsics.from_dict(own_k),
            derived=dict(derived) if isinstance(derived, dict) else None,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"malformed journal record: {type(exc).__name__}: {exc}") from exc


@dataclass
class JournalScan:
    """What :func:`read_journal` found in ``samples.jsonl``.

    ``good_bytes`` is the length of the journal up to the end of its last complete line:
    a resuming writer truncates the file there before appending.
    """

    objects: list[dict[str, Any]] = field(default_factory=list)
    torn_tail: bool = False
    bad_lines: list[int] = field(default_factory=list)  # 1-based line numbers
    good_bytes: int = 0


def read_journal(path: str | Path) -> JournalScan:
    """Parse the journal. A last line without its newline is torn (a write cut short) and
    skipped; a complete line that is not a JSON object is skipped and listed in
    ``bad_lines``."""
    scan = JournalScan()
    path = Path(path)
    try:
        data, _ = read_inside(path.parent, path.name)
    except InputError:
        if stat_inside(path.parent, path.name) is None:
            return scan
        raise
    return parse_journal(data, scan)


def parse_journal(data: bytes, scan: JournalScan | None = None) -> JournalScan:
    """:func:`read_journal` of the journal's bytes."""
    scan = scan or JournalScan()
    end = data.rfind(b"\n") + 1  # 0 when there is no complete line
    scan.good_bytes = end
    if end < len(data):
        scan.torn_tail = True
    for lineno, raw in enumerate(data[:end].split(b"\n")[:-1], start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            scan.bad_lines.append(lineno)
            continue
        if not isinstance(obj, dict):
            scan.bad_lines.append(lineno)
            continue
        scan.objects.append(obj)
    return scan


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The parsed ``manifest.json`` of a dataset folder, validated
    (:func:`edge.dataset.schema.check_manifest`); :class:`InputError` if absent, a link
    or otherwise not a regular file, or bad."""
    root = Path(root)
    path = root / MANIFEST_NAME
    if not root.is_dir() or stat_inside(root, MANIFEST_NAME) is None:
        raise InputError(f"{root}: not a WatchPose dataset (no {MANIFEST_NAME})")
    data, _ = read_inside(root, MANIFEST_NAME)
    try:
        manifest = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"{path}: cannot read the manifest: {exc}") from exc
    schema.check_manifest(manifest, path)
    return dict(manifest)


@dataclass
class LoadReport:
    """Problems met while opening a dataset; none of them stops the open.

    ``torn_tail``: the journal's last line was cut short (writer killed mid-line).
    ``bad_lines``: complete journal lines that do not parse (1-based line numbers).
    ``missing``: journalled images that do not exist (their records are left out).
    ``size_mismatch``: journalled images whose size differs from the journal's ``bytes``
    (kept; :meth:`Dataset.load_image` raises for them). ``duplicates``: indices journalled
    twice (the later line wins). ``orphans``: image files with no journal line (ignored).
    ``temp_files``: unfinished temporary files (ignored). ``unsafe``: journalled images
    that are symbolic links, devices, FIFOs or paths out of the folder (kept, so that
    every read of one refuses it). ``invalid``: why the records of ``bad_lines`` were
    refused (schema problems).
    """

    torn_tail: bool = False
    bad_lines: list[int] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    size_mismatch: list[str] = field(default_factory=list)
    duplicates: list[int] = field(default_factory=list)
    orphans: list[str] = field(default_factory=list)
    temp_files: list[str] = field(default_factory=list)
    unsafe: list[str] = field(default_factory=list)
    invalid: list[str] = field(default_factory=list)

    @property
    def clean(self) -> bool:
        return not (
            self.torn_tail
            or self.bad_lines
            or self.missing
            or self.size_mismatch
            or self.duplicates
            or self.orphans
            or self.temp_files
            or self.unsafe
        )

    def lines(self) -> list[str]:
        out = []
        if self.torn_tail:
            out.append("journal: torn last line ignored (writer stopped mid-line)")
        if self.bad_lines:
            out.append(
                f"journal: {len(self.bad_lines)} unreadable line(s) skipped: {self.bad_lines[:10]}"
            )
        out.extend(f"journal: {line}" for line in self.invalid[:10])
        out.extend(self.unsafe)
        if self.missing:
            out.append(
                f"{len(self.missing)} journalled image(s) missing, samples left out: "
                f"{self.missing[:10]}"
            )
        if self.size_mismatch:
            out.append(
                f"{len(self.size_mismatch)} image(s) differ in size from the journal: "
                f"{self.size_mismatch[:10]}"
            )
        if self.duplicates:
            out.append(
                f"{len(self.duplicates)} index(es) journalled twice, later line kept: "
                f"{self.duplicates[:10]}"
            )
        if self.orphans:
            out.append(f"{len(self.orphans)} orphan image(s) without a journal line ignored")
        if self.temp_files:
            out.append(f"{len(self.temp_files)} unfinished temporary file(s) ignored")
        return out


class Dataset:
    """A dataset folder opened for reading. Records are sorted by sample index.

    Use :meth:`open`; ``len(ds)``, ``ds[i]`` (a :class:`DatasetRecord`), iteration,
    :meth:`samples` (``edge.types.Sample`` in metres, for re-seeding the virtual balls),
    :meth:`poses`, :meth:`load_image`, :meth:`to_cambridge_txt` and
    :meth:`to_watchpose_txt`.
    """

    def __init__(
        self, root: Path, manifest: dict[str, Any], records: list[DatasetRecord], report: LoadReport
    ) -> None:
        self.root = root
        self.manifest = manifest
        self.records = records
        self.report = report

    # -- opening -------------------------------------------------------------------

    @classmethod
    def open(
        cls, path: str | Path, *, check_images: bool = True, report_unsafe: bool = False
    ) -> Dataset:
        """Read the manifest and the journal of the dataset at ``path``.

        Tolerates what a killed writer leaves (torn last journal line, orphan images,
        temporary files): each is logged as a warning and listed in :attr:`report`.
        ``check_images`` stats every journalled image (missing ones are left out).
        Raises :class:`InputError` when ``path`` is not a dataset, and — a dataset is
        closed — when a journalled image is a symbolic link, device, FIFO or a path out
        of the folder; ``report_unsafe`` lists those in :attr:`report` instead (``dataset
        check``; every read of one still refuses it).
        """
        root = Path(path)
        manifest = read_manifest(root)
        unit = manifest["pose_unit"]
        scan = read_journal(root / manifest.get("journal", JOURNAL_NAME))
        report = LoadReport(torn_tail=scan.torn_tail, bad_lines=list(scan.bad_lines))
        by_index: dict[int, DatasetRecord] = {}
        for lineno, obj in enumerate(scan.objects, start=1):
            try:
                rec = decode_record(obj, unit)
            except ValueError as exc:
                report.bad_lines.append(lineno)
                report.invalid.append(f"record {lineno}: {str(exc).split(': ', 1)[-1]}")
                continue
            if rec.index in by_index:
                report.duplicates.append(rec.index)
            by_index[rec.index] = rec
        records = []
        for idx in sorted(by_index):
            rec = by_index[idx]
            if check_images:
                try:
                    st = stat_inside(root, rec.image)
                except InputError as exc:
                    report.unsafe.append(str(exc))
                    records.append(rec)
                    continue
                if st is None:
                    report.missing.append(rec.image)
                    continue
                size = st.st_size
                if rec.nbytes >= 0 and size != rec.nbytes:
                    report.size_mismatch.append(rec.image)
            records.append(rec)
        referenced = {r.image for r in by_index.values()}
        images_dir = root / IMAGES_DIR
        if images_dir.is_dir():
            for entry in sorted(os.listdir(images_dir)):
                rel = f"{IMAGES_DIR}/{entry}"
                if entry.startswith(TEMP_PREFIX):
                    report.temp_files.append(rel)
                elif _IMAGE_NAME.match(entry) and rel not in referenced:
                    report.orphans.append(rel)
        if report.unsafe and not report_unsafe:
            more = len(report.unsafe) - 1
            raise InputError(report.unsafe[0] + (f" (and {more} more)" if more else ""))
        for line in report.lines():
            log.warning("%s: %s", root, line)
        return cls(root, manifest, records, report)

    # -- metadata ------------------------------------------------------------------

    @property
    def pose_unit(self) -> str:
        return str(self.manifest["pose_unit"])

    @property
    def intrinsics(self) -> Intrinsics | None:
        data = self.manifest.get("intrinsics")
        return None if data is None else Intrinsics.from_dict(data)

    @property
    def rig(self) -> Rig | None:
        data = self.manifest.get("rig")
        return None if data is None else Rig.from_dict(data, source=f"{self.root} manifest rig")

    @property
    def sessions(self) -> list[dict[str, Any]]:
        return list(self.manifest.get("sessions", []))

    @property
    def object_calibration(self) -> dict[str, Any] | None:
        return self.manifest.get("object_calibration")

    @property
    def gates(self) -> dict[str, Any]:
        return dict(self.manifest.get("gates", {}))

    @property
    def object_id(self) -> str | None:
        """The id of the object the dataset was collected around (the models' registry
        keys on it); ``None`` for datasets written before it was recorded."""
        value = self.manifest.get("object_id")
        return None if value in (None, "") else str(value)

    def record_intrinsics(self, i: int) -> Intrinsics | None:
        """Intrinsics of the ``i``-th record's image: its own (focal-scaled zoom in a
        post-processed dataset) or the manifest's."""
        own = self.records[i].intrinsics
        return own if own is not None else self.intrinsics

    # -- samples -------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> DatasetRecord:
        return self.records[i]

    def __iter__(self) -> Iterator[DatasetRecord]:
        return iter(self.records)

    def samples(self) -> list[Sample]:
        """Every sample as :class:`edge.types.Sample`: pose in metres in its
        ``pose_frame``, ``shell_m``, ``viewpoint``, gate figures and ``index``."""
        return [r.sample for r in self.records]

    def poses(self, unit: str = "mm") -> np.ndarray:
        """N×7 ``[x, y, z, qw, qx, qy, qz]`` with the position in ``unit`` ('mm' or 'm')."""
        if unit not in POSE_UNITS:
            raise InputError(f"pose unit must be one of {sorted(POSE_UNITS)}, got {unit!r}")
        if not self.records:
            return np.zeros((0, 7))
        return np.stack([r.sample.pose.as_vector(unit) for r in self.records])

    def image_path(self, i: int) -> Path:
        """Path of the image of the ``i``-th record (position, not sample index), once it
        is known to be a regular file inside the dataset (:class:`InputError` for a link,
        a device, a FIFO or a path out of the folder). Read it with
        :meth:`read_image_bytes`, which also checks its size and CRC."""
        rel = self.records[i].image
        stat_inside(self.root, rel)
        return self.root / rel

    def read_image_bytes(self, i: int, *, verify: bool = True) -> bytes:
        """The encoded image file of the ``i``-th record, read without following a link
        (:func:`edge.files.read_inside`); ``verify`` compares its size and CRC-32 with the
        journal — always done for a file with several hard links, whose bytes another
        folder may have changed. A missing, unsafe (link, device, FIFO, outside the
        folder), truncated or corrupt file raises one :class:`InputError` naming it."""
        rec = self.records[i]
        data, st = read_inside(self.root, rec.image)
        if verify or st.st_nlink > 1:
            self._verify(rec, data)
        return data

    def _verify(self, rec: DatasetRecord, data: bytes) -> None:
        """:class:`InputError` when ``data`` differs from the journal's size or CRC-32."""
        path = self.root / rec.image
        if rec.nbytes >= 0 and len(data) != rec.nbytes:
            raise InputError(
                f"{path}: image of sample {rec.index} is {len(data)} bytes, the journal "
                f"says {rec.nbytes} (truncated or replaced)"
            )
        if rec.crc32 >= 0 and zlib.crc32(data) != rec.crc32:
            raise InputError(f"{path}: image of sample {rec.index} fails its CRC-32 (corrupt)")

    def load_image(self, i: int, *, verify: bool = True) -> np.ndarray:
        """Decode the image of the ``i``-th record (BGR or grey uint8 as it was written).

        ``verify`` compares the file's size and CRC-32 with the journal first. A missing,
        truncated or corrupt file raises one :class:`InputError` naming it.
        """
        data = self.read_image_bytes(i, verify=verify)
        image = decode_image(data)
        if image is None:
            rec = self.records[i]
            raise InputError(
                f"{self.root / rec.image}: image of sample {rec.index} does not decode (corrupt)"
            )
        return image

    def checked_image_bytes(self, i: int) -> bytes:
        """The image file of the ``i``-th record once its size and CRC-32 match the
        journal and it decodes (what export, merge and pack copy); :class:`InputError`."""
        return self._read_checked(i)[0]

    def _read_checked(self, i: int) -> tuple[bytes, os.stat_result]:
        rec = self.records[i]
        data, st = read_inside(self.root, rec.image)
        self._verify(rec, data)
        if decode_image(data) is None:
            raise InputError(
                f"{self.root / rec.image}: image of sample {rec.index} does not decode (corrupt)"
            )
        return data, st

    def place_image(self, i: int, dst: str | Path) -> bytes:
        """Put the image of the ``i``-th record at ``dst`` (a new name in an output being
        written) and return its bytes: read without following a link, size and CRC-32
        checked against the journal, decoded (an undecodable file is refused even with a
        matching CRC), then hard-linked where the file system allows — the link is
        checked to be the very file that was verified — else written as a copy. Never
        creates a symbolic link. :class:`InputError` (one line) for a refused image."""
        from edge.files import write_bytes_atomic, writing

        dst = Path(dst)
        rec = self.records[i]
        data, st = self._read_checked(i)
        with writing(dst, len(data)):
            dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(self.root / rec.image, dst, follow_symlinks=False)
        except OSError:
            write_bytes_atomic(dst, data, fsync=False)
            return data
        got = os.lstat(dst)
        if (got.st_dev, got.st_ino) != (st.st_dev, st.st_ino):  # swapped since it was read
            os.unlink(dst)
            write_bytes_atomic(dst, data, fsync=False)
        return data

    # -- export --------------------------------------------------------------------

    def to_cambridge_txt(self, path: str | Path | None = None, unit: str = "m") -> Path:
        """Write a Cambridge Landmarks ``dataset_train.txt`` (the PoseNet / MapNet input).

        Three header lines, then ``ImageFile X Y Z W P Q R`` per sample: the image path
        (relative to the text file's folder), the camera centre in ``unit`` (metres by
        default, as PoseNet-style code expects) and the **world→camera** rotation
        quaternion ``W P Q R`` (scalar first), as the NVM models behind that dataset store
        it — the conjugate of this dataset's camera→world ``q``. Default path:
        ``DATASET/dataset_train.txt``. Returns the path written.
        See :mod:`edge.dataset.posetxt` for both conventions.
        """
        out = Path(path) if path is not None else self.root / "dataset_train.txt"
        return write_pose_txt(out, self.root, self.records, unit, "cambridge", self.root.name)

    def to_watchpose_txt(self, path: str | Path | None = None, unit: str = "mm") -> Path:
        """The same text layout with this dataset's own convention: camera centre and the
        **camera→world** quaternion (the journal's ``pose``), position in ``unit``.
        Default path ``DATASET/poses_watchpose.txt``; not for Cambridge-style code."""
        out = Path(path) if path is not None else self.root / "poses_watchpose.txt"
        return write_pose_txt(out, self.root, self.records, unit, "watchpose", self.root.name)

    def to_posenet_txt(self, path: str | Path | None = None, unit: str = "m") -> Path:
        """Alias of :meth:`to_cambridge_txt` (kept for callers of the old name, which
        wrote the camera→world quaternion under the Cambridge layout — rotations inverted
        for PoseNet code; that convention is now :meth:`to_watchpose_txt`)."""
        return self.to_cambridge_txt(path, unit)


def read_posenet_txt(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read back a ``dataset_train.txt`` (3 header lines): image paths and N×7 poses."""
    names: list[str] = []
    rows: list[list[float]] = []
    for lineno, line in enumerate(Path(path).read_text().splitlines()[3:], start=4):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 8:
            raise InputError(f"{path}:{lineno}: expected an image path and 7 numbers")
        names.append(parts[0])
        rows.append([float(v) for v in parts[1:]])
    return names, np.asarray(rows, dtype=np.float64).reshape(-1, 7)
