"""The ``dataset`` sink: writes kept samples so that none is ever lost.

Order of every write (the durability argument, see ``docs/dataset.md``):

1. encode the image (PNG lossless or JPEG) in memory;
2. check free space against the low-water mark (stop cleanly before the disk is full);
3. write it to ``images/.tmp-NNNNNN.ext``, ``fsync`` it, ``os.replace`` it to
   ``images/NNNNNN.ext``, ``fsync`` the folder (the rename is durable);
4. append its journal line to ``samples.jsonl`` (one ``write``, ``fsync``).

A kill at any moment therefore leaves: complete samples (image + line), at most one
image without a line (an orphan, ignored by the reader), at most one temporary file, and
— only if the kill lands inside the one ``write`` of a line, which the kernel makes
all-or-nothing for a regular file in practice — a torn last line that the reader skips
and a resuming writer cuts off. ``ENOSPC`` or any other ``OSError`` undoes the
half-done step and raises :class:`edge.errors.SessionAbort` naming the folder and the
free space; everything journalled before stays loadable.

The manifest is rewritten only atomically (temp file + fsync + ``os.replace``) at open,
when intrinsics or the object calibration arrive, and at close.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import shutil
import time
import zlib
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

import edge
from edge import (
    Alert,
    ConfigError,
    Frame,
    InputError,
    Intrinsics,
    Sample,
    SessionAbort,
    SessionInfo,
    SessionSummary,
    read_json,
)
from edge import dataset as fmt
from edge.markers import Rig
from plugins.dataset.journal import Journal, write_all

log = logging.getLogger("watchpose.dataset")

_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
_MB = 1024.0 * 1024.0


def _fsync_dir(fd: int) -> None:
    os.fsync(fd)


def _intrinsics_differ(a: Intrinsics, b: Intrinsics) -> str | None:
    if a.size != b.size:
        return f"image size {a.size[0]}x{a.size[1]} vs {b.size[0]}x{b.size[1]}"
    if not np.allclose(a.K, b.K, rtol=1e-6, atol=1e-9):
        return f"camera matrix K {a.K.tolist()} vs {b.K.tolist()}"
    n = max(a.dist.size, b.dist.size)
    da = np.pad(a.dist, (0, n - a.dist.size))
    db = np.pad(b.dist, (0, n - b.dist.size))
    if not np.allclose(da, db, rtol=1e-6, atol=1e-12):
        return f"distortion {a.dist.tolist()} vs {b.dist.tolist()}"
    return None


def _take_lock(root: Path, create: bool) -> int:
    """The exclusive lock on ``root``'s lock file (its fd; closing it releases the lock),
    or -1 when there is no lock file and ``create`` is False. A lock held by another
    session is one :class:`ConfigError`."""
    path = root / fmt.LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | (os.O_CREAT if create else 0), 0o644)
    except OSError as exc:
        if not create:
            return -1  # no lock file (or no folder): nobody writes there
        raise ConfigError(f"dataset folder {root}: cannot lock: {exc.strerror or exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        os.close(fd)
        raise ConfigError(
            f"dataset folder {root} is being written by another session (lock held on {path})"
        ) from exc
    return fd


def _json_roundtrip(data: Any) -> Any:
    return json.loads(json.dumps(data, default=str))


class DatasetSink:
    """Writes every kept sample (image + 7-D pose + gate figures) to a dataset folder.

    Built by the ``dataset`` factory in :mod:`plugins.dataset`; see there for options.
    :meth:`_write_bytes` is the documented seam every file byte goes through (tests
    replace it on an instance to inject ``OSError(ENOSPC)``).
    """

    wants_frames = False

    def __init__(
        self,
        ctx: Any,
        *,
        image_format: str = "png",
        jpeg_quality: int = 95,
        png_compression: int = 1,
        png_fast: bool = True,
        pose_unit: str = "mm",
        fsync: bool = True,
        journal_fsync_every: int = 1,
        min_free_mb: float = 64.0,
        warn_free_mb: float = 512.0,
        object_calibration: str = "",
    ) -> None:
        self.ctx = ctx
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.png_compression = png_compression
        self.png_fast = png_fast
        self.pose_unit = pose_unit
        self.fsync = fsync
        self.journal_fsync_every = journal_fsync_every
        self.min_free_mb = min_free_mb
        self.warn_free_mb = warn_free_mb
        self.object_calibration_path = object_calibration
        self.root: Path | None = None
        self.manifest: dict[str, Any] = {}
        self.written = 0  # samples written in this session
        self.next_index = 0
        self.abort_message: str | None = None
        self._journal: Journal | None = None
        self._lock_fd = -1
        self._root_fd = -1
        self._images_fd = -1
        self._session: dict[str, Any] = {}
        self._replaces_empty = False  # the folder holds a dataset without samples
        #: bytes of images and journal lines this session wrote (the status line's disk)
        self.bytes_written = 0
        self._low_warned = False
        self._size_warned = False
        self._ext = fmt.IMAGE_EXTENSIONS[image_format]
        if image_format == "png" and png_fast:
            # Sub filter + Huffman-only deflate: measured 1.5-2.5x faster than zlib level 1 with
            # adaptive filters and ~10 % smaller on noisy camera frames (bench_dataset_write).
            self._params = [
                cv2.IMWRITE_PNG_COMPRESSION,
                png_compression,
                cv2.IMWRITE_PNG_STRATEGY,
                cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
                cv2.IMWRITE_PNG_FILTER,
                cv2.IMWRITE_PNG_FILTER_SUB,
            ]
        elif image_format == "png":
            self._params = [cv2.IMWRITE_PNG_COMPRESSION, png_compression]
        else:
            self._params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]

    # -- the seam ----------------------------------------------------------------------

    def _write_bytes(self, fd: int, data: bytes) -> None:
        """Write all of ``data`` to ``fd``. Every byte of images, journal and manifest goes
        through here; a test may replace it on the instance to raise ``OSError``."""
        write_all(fd, data)

    # -- open --------------------------------------------------------------------------

    def open(self, info: SessionInfo) -> None:
        """Create the dataset (or continue it when ``info.resume``) and record the session.

        Raises :class:`ConfigError` when the folder is missing from the config, already
        holds a dataset without ``--resume``, holds none with ``--resume``, is used by
        another writer, or was written with incompatible settings (intrinsics, rig, pose
        unit, object calibration).
        """
        out = info.out_dir if info.out_dir is not None else getattr(self.ctx, "out_dir", None)
        if out is None:
            raise ConfigError("sink 'dataset' needs an output folder: pass --out DIR")
        root = Path(out)
        # before anything is created, so that a refusal leaves nothing behind
        self._check_not_locked(root)
        self._check_folder_state(root, info)
        try:
            (root / fmt.IMAGES_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"dataset folder {root}: cannot create: {exc.strerror or exc}"
            ) from exc
        self._lock(root)
        try:
            self._open_locked(root, info)
        except BaseException:
            self._release()
            raise

    def _lock(self, root: Path) -> None:
        self._lock_fd = _take_lock(root, create=True)

    def _check_not_locked(self, root: Path) -> None:
        """Refuse a folder another session is writing (its lock held) before touching it."""
        fd = _take_lock(root, create=False)
        if fd >= 0:
            os.close(fd)  # closing releases the lock again

    def _open_locked(self, root: Path, info: SessionInfo) -> None:
        """Open the dataset in ``root`` (its lock held), step by step: what the dataset
        records (intrinsics, rig, object calibration), the folder's state against
        ``--resume``, the manifest (continued or new), this session's record in it, and
        the files (manifest written, journal opened)."""
        intrinsics, rig, calibration = self._session_inputs(info)
        self._check_folder_state(root, info)
        if info.resume:
            truncate_to: int | None
            manifest, truncate_to = self._continued_manifest(root, intrinsics, rig, calibration)
        else:
            manifest = self._new_manifest(intrinsics, rig, calibration)
            truncate_to = 0 if self._replaces_empty else None
            if self._replaces_empty:
                log.info("dataset %s: holds no sample yet; starting it anew", root)
                self._remove_temp_files(root)
        self._record_session(manifest, info)
        self._open_files(root, manifest, truncate_to)
        log.info(
            "dataset %s: %s at sample index %d (%s, poses in %s)",
            root,
            "resumed" if info.resume else "created",
            self.next_index,
            self.image_format,
            self.pose_unit,
        )

    def _session_inputs(
        self, info: SessionInfo
    ) -> tuple[Intrinsics | None, Rig | None, dict[str, Any] | None]:
        """The intrinsics and rig of the session (else of the plugin context) and the
        object calibration (option, else ``[collect].object_calibration``)."""
        intrinsics = (
            info.intrinsics
            if info.intrinsics is not None
            else getattr(self.ctx, "intrinsics", None)
        )
        rig = info.rig if info.rig is not None else getattr(self.ctx, "rig", None)
        return intrinsics, rig, self._object_calibration(info)

    def _check_folder_state(self, root: Path, info: SessionInfo) -> None:
        """A new dataset needs a folder without one — or with an empty one (no sample, no
        image: what a session that kept nothing, or was killed before its first sample,
        leaves), which it replaces; ``--resume`` needs one. ``root`` must be a folder
        if it exists."""
        if root.exists() and not root.is_dir():
            raise ConfigError(f"--out {root}: is a file, not a folder")
        exists = (root / fmt.MANIFEST_NAME).exists()
        if exists and not info.resume:
            n = len(fmt.read_journal(root / fmt.JOURNAL_NAME).objects)
            if n or self._image_files(root):
                raise ConfigError(
                    f"{root} already holds a dataset ({n} samples); use --resume to continue "
                    "it or choose another --out folder"
                )
            self._replaces_empty = True
        if info.resume and not exists:
            raise ConfigError(f"--resume: {root} holds no dataset (no {fmt.MANIFEST_NAME})")

    @staticmethod
    def _image_files(root: Path) -> list[str]:
        """The finished image files in ``root/images`` (temporary ones left out)."""
        folder = root / fmt.IMAGES_DIR
        if not folder.is_dir():
            return []
        return [n for n in os.listdir(folder) if not n.startswith(fmt.TEMP_PREFIX)]

    def _continued_manifest(
        self,
        root: Path,
        intrinsics: Intrinsics | None,
        rig: Rig | None,
        calibration: dict[str, Any] | None,
    ) -> tuple[dict[str, Any], int]:
        """The manifest of the dataset being resumed, checked against this session's
        settings, and the journal's length of complete lines (bytes) to keep. Sets
        :attr:`next_index` after the last sample and removes unfinished temp files."""
        try:
            manifest = fmt.read_manifest(root)
        except InputError as exc:
            raise ConfigError(f"--resume: {exc}") from exc
        self._check_compatible(root, manifest, intrinsics, rig, calibration)
        scan = fmt.read_journal(root / fmt.JOURNAL_NAME)
        indices = [o["index"] for o in scan.objects if isinstance(o.get("index"), int)]
        self.next_index = max(indices) + 1 if indices else 0
        self._remove_temp_files(root)
        if intrinsics is not None and manifest.get("intrinsics") is None:
            manifest["intrinsics"] = intrinsics.to_dict()
        if rig is not None and manifest.get("rig") is None:
            manifest["rig"] = rig.to_dict()
        if calibration is not None:
            manifest["object_calibration"] = calibration
        return manifest, scan.good_bytes

    def _record_session(self, manifest: dict[str, Any], info: SessionInfo) -> None:
        """This session's gates, image settings and durability in ``manifest``, and its
        entry in ``manifest["sessions"]`` (kept as :attr:`_session`, closed by :meth:`close`)."""
        gates = _json_roundtrip(info.config.get("collect", {})) if info.config else {}
        manifest["gates"] = gates
        object_id = fmt.resolve_object_id(
            info.config, manifest.get("object_calibration"), info.camera
        )
        if manifest.get("object_id") not in (None, object_id):
            raise ConfigError(
                f"--resume: {info.out_dir} holds object {manifest['object_id']!r}, this session is for "
                f"{object_id!r} (collect.object_id); choose another --out folder"
            )
        manifest["object_id"] = object_id
        manifest["image"] = self._image_settings()
        manifest["durability"] = {
            "atomic_images": True,
            "fsync": self.fsync,
            "journal_fsync_every": self.journal_fsync_every,
        }
        self._session = {
            "session_id": info.session_id,
            "started_unix_s": info.started_unix_s,
            "ended_unix_s": None,
            "end_reason": None,
            "resumed": bool(info.resume),
            "software_version": edge.__version__,
            "camera": info.camera,
            "tracker": info.tracker,
            "first_index": self.next_index,
            "samples": 0,
            "image": self._image_settings(),
            "gates": gates,
        }
        manifest.setdefault("sessions", []).append(self._session)
        manifest["software"] = {"name": "watchpose", "version": edge.__version__}

    def _open_files(self, root: Path, manifest: dict[str, Any], truncate_to: int | None) -> None:
        """Open the folders, write ``manifest`` and open the journal (cut to
        ``truncate_to`` bytes when resuming). A failed manifest write aborts the session."""
        self.root = root
        self.manifest = manifest
        self._root_fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
        self._images_fd = os.open(root / fmt.IMAGES_DIR, os.O_RDONLY | os.O_DIRECTORY)
        try:
            self._write_manifest()
        except OSError as exc:
            raise self._abort("the manifest", exc) from exc
        self._journal = Journal(
            root / fmt.JOURNAL_NAME,
            fsync=self.fsync,
            fsync_every=self.journal_fsync_every,
            truncate_to=truncate_to,
            write_bytes=lambda fd, data: self._write_bytes(fd, data),
        )
        if self.fsync:
            _fsync_dir(self._root_fd)  # the journal's (and images/'s) folder entries

    def _image_settings(self) -> dict[str, Any]:
        if self.image_format == "png":
            return {
                "format": "png",
                "lossless": True,
                "png_compression": self.png_compression,
                "png_fast": self.png_fast,
            }
        return {"format": "jpeg", "lossless": False, "jpeg_quality": self.jpeg_quality}

    def _new_manifest(
        self, intrinsics: Intrinsics | None, rig: Rig | None, calibration: dict[str, Any] | None
    ) -> dict[str, Any]:
        return {
            "format": fmt.FORMAT,
            "created_unix_s": time.time(),
            "software": {"name": "watchpose", "version": edge.__version__},
            "pose_unit": self.pose_unit,
            "pose_convention": fmt.POSE_CONVENTION,
            "units": fmt.UNITS,
            "journal": fmt.JOURNAL_NAME,
            "images_dir": fmt.IMAGES_DIR,
            "intrinsics": None if intrinsics is None else intrinsics.to_dict(),
            "rig": None if rig is None else rig.to_dict(),
            "object_calibration": calibration,
            "gates": {},
            "sessions": [],
        }

    def _object_calibration(self, info: SessionInfo) -> dict[str, Any] | None:
        source: Any = self.object_calibration_path or None
        if source is None and info.config:
            source = (info.config.get("collect") or {}).get("object_calibration") or None
        if source is None:
            return None
        if isinstance(source, dict):
            return cast("dict[str, Any] | None", _json_roundtrip(source))
        path = Path(source)
        data = read_json(path, "object calibration")
        if not isinstance(data, dict):
            raise ConfigError(f"object calibration {path}: must be a JSON object")
        return data

    def _check_compatible(
        self,
        root: Path,
        manifest: dict[str, Any],
        intrinsics: Intrinsics | None,
        rig: Rig | None,
        calibration: dict[str, Any] | None,
    ) -> None:
        def fail(what: str) -> ConfigError:
            return ConfigError(
                f"--resume: {root} was collected with a different {what}; continue it with the "
                "same settings or choose another --out folder"
            )

        if manifest["pose_unit"] != self.pose_unit:
            raise fail(f"pose unit ({manifest['pose_unit']!r}, now {self.pose_unit!r})")
        old_k = manifest.get("intrinsics")
        if old_k is not None and intrinsics is not None:
            why = _intrinsics_differ(Intrinsics.from_dict(old_k), intrinsics)
            if why:
                raise fail(f"camera intrinsics ({why})")
        old_rig = manifest.get("rig")
        if old_rig is not None and rig is not None and old_rig != _json_roundtrip(rig.to_dict()):
            raise fail(f"marker rig ({old_rig.get('name')!r} vs {rig.name!r}, elements differ)")
        old_cal = manifest.get("object_calibration")
        if old_cal is not None and calibration is not None and old_cal != calibration:
            raise fail("object calibration")

    def _remove_temp_files(self, root: Path) -> None:
        for folder in (root, root / fmt.IMAGES_DIR):
            for entry in os.listdir(folder):
                if entry.startswith(fmt.TEMP_PREFIX):
                    log.warning("%s: removing unfinished file %s", root, entry)
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(folder / entry)

    # -- files -------------------------------------------------------------------------

    def _write_file_atomic(self, dir_fd: int, folder: Path, name: str, data: bytes) -> None:
        """``folder/name`` ← ``data`` via a temp file in the same folder, fsync, rename.
        On failure the temp file is removed and the old file (if any) is untouched."""
        tmp = folder / f"{fmt.TEMP_PREFIX}{name}"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            try:
                self._write_bytes(fd, data)
                if self.fsync:
                    os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, folder / name)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        if self.fsync:
            _fsync_dir(dir_fd)

    def _write_manifest(self) -> None:
        assert self.root is not None
        data = (json.dumps(self.manifest, indent=2, allow_nan=False) + "\n").encode()
        self._write_file_atomic(self._root_fd, self.root, fmt.MANIFEST_NAME, data)

    def free_mb(self) -> float:
        """Free space in the dataset folder's file system, MiB (for the caller)."""
        assert self.root is not None
        return shutil.disk_usage(self.root).free / _MB

    def _abort(self, what: str, exc: OSError | None) -> SessionAbort:
        assert self.root is not None
        try:
            free = f"{self.free_mb():.1f} MB free"
        except OSError:
            free = "free space unknown"
        n = self.next_index
        kept = (
            f"the dataset keeps {n} sample{'s' if n != 1 else ''} (indices 0..{n - 1}), "
            "all loadable"
            if n
            else "the dataset holds no samples yet"
        )
        if exc is None or exc.errno in _DISK_FULL:
            cause = "disk full"
        else:
            cause = f"write error ({exc.strerror or exc})"
        self.abort_message = f"{cause}: cannot write {what} in {self.root} ({free}); {kept}"
        log.error("%s", self.abort_message)
        return SessionAbort(self.abort_message)

    # -- samples -----------------------------------------------------------------------

    def encode_image(self, image: np.ndarray) -> bytes:
        """The image as PNG or JPEG bytes (what is written for one sample)."""
        ok, buf = cv2.imencode(self._ext, image, self._params)
        if not ok:
            raise InputError(
                f"dataset: cannot encode a {image.dtype} {image.shape} image as {self.image_format}"
            )
        return buf.tobytes()

    def on_frame(self, frame: Frame, result: Any) -> None:
        """Not used (``wants_frames`` is False)."""

    def on_sample(self, sample: Sample, frame: Frame) -> list[Alert]:
        """Write ``frame.image`` and its journal line; sets ``sample.index``.

        Returns the alerts raised (free space below ``warn_free_mb``), which are also
        logged; the loop fires them as ``watchpose_warning_raised`` on its processing
        thread. Raises :class:`SessionAbort`
        on a full disk (or below ``min_free_mb``) and on any write error.
        """
        if self.abort_message is not None:
            raise SessionAbort(self.abort_message)
        if self.root is None or self._journal is None:
            raise RuntimeError("dataset sink: on_sample before open")
        self._check_frame(frame)
        data = self.encode_image(frame.image)
        index = self.next_index
        alerts = self._check_space(len(data), index)
        rel = fmt.image_name(index, self.image_format)
        name = rel.rsplit("/", 1)[1]
        try:
            self._write_file_atomic(self._images_fd, self.root / fmt.IMAGES_DIR, name, data)
        except OSError as exc:
            raise self._abort(f"image {rel}", exc) from exc
        record = fmt.encode_record(
            sample,
            index=index,
            image=rel,
            session_id=self._session["session_id"],
            pose_unit=self.pose_unit,
            nbytes=len(data),
            crc32=zlib.crc32(data),
        )
        size = self._journal.size
        try:
            self._journal.append(record)
        except OSError as exc:
            with contextlib.suppress(OSError):  # not referenced: an orphan; tidy it away
                os.unlink(self.root / rel)
            raise self._abort(f"the journal line of sample {index}", exc) from exc
        self.bytes_written += len(data) + self._journal.size - size
        sample.index = index
        self.next_index = index + 1
        self.written += 1
        return alerts

    def _check_frame(self, frame: Frame) -> None:
        if self.manifest.get("intrinsics") is None and frame.intrinsics is not None:
            self.manifest["intrinsics"] = frame.intrinsics.to_dict()
            try:
                self._write_manifest()
            except OSError as exc:
                raise self._abort("the manifest", exc) from exc
        k = self.manifest.get("intrinsics")
        h, w = frame.image.shape[:2]
        if k is not None and (k["width"], k["height"]) != (w, h) and not self._size_warned:
            self._size_warned = True
            log.warning(
                "dataset: frame %d is %dx%d but the intrinsics are for %dx%d",
                frame.index,
                w,
                h,
                k["width"],
                k["height"],
            )

    def _check_space(self, nbytes: int, index: int) -> list[Alert]:
        """Low-water mark and ``disk_low`` alert; ``min_free_mb = 0`` turns the mark off
        (the session then stops on the file system's own ``ENOSPC``)."""
        if self.min_free_mb <= 0 and self.warn_free_mb <= 0:
            return []
        free = self.free_mb()
        after = free - nbytes / _MB
        if self.min_free_mb > 0 and after < self.min_free_mb:
            raise self._abort(
                f"sample {index} (low-water mark min_free_mb = {self.min_free_mb:g} MB reached)",
                None,
            )
        if after < self.warn_free_mb:
            if self._low_warned:
                return []
            self._low_warned = True
            alert = Alert(
                code="disk_low",
                message=f"disk nearly full: {free:.0f} MB free in {self.root}; the session "
                f"stops at {self.min_free_mb:g} MB",
                t_ns=time.monotonic_ns(),
                severity="warning",
            )
            log.warning("%s", alert.message)
            return [alert]
        self._low_warned = False
        return []

    def set_object_calibration(self, calibration: dict[str, Any]) -> None:
        """Record the object calibration (made during the session) in the manifest."""
        self.manifest["object_calibration"] = _json_roundtrip(calibration)
        try:
            self._write_manifest()
        except OSError as exc:
            raise self._abort("the manifest", exc) from exc

    # -- close -------------------------------------------------------------------------

    def close(self, summary: SessionSummary | None = None) -> None:
        """Sync the journal and record the session's end in the manifest; safe to call
        twice and after a :class:`SessionAbort` (a manifest that cannot be rewritten on a
        full disk stays as written at open, still valid)."""
        if self.root is None:
            return
        try:
            if self._journal is not None:
                try:
                    self._journal.close()
                except OSError as exc:
                    log.error("dataset %s: journal sync at close failed: %s", self.root, exc)
                self._journal = None
            self._session["ended_unix_s"] = time.time()
            reason = summary.end_reason if summary is not None else "closed"
            if self.abort_message is not None:
                reason = self.abort_message
            self._session["end_reason"] = reason
            self._session["samples"] = self.written
            try:
                self._write_manifest()
            except OSError as exc:
                log.error(
                    "dataset %s: could not update the manifest at close (%s); the one written "
                    "at open is kept",
                    self.root,
                    exc,
                )
        finally:
            self._release()
            self.root = None

    def _release(self) -> None:
        for name in ("_root_fd", "_images_fd", "_lock_fd"):
            fd = getattr(self, name)
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
                setattr(self, name, -1)
