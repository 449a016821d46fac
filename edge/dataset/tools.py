"""Dataset tools a user expects before training: check, flag, remove, merge.

* :func:`check` — every problem as one line: unreadable journal lines, missing,
  truncated, corrupt or undecodable images (size, CRC-32, decode), non-unit quaternions,
  poses outside every shell (with a ``locate`` callback from the caller, who knows the
  shells), duplicate samples (an index journalled twice, identical images), leftovers of
  a killed writer, no object id.
* :func:`flag` — mark samples (``manifest["flags"]``: index → reason); kept, shown red by
  ``dataset review``, dropped by ``remove --flagged``.
* :func:`remove` — drop samples: the journal is rewritten without them (temp file,
  fsync, rename), their images deleted, the removal recorded in ``manifest["removed"]``.
  Indices are ids: the others keep theirs (gaps are allowed).
* :func:`merge` — sessions of the same object into one new dataset, renumbered 0…N−1 in
  the order given; same object id, pose unit, intrinsics, rig and object calibration
  required.

Edits take the dataset's ``.lock`` (the writer's flock), so they never race a session.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edge.dataset.format import (
    JOURNAL_NAME,
    Dataset,
    LoadReport,
    decode_image,
    image_name,
    read_journal,
    read_manifest,
)
from edge.dataset.labels import check_label_sets
from edge.dataset.schema import IMAGE_PATH
from edge.dataset.writing import locked, write_manifest
from edge.errors import ConfigError, InputError
from edge.files import atomic_dir, irregular_entries, read_inside, write_bytes_atomic

Locate = Callable[[Any], bool]  # sample -> True when inside some shell


def _image_problems(ds: Dataset, decode: bool) -> Iterator[tuple[int, str | None, bytes | None]]:
    """Per record position: a problem of its image file (unsafe, missing, size, CRC-32,
    does not decode) or ``None`` with the file's bytes."""
    for i, rec in enumerate(ds):
        where = f"sample {rec.index} ({rec.image})"
        try:
            data = ds.read_image_bytes(i)
        except InputError as exc:
            yield i, f"{where}: {str(exc).split(': ', 1)[-1]}", None
            continue
        if decode and decode_image(data) is None:
            yield i, f"{where}: image does not decode", data
            continue
        yield i, None, data


def _integrity(ds: Dataset, leftovers: bool = True) -> list[str]:
    """The load report's problems (without ``leftovers``: only those that mean lost or
    unsafe data — not a torn last line, orphans, temporary files or a duplicated index,
    which a killed writer leaves and readers ignore), and every link, device or FIFO in
    the folder (unsafe images are reported per sample by the caller)."""
    r = ds.report
    if leftovers:
        problems = [line for line in r.lines() if line not in set(r.unsafe)]
    else:
        kept = LoadReport(bad_lines=r.bad_lines, invalid=r.invalid, missing=r.missing,
                          size_mismatch=r.size_mismatch)  # fmt: skip
        problems = kept.lines()
    referenced = {rec.image for rec in ds}
    for line in irregular_entries(ds.root):  # links, devices, FIFOs beside the images too
        if line.split(" is ", 1)[0] not in referenced:
            problems.append(f"{line}: a dataset holds regular files only")
    return problems


def verify(root: str | Path) -> list[str]:
    """What makes the dataset at ``root`` not intact, one line each (empty: intact):
    the manifest's and records' validation, links and other non-regular files, and every
    journalled image missing, of the wrong size or CRC-32, or undecodable; no samples.
    Kill leftovers that readers ignore are not counted (``check`` lists them). ``dataset
    unpack`` refuses an archive whose dataset has any."""
    try:
        ds = Dataset.open(root, report_unsafe=True)
    except InputError as exc:
        return [str(exc)]
    problems = _integrity(ds, leftovers=False)
    if not len(ds):
        problems.append("the dataset holds no samples")
    problems += [p for _, p, _ in _image_problems(ds, decode=True) if p]
    return problems


def check(root: str | Path, locate: Locate | None = None, decode: bool = True) -> list[str]:
    """Every problem of the dataset at ``root``, one line each (empty: clean)."""
    root = Path(root)
    ds = Dataset.open(root, report_unsafe=True)
    problems = _integrity(ds)
    problems += check_label_sets(ds)
    if not ds.object_id:
        problems.append("manifest: no object_id (set collect.object_id when collecting)")
    seen: dict[tuple[int, int], int] = {}
    for i, problem, data in _image_problems(ds, decode):
        rec = ds[i]
        where = f"sample {rec.index} ({rec.image})"
        if problem:
            problems.append(problem)
        if data is None:
            continue
        key = (zlib.crc32(data), len(data))
        if key in seen:
            problems.append(f"{where}: the same image as sample {seen[key]} (duplicate)")
        else:
            seen[key] = rec.index
        q = np.asarray(rec.sample.pose.quaternion, dtype=np.float64)
        if not np.all(np.isfinite(q)) or abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
            problems.append(f"{where}: quaternion {q.tolist()} is not a unit quaternion")
        if not np.all(np.isfinite(rec.sample.pose.position)):
            problems.append(f"{where}: position is not finite")
        elif locate is not None and not locate(rec.sample):
            d = rec.sample.pose.position
            problems.append(
                f"{where}: pose outside every shell (position {np.round(d, 3).tolist()} m)"
            )
    return problems


def flag(root: str | Path, indices: Sequence[int], reason: str = "flagged") -> int:
    """Flag samples by index; returns how many are flagged now."""
    root = Path(root)
    with locked(root):
        manifest = read_manifest(root)
        _check_known(root, indices)
        flags = dict(manifest.get("flags") or {})
        for i in indices:
            flags[str(int(i))] = reason
        manifest["flags"] = dict(sorted(flags.items(), key=lambda kv: int(kv[0])))
        write_manifest(root, manifest)
        return len(flags)


def _check_known(root: Path, indices: Sequence[int]) -> None:
    """One :class:`InputError` for the first index the dataset has no sample of."""
    known = {r.index for r in Dataset.open(root, check_images=False)}
    bad = sorted(set(indices) - known)
    if bad:
        raise InputError(f"{root}: no sample with index {bad[0]} (have {len(known)} samples)")


def unflag(root: str | Path, indices: Sequence[int]) -> int:
    """Clear the flags of samples by index (a sample not flagged stays so); returns how
    many are flagged now. An index without a sample is refused, as by :func:`flag`."""
    root = Path(root)
    with locked(root):
        manifest = read_manifest(root)
        _check_known(root, indices)
        flags = {
            k: v for k, v in (manifest.get("flags") or {}).items() if int(k) not in set(indices)
        }
        manifest["flags"] = flags
        write_manifest(root, manifest)
        return len(flags)


def remove(root: str | Path, indices: Sequence[int], reason: str = "removed") -> int:
    """Drop samples by index (journal rewritten atomically, images deleted); returns how
    many were removed."""
    root = Path(root)
    drop = {int(i) for i in indices}
    with locked(root):
        manifest = read_manifest(root)
        journal = root / manifest.get("journal", JOURNAL_NAME)
        scan = read_journal(journal)
        have = {o.get("index") for o in scan.objects}
        missing = sorted(drop - have)
        if missing:
            raise InputError(f"{root}: no sample with index {missing[0]}")
        keep = [o for o in scan.objects if o.get("index") not in drop]
        gone = [o for o in scan.objects if o.get("index") in drop]
        write_bytes_atomic(
            journal, "".join(json.dumps(o, allow_nan=False) + "\n" for o in keep).encode()
        )
        for o in gone:
            image = o.get("image")
            if isinstance(image, str) and IMAGE_PATH.match(image):  # never a path out
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(root / image)
        flags = manifest.get("flags") or {}
        manifest["flags"] = {k: v for k, v in flags.items() if int(k) not in drop}
        manifest.setdefault("removed", []).append(
            {"indices": sorted(drop), "reason": reason, "unix_s": time.time()}
        )
        write_manifest(root, manifest)
        return len(gone)


def _sha256(root: Path, rel: str) -> str:
    return hashlib.sha256(read_inside(root, rel)[0]).hexdigest()


def merge(sources: Sequence[str | Path], out: str | Path) -> int:
    """Merge datasets of the same object into a new dataset ``out``; returns its size.

    Each image is verified (size, CRC-32, decodes) and hard-linked or copied by
    :meth:`Dataset.place_image`; the new dataset is written in a temporary folder and
    renamed onto ``out`` when complete (:func:`edge.files.atomic_dir`), so ``out`` holds
    a whole dataset or nothing (a refused image or a full disk leaves nothing)."""
    if len(sources) < 2:
        raise ConfigError("dataset merge needs at least two datasets")
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ConfigError(f"--out {out} is not a folder; choose a new folder")
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out} is not empty; choose a new folder")
    sets = [Dataset.open(s) for s in sources]
    first = sets[0]
    for ds in sets[1:]:
        for what, a, b in (
            ("object id", first.object_id, ds.object_id),
            ("pose unit", first.pose_unit, ds.pose_unit),
            ("intrinsics", first.manifest.get("intrinsics"), ds.manifest.get("intrinsics")),
            ("rig", first.manifest.get("rig"), ds.manifest.get("rig")),
            ("object calibration", first.object_calibration, ds.object_calibration),
        ):
            if a != b:
                raise ConfigError(
                    f"cannot merge {ds.root} into {first.root}: different {what} "
                    f"({_short(a)} vs {_short(b)})"
                )
    with atomic_dir(out) as tmp:
        n = _merge_into(sets, tmp)
    return n


def _merge_into(sets: Sequence[Dataset], out: Path) -> int:
    """Write the merged dataset of ``sets`` into the (temporary) folder ``out``."""
    first = sets[0]
    lines = []
    sessions: list[dict[str, Any]] = []
    n = 0
    for ds in sets:
        scan = read_journal(ds.root / JOURNAL_NAME)
        by_index = {o.get("index"): o for o in scan.objects}
        for pos, rec in enumerate(ds):
            obj = dict(by_index[rec.index])
            ext = Path(rec.image).suffix
            fmt = "png" if ext == ".png" else "jpeg"
            name = image_name(n, fmt)
            ds.place_image(pos, out / name)
            obj["merged_from"] = {"dataset": str(ds.root.resolve()), "index": rec.index}
            obj["index"] = n
            obj["image"] = name
            lines.append(json.dumps(obj, allow_nan=False) + "\n")
            n += 1
        for s in ds.sessions:
            sessions.append({**s, "merged_from": str(ds.root.resolve())})
    manifest = json.loads(json.dumps(first.manifest))
    manifest["sessions"] = sessions
    manifest["flags"] = {}
    manifest["merged_from"] = [
        {
            "dataset": str(ds.root.resolve()),
            "samples": len(ds),
            "journal_sha256": _sha256(ds.root, JOURNAL_NAME),
        }
        for ds in sets
    ]
    write_bytes_atomic(out / JOURNAL_NAME, "".join(lines).encode(), fsync=False)
    write_manifest(out, manifest, fsync=False)
    return n


def _short(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, str) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."
