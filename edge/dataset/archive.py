"""``dataset pack`` / ``unpack``: a dataset as one archive, verified on unpack.

The archive is a plain tar (images are already compressed) of the dataset's files under
one folder named after it, plus ``<name>/.watchpose-pack.json`` listing every file with
its size and SHA-256 and the dataset's object id. :func:`unpack` extracts with tar's
``data`` filter (no absolute paths, links out of the folder or devices), refuses a
non-empty target, and checks that exactly the listed files arrived with their sizes and
hashes; the result is then an ordinary dataset (``dataset check`` it).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tarfile
from pathlib import Path

from edge.dataset.format import LOCK_NAME, TEMP_PREFIX, Dataset
from edge.errors import ConfigError, InputError

PACK_LIST = ".watchpose-pack.json"
PACK_FORMAT = "watchpose-pack/1"


def _files(root: Path) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            if name in (LOCK_NAME, PACK_LIST) or name.startswith(TEMP_PREFIX):
                continue
            out.append(Path(dirpath) / name)
    return out


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def pack(root: str | Path, archive: str | Path) -> int:
    """Write ``archive`` (tar) of the dataset at ``root``; returns the number of files."""
    root = Path(root)
    ds = Dataset.open(root)
    archive = Path(archive)
    if archive.exists():
        raise ConfigError(f"{archive} exists; choose another archive name")
    name = root.resolve().name
    files = _files(root)
    listing = {
        "format": PACK_FORMAT,
        "dataset": name,
        "object_id": ds.object_id,
        "samples": len(ds),
        "files": {
            str(p.relative_to(root)): {"bytes": p.stat().st_size, "sha256": _digest(p)}
            for p in files
        },
    }
    tmp = archive.with_name(f"{TEMP_PREFIX}{archive.name}")
    with tarfile.open(tmp, "w", format=tarfile.PAX_FORMAT) as tar:
        for p in files:
            tar.add(p, arcname=f"{name}/{p.relative_to(root)}", recursive=False)
        data = (json.dumps(listing, indent=1) + "\n").encode()
        info = tarfile.TarInfo(f"{name}/{PACK_LIST}")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
    os.replace(tmp, archive)
    return len(files)


def unpack(archive: str | Path, dest: str | Path) -> Path:
    """Extract ``archive`` into ``dest`` and verify it; returns the dataset folder."""
    archive, dest = Path(archive), Path(dest)
    if dest.exists() and any(dest.iterdir()):
        raise ConfigError(f"{dest} is not empty; unpack into a new folder")
    if not archive.exists():
        raise InputError(f"{archive}: no such file")
    if not archive.is_file() or not tarfile.is_tarfile(archive):
        raise InputError(f"{archive}: not a dataset archive (not a tar file)")
    with tarfile.open(archive, "r") as tar:
        members = tar.getmembers()
        tops = {m.name.split("/", 1)[0] for m in members}
        if len(tops) != 1:
            raise InputError(f"{archive}: not a dataset archive (several top folders)")
        top = tops.pop()
        if f"{top}/{PACK_LIST}" not in {m.name for m in members}:
            raise InputError(f"{archive}: not a dataset archive (no {PACK_LIST})")
        dest.mkdir(parents=True, exist_ok=True)
        try:
            tar.extractall(dest, filter="data")
        except (OSError, tarfile.TarError) as exc:
            raise InputError(f"{archive}: cannot extract: {exc}") from exc
    root = dest / top
    listing = json.loads((root / PACK_LIST).read_text())
    if listing.get("format") != PACK_FORMAT:
        raise InputError(f"{archive}: pack list format {listing.get('format')!r}")
    got = {str(p.relative_to(root)) for p in _files(root)}
    want = set(listing["files"])
    if got != want:
        extra, missing = sorted(got - want), sorted(want - got)
        raise InputError(
            f"{archive}: files differ from the pack list (missing {missing[:3]}, extra {extra[:3]})"
        )
    for rel, meta in listing["files"].items():
        p = root / rel
        if p.stat().st_size != meta["bytes"] or _digest(p) != meta["sha256"]:
            raise InputError(f"{archive}: {rel} does not match its SHA-256 (corrupt archive)")
    (root / PACK_LIST).unlink()
    return root
