"""``dataset pack`` / ``unpack``: a dataset as one archive, verified on unpack.

The archive is a plain tar (images are already compressed) of the dataset's files under
one folder named after it, plus ``<name>/.watchpose-pack.json`` listing every file with
its size and SHA-256 and the dataset's object id.

:func:`pack` refuses a dataset holding anything but regular files and folders (a
symbolic link, device or FIFO is one line) and checks every journalled image (size,
CRC-32, decodes) as it copies it; the archive is written under a temporary name and
renamed when complete (:func:`edge.files.atomic_file`).

:func:`unpack` reads the pack list first (malformed: one line), accepts only regular
files and folders that the list names with their sizes (no link, device, absolute path
or ``..``), extracts into a temporary folder while hashing, checks the SHA-256 of every
file and then the dataset itself (manifest, journal, every image's size, CRC and
decoding: :func:`edge.dataset.tools.verify`), and only then renames it into place and
reports it verified. A refusal (or a full disk) removes everything it extracted.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import stat
import tarfile
from pathlib import Path
from typing import Any

from edge.dataset.format import LOCK_NAME, TEMP_PREFIX, Dataset
from edge.errors import ConfigError, InputError
from edge.files import atomic_dir, atomic_file, irregular_entries, read_inside, writing

PACK_LIST = ".watchpose-pack.json"
PACK_FORMAT = "watchpose-pack/1"
MAX_PACK_LIST_BYTES = 64 * 1024 * 1024  # a listing of millions of files; never more
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_NAME = re.compile(r"^[^/\\\x00]+$")


def _files(root: Path) -> list[str]:
    """The dataset's files to pack, relative ``/``-separated, sorted (not the lock, an
    old pack list or temporary files)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            if name in (LOCK_NAME, PACK_LIST) or name.startswith(TEMP_PREFIX):
                continue
            out.append((Path(dirpath) / name).relative_to(root).as_posix())
    return out


def pack(root: str | Path, archive: str | Path) -> int:
    """Write ``archive`` (tar) of the dataset at ``root``; returns the number of files."""
    root = Path(root)
    ds = Dataset.open(root)
    archive = Path(archive)
    if archive.exists() or archive.is_symlink():
        raise ConfigError(f"{archive} exists; choose another archive name")
    bad = irregular_entries(root)
    if bad:
        raise InputError(f"{root}: {bad[0]}; a dataset to pack holds regular files only")
    images = {rec.image: i for i, rec in enumerate(ds)}
    name = root.resolve().name
    files = _files(root)
    listing: dict[str, Any] = {
        "format": PACK_FORMAT,
        "dataset": name,
        "object_id": ds.object_id,
        "samples": len(ds),
        "files": {},
    }
    # what the archive will take: the files, a 512-byte header each (PAX: a few), the end
    need = sum((root / rel).lstat().st_size + 2048 for rel in files) + 64 * 1024
    with (
        atomic_file(archive, need=need) as fh,
        tarfile.open(fileobj=fh, mode="w", format=tarfile.PAX_FORMAT) as tar,
    ):
        for rel in files:
            if rel in images:
                data = ds.checked_image_bytes(images[rel])  # size, CRC-32, decodes
                mtime = (root / rel).lstat().st_mtime
            else:
                data, st = read_inside(root, rel)
                mtime = st.st_mtime
            listing["files"][rel] = {"bytes": len(data), "sha256": _sha(data)}
            _add(tar, f"{name}/{rel}", data, mtime)
        _add(tar, f"{name}/{PACK_LIST}", (json.dumps(listing, indent=1) + "\n").encode(), 0.0)
    return len(files)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _add(tar: tarfile.TarFile, arcname: str, data: bytes, mtime: float) -> None:
    """One regular file (mode 0644) in the tar."""
    info = tarfile.TarInfo(arcname)
    info.size = len(data)
    info.mode = 0o644
    info.mtime = int(mtime)
    tar.addfile(info, io.BytesIO(data))


def read_pack_list(archive: Path, data: bytes) -> dict[str, dict[str, Any]]:
    """The pack list's ``files`` (rel → {"bytes", "sha256"}), validated; one
    :class:`InputError` for anything malformed."""
    where = f"{archive}: {PACK_LIST}"
    try:
        listing = json.loads(data)
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{where} is not valid JSON: {exc}") from None
    if not isinstance(listing, dict):
        raise InputError(f"{where} is not a JSON object")
    if listing.get("format") != PACK_FORMAT:
        raise InputError(f"{where}: format {listing.get('format')!r}, expected {PACK_FORMAT!r}")
    files = listing.get("files")
    if not isinstance(files, dict) or not files:
        raise InputError(f"{where}: 'files' must be a non-empty object (path → size, sha256)")
    for rel, meta in files.items():
        parts = rel.split("/") if isinstance(rel, str) else []
        if not parts or any(p in ("", ".", "..") or not _NAME.match(p) for p in parts):
            raise InputError(f"{where}: {rel!r} is not a path inside the dataset")
        if (
            not isinstance(meta, dict)
            or not isinstance(meta.get("bytes"), int)
            or isinstance(meta.get("bytes"), bool)
            or meta["bytes"] < 0
            or not isinstance(meta.get("sha256"), str)
            or not _SHA256.match(meta["sha256"])
        ):
            raise InputError(f"{where}: {rel!r} needs 'bytes' (integer >= 0) and 'sha256' (hex)")
    return files


def _members(archive: Path, tar: tarfile.TarFile) -> tuple[str, dict[str, tarfile.TarInfo]]:
    """The archive's top folder and its files by relative path; one :class:`InputError`
    for a member that is not a regular file or folder inside that one top folder."""
    members = tar.getmembers()
    tops = {m.name.split("/", 1)[0] for m in members}
    if len(tops) != 1:
        raise InputError(f"{archive}: not a dataset archive (several top folders)")
    top = tops.pop()
    if not _NAME.match(top) or top in (".", ".."):
        raise InputError(f"{archive}: not a dataset archive (top folder {top!r})")
    files: dict[str, tarfile.TarInfo] = {}
    for m in members:
        rel = m.name[len(top) + 1 :] if m.name != top else ""
        if m.isdir():
            continue
        if not m.isreg():
            kind = "a link" if m.issym() or m.islnk() else "not a regular file"
            raise InputError(f"{archive}: {m.name} is {kind}; a dataset holds regular files only")
        if rel in files:
            raise InputError(f"{archive}: {m.name} is in the archive twice")
        files[rel] = m
    if PACK_LIST not in files:
        raise InputError(f"{archive}: not a dataset archive (no {PACK_LIST})")
    return top, files


def unpack(archive: str | Path, dest: str | Path) -> Path:
    """Extract ``archive`` into ``dest`` and verify it (see the module doc); returns the
    dataset folder. Nothing is left behind when it refuses."""
    from edge.dataset.tools import verify

    archive, dest = Path(archive), Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"{dest} is a file; unpack into a new folder")
    if dest.exists() and any(dest.iterdir()):
        raise ConfigError(f"{dest} is not empty; unpack into a new folder")
    if not archive.exists():
        raise InputError(f"{archive}: no such file")
    if not archive.is_file() or not tarfile.is_tarfile(archive):
        raise InputError(f"{archive}: not a dataset archive (not a tar file)")
    created = not dest.exists()
    try:
        with tarfile.open(archive, "r") as tar:
            top, members = _members(archive, tar)
            head = members.pop(PACK_LIST)
            if head.size > MAX_PACK_LIST_BYTES:
                raise InputError(f"{archive}: {PACK_LIST} is {head.size} bytes: not a pack list")
            listed = read_pack_list(archive, _read(tar, head))
            if set(members) != set(listed):
                extra, missing = (
                    sorted(set(members) - set(listed)),
                    sorted(set(listed) - set(members)),
                )
                raise InputError(f"{archive}: files differ from the pack list "
                                 f"(missing {missing[:3]}, extra {extra[:3]})")  # fmt: skip
            root = dest / top
            with atomic_dir(root) as tmp:
                for rel, m in sorted(members.items()):
                    _extract(archive, tar, m, tmp / rel, listed[rel])
                problems = verify(tmp)
                if problems:
                    raise InputError(f"{archive}: the dataset inside is not intact: {problems[0]}"
                                     + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))  # fmt: skip
    except tarfile.TarError as exc:
        _remove_created(dest, created)
        raise InputError(f"{archive}: cannot read the archive: {exc}") from exc
    except BaseException:
        _remove_created(dest, created)
        raise
    return root


def _read(tar: tarfile.TarFile, m: tarfile.TarInfo) -> bytes:
    fh = tar.extractfile(m)
    assert fh is not None  # a regular member
    return fh.read()


def _extract(archive: Path, tar: tarfile.TarFile, m: tarfile.TarInfo, dst: Path,
             meta: dict[str, Any]) -> None:  # fmt: skip
    """One member to ``dst`` (a regular file, mode 0644), its size and SHA-256 checked
    against the pack list while it streams."""
    if m.size != meta["bytes"]:
        raise InputError(
            f"{archive}: {m.name} is {m.size} bytes, the pack list says {meta['bytes']}"
        )
    with writing(dst):
        dst.parent.mkdir(parents=True, exist_ok=True)
    src = tar.extractfile(m)
    assert src is not None
    h = hashlib.sha256()
    with atomic_file(dst, need=m.size, fsync=False) as out:
        for block in iter(lambda: src.read(1 << 20), b""):
            h.update(block)
            out.write(block)
        if h.hexdigest() != meta["sha256"]:
            raise InputError(f"{archive}: {m.name} does not match its SHA-256 (corrupt archive)")
    os.chmod(dst, stat.S_IRUSR | stat.S_IWUSR | stat.S_IRGRP | stat.S_IROTH)


def _remove_created(dest: Path, created: bool) -> None:
    """Remove ``dest`` again when this unpack created it (it is empty by then)."""
    if created:
        with contextlib.suppress(OSError):
            dest.rmdir()
