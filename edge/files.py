"""Reading and writing the project's files with one clear error naming the file, and the
one atomic-write / out-of-space helper every command that writes goes through.

Writing: every output is written under a temporary name in its own folder
(:data:`TEMP_PREFIX` + name) and renamed into place when complete, so a reader — or a
rerun after ``kill -9`` — sees the old file or the new one, never half of one. Any
``OSError`` while writing (a full disk above all) removes the temporary and raises one
:class:`WriteError` naming the path, the free space and the space the write needed (the
CLI prints it as one line, exit code 1); what was written before stays as it was.

* :func:`write_bytes_atomic`, :func:`write_text_atomic`, :func:`write_json_atomic`,
  :func:`write_npz_atomic` — one file in one call;
* :func:`atomic_file` — a context manager yielding a binary file object on the temporary
  (for ``tarfile``, ``numpy`` …), renamed on a clean exit;
* :func:`atomic_dir` — a context manager yielding a temporary folder beside the target,
  renamed onto it (a missing or empty folder) on a clean exit: a many-file output
  (an export, a merged dataset, a map) appears whole or not at all;
* :func:`staged_files` — a context manager yielding a temporary folder inside an
  existing output folder whose files replace their namesakes there as one unit, the file
  that marks completion (a model card) removed first and moved in last;
* :func:`append_bytes` — one ``write(2)`` at the end of a journal, cut back on failure;
* :func:`writing` — turns an ``OSError`` raised by other code writing ``path`` into a
  :class:`WriteError`.

Reading a folder that came from someone else (a dataset, a sim render): :func:`read_inside`
and :func:`stat_inside` follow no symbolic link, open no device or FIFO and reach nothing
outside the folder — each refusal is one :class:`edge.errors.InputError`.

Every byte goes through :func:`_write` — the one seam a test replaces to simulate a full
disk (``monkeypatch.setattr(edge.files, "_write", raise_enospc)``).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from edge.errors import ConfigError, InputError, WatchPoseError

# Temporary files and folders start with this prefix; readers ignore them and a rerun
# deletes stale ones (the dataset format shares it: edge.dataset.format.TEMP_PREFIX).
TEMP_PREFIX = ".tmp-"
# Inside a temporary folder of atomic_dir: proves the folder is ours, so a rerun may
# delete what a killed run left (nothing else named .tmp-* is ever removed).
PARTIAL_MARK = ".watchpose-partial"
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
_MB = 1024 * 1024


class WriteError(WatchPoseError):
    """Writing an output failed (full disk, write error). The CLI exits with code 1; the
    temporary files are gone and earlier outputs are intact."""


def _write(fh: io.FileIO, data: bytes | memoryview) -> int:
    """Write ``data`` to the raw file ``fh`` (the one seam every byte written passes)."""
    return io.FileIO.write(fh, data) or 0


class _RawFile(io.FileIO):
    """A raw file whose writes go through :func:`_write` (looked up at call time);
    ``attempted`` counts the bytes asked for (what a failed write needed)."""

    attempted = 0

    def write(self, data: Any) -> int:
        self.attempted += len(data)
        return _write(self, data)


def free_bytes(path: str | Path) -> int | None:
    """Free space of the file system holding ``path`` (or its nearest existing folder)."""
    p = Path(path).absolute()
    for candidate in (p, *p.parents):
        try:
            return shutil.disk_usage(candidate).free
        except OSError:
            continue
    return None


def _amount(n: int) -> str:
    """Bytes for a person: ``12.3 MB``, ``4.0 kB`` below 0.1 MB, ``9 bytes`` below 1 kB."""
    if n < 1024:
        return f"{n} bytes"
    return f"{n / _MB:.1f} MB" if n >= _MB / 10 else f"{n / 1024:.1f} kB"


def write_failure(path: str | Path, exc: OSError, need: int | None = None) -> WriteError:
    """The :class:`WriteError` for ``exc`` raised while writing ``path`` (``need`` bytes):
    ``disk full: cannot write P (0.2 MB free, 1.5 MB needed)``."""
    free = free_bytes(path)
    room = "free space unknown" if free is None else f"{_amount(free)} free"
    if need is not None:
        room += f", {_amount(need)} needed"
    if exc.errno in _DISK_FULL:
        return WriteError(f"disk full: cannot write {path} ({room})")
    return WriteError(f"cannot write {path}: {exc.strerror or exc} ({room})")


@contextlib.contextmanager
def writing(path: str | Path, need: int | None = None) -> Iterator[None]:
    """Inside the block an ``OSError`` becomes one :class:`WriteError` naming ``path``."""
    try:
        yield
    except OSError as exc:
        raise write_failure(path, exc, need) from exc


def temp_path(path: str | Path) -> Path:
    """The temporary name of ``path``: the same folder, :data:`TEMP_PREFIX` + its name."""
    path = Path(path)
    return path.with_name(f"{TEMP_PREFIX}{path.name}")


def _open_new(path: Path) -> _RawFile:
    """``path`` created afresh for writing; a stale file (or a planted symlink) at that
    name is removed first and never followed."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    # "xb": O_CREAT | O_EXCL; the opener adds O_NOFOLLOW. The file's name stays the path
    # (a test's _write can tell which file is being written)
    return _RawFile(path, "xb", opener=_nofollow)


def _nofollow(path: str, flags: int) -> int:
    return os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # some file systems refuse fsync on folders
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_file(
    path: str | Path, need: int | None = None, fsync: bool = True
) -> Iterator[BinaryIO]:
    """A buffered binary file on ``path``'s temporary name; on a clean exit it is flushed,
    fsync'd and renamed to ``path``. On any error (or exception in the block) the
    temporary is removed; an ``OSError`` is raised as one :class:`WriteError`."""
    path = Path(path)
    tmp = temp_path(path)
    done = False
    raw: _RawFile | None = None
    try:
        raw = _open_new(tmp)
        with io.BufferedWriter(raw, 1 << 20) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(raw.fileno())
        os.replace(tmp, path)
        done = True
        if fsync:
            _fsync_dir(path.parent)
    except OSError as exc:
        written = raw.attempted if raw is not None else 0
        raise write_failure(path, exc, need if need is not None else written) from exc
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def write_bytes_atomic(path: str | Path, data: bytes, fsync: bool = True) -> Path:
    """``path`` ← ``data`` (temporary name, fsync, rename); :class:`WriteError` on failure.
    ``fsync=False`` inside a folder of :func:`atomic_dir`, which syncs it as a whole."""
    with atomic_file(path, need=len(data), fsync=fsync) as fh:
        fh.write(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str, fsync: bool = True) -> Path:
    """``path`` ← ``text`` as UTF-8, atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"), fsync)


def write_npz_atomic(path: str | Path, compressed: bool = True, **arrays: Any) -> Path:
    """``path`` ← a NumPy ``.npz`` of ``arrays``, atomically. ``path`` should end in
    ``.npz`` (NumPy does not add it to a file object)."""
    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return write_bytes_atomic(path, buf.getvalue())


def append_bytes(path: str | Path, data: bytes, fsync: bool = False) -> None:
    """Append ``data`` to ``path`` with one ``write(2)`` (a kill leaves the line whole or
    torn, never mixed); on failure the file is cut back to its old length and one
    :class:`WriteError` raised."""
    path = Path(path)
    raw = _RawFile(path, "ab", opener=_nofollow)
    with raw:
        fd = raw.fileno()
        size = os.fstat(fd).st_size
        try:
            written = _write(raw, data)
            if written != len(data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            if fsync:
                os.fsync(fd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, size)
            raise write_failure(path, exc, len(data)) from exc


def remove_tree(path: str | Path) -> None:
    """Remove a folder this module created (a temporary of :func:`atomic_dir`)."""
    shutil.rmtree(path, ignore_errors=True)


def _fsync_tree(folder: Path) -> None:
    """fsync every file and folder under ``folder`` (before it is renamed into place, so
    that a power cut after the rename cannot leave empty files in it)."""
    for dirpath, _dirs, names in os.walk(folder):
        for name in names:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_dir(Path(dirpath))


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """A fresh temporary folder beside ``path`` (``TEMP_PREFIX`` + name, marked as ours);
    on a clean exit it is renamed onto ``path``, which must be missing or an empty folder.
    On an exception it is removed (an ``OSError`` becomes one :class:`WriteError`). A
    temporary left by a killed run is deleted first, so a rerun starts cleanly; a
    ``.tmp-`` folder without the mark is not ours and is refused, never deleted."""
    path = Path(path)
    tmp = temp_path(path)
    if tmp.is_symlink() or (tmp.exists() and not (tmp / PARTIAL_MARK).is_file()):
        raise ConfigError(f"{tmp} exists and was not left by watchpose; remove it first")
    remove_tree(tmp)
    done = False
    try:
        with writing(tmp):
            tmp.mkdir(parents=True)
            (tmp / PARTIAL_MARK).touch()
        yield tmp
        with writing(path):
            (tmp / PARTIAL_MARK).unlink()
            _fsync_tree(tmp)
            if path.is_dir() and not path.is_symlink():
                path.rmdir()  # must be empty (OSError otherwise): never replace outputs
            os.rename(tmp, path)
            done = True
            _fsync_dir(path.parent)
    finally:
        if not done:
            remove_tree(tmp)


def read_json(path: str | Path, what: str, error: type[WatchPoseError] = ConfigError) -> Any:
    """Parse ``path`` as JSON; an unreadable file or bad JSON raises ``error`` as
    ``"<what> <path>: cannot read: …"`` or ``"<what> <path>: not valid JSON: …"``."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise error(f"{what} {path}: cannot read: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{what} {path}: not valid JSON: {exc}") from exc


def check_writable(path: str | Path, what: str) -> None:
    """Fail early (before a session runs) when ``path`` could not be written: its folder
    does not exist or is not a folder, or ``path`` is a folder."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path}: is a folder, expected a file name")
    folder = path.parent
    if not folder.is_dir():
        raise ConfigError(f"{what} {path}: no folder {folder}")


def check_creatable(path: str | Path, what: str, folder: bool = False) -> None:
    """Like :func:`check_writable` for a file (or with ``folder`` a folder) whose missing
    folders will be created: the nearest existing path above it must be a folder."""
    path = Path(path)
    if not folder and path.is_dir():
        raise ConfigError(f"{what} {path}: is a folder, expected a file name")
    if folder and path.exists() and not path.is_dir():
        raise ConfigError(f"{what} {path}: is a file, expected a folder")
    above = next(p for p in path.absolute().parents if p.exists())
    if not above.is_dir():
        raise ConfigError(f"{what} {path}: cannot create it, {above} is a file")


def write_json(path: str | Path, data: Any, what: str, default: Callable[[Any], Any] = str) -> None:
    """``data`` as indented JSON ending in a newline (``default`` turns what JSON does not
    know into something it does), written atomically; a write failure raises one
    :class:`WriteError` naming ``what`` and the file."""
    text = json.dumps(data, indent=2, default=default) + "\n"
    try:
        write_text_atomic(path, text)
    except WriteError as exc:
        raise WriteError(f"{what}: {exc}") from exc


def write_json_atomic(path: str | Path, data: Any) -> None:
    """``path`` ← ``data`` as JSON (no NaN) through a temporary file, fsync, rename: a
    reader (or a run killed with ``kill -9`` mid-write) sees the old file or the new one,
    never half of one."""
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


@contextlib.contextmanager
def staged_files(folder: str | Path, last: str) -> Iterator[Path]:
    """A temporary folder inside ``folder`` for a group of files that belong together (a
    model and its card, a map and its card); on a clean exit ``folder/last`` is removed,
    every other file of the stage replaces its namesake in ``folder``, then ``last`` is
    moved in. So ``last`` is there only beside the files it describes: a kill at any
    moment leaves the old group, or files without ``last`` (never a card beside another
    model). On an exception the stage is removed and ``folder`` is unchanged; an
    ``OSError`` becomes one :class:`WriteError`."""
    folder = Path(folder)
    stage = folder / f"{TEMP_PREFIX}stage-{last}"
    with writing(stage):
        folder.mkdir(parents=True, exist_ok=True)
        remove_tree(stage)
        stage.mkdir()
    try:
        yield stage
        if not (stage / last).is_file():
            raise ValueError(f"staged_files: {last} was not written into {stage}")
        with writing(folder / last):
            _fsync_tree(stage)
            with contextlib.suppress(FileNotFoundError):
                os.unlink(folder / last)
            _fsync_dir(folder)
            for name in sorted(os.listdir(stage)):
                if name != last:
                    os.replace(stage / name, folder / name)
            os.replace(stage / last, folder / last)
            _fsync_dir(folder)
    finally:
        remove_tree(stage)


# -- reading inside a folder ----------------------------------------------------------

_KINDS = {
    stat.S_IFLNK: "a symbolic link",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a folder",
}


def _parts(rel: str) -> list[str]:
    """The components of a relative ``/``-separated path that stays inside its folder;
    ``ValueError`` for an absolute path, ``..``, ``.``, empty parts, backslashes or NUL."""
    if not isinstance(rel, str) or not rel or rel.startswith("/") or "\\" in rel or "\0" in rel:
        raise ValueError("not a relative path inside the folder")
    parts = rel.split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise ValueError("not a relative path inside the folder")
    return parts


def _refuse(root: Path, rel: str, why: str) -> InputError:
    return InputError(
        f"{root / rel if isinstance(rel, str) else root}: {why}; files of a "
        "dataset must be regular files inside its folder"
    )


def _open_parent(root: Path, rel: str, parts: list[str]) -> int | None:
    """A descriptor of the folder holding ``parts[-1]``, reached from ``root`` without
    following a link; ``None`` when some folder on the way does not exist."""
    try:
        dirfd = os.open(root, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except (FileNotFoundError, NotADirectoryError):
        return None
    for k, part in enumerate(parts[:-1]):
        try:
            st = os.lstat(part, dir_fd=dirfd)
            if not stat.S_ISDIR(st.st_mode):
                kind = _KINDS.get(stat.S_IFMT(st.st_mode), "not a folder")
                raise _refuse(root, rel, f"{'/'.join(parts[: k + 1])} is {kind}")
            nxt = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC,
                          dir_fd=dirfd)  # fmt: skip
        except (FileNotFoundError, NotADirectoryError):
            os.close(dirfd)
            return None
        except BaseException:
            os.close(dirfd)
            raise
        os.close(dirfd)
        dirfd = nxt
    return dirfd


def _parent_of(root: Path, rel: str) -> tuple[list[str], int | None]:
    """``rel``'s components (one refusal when it leaves ``root``) and a descriptor of the
    folder holding its last one (:func:`_open_parent`; ``None`` when missing)."""
    try:
        parts = _parts(rel)
    except ValueError as exc:
        raise _refuse(root, str(rel), f"{rel!r} is {exc}") from None
    return parts, _open_parent(root, rel, parts)


def _checked(root: Path, rel: str, dirfd: int, name: str) -> os.stat_result | None:
    try:
        st = os.lstat(name, dir_fd=dirfd)
    except FileNotFoundError:
        return None
    if not stat.S_ISREG(st.st_mode):
        kind = _KINDS.get(stat.S_IFMT(st.st_mode), "not a regular file")
        raise _refuse(root, rel, f"{rel} is {kind}")
    return st


def stat_inside(root: str | Path, rel: str) -> os.stat_result | None:
    """``lstat`` of ``root/rel`` without following any link on the way; ``None`` when it
    does not exist. :class:`InputError` when ``rel`` leaves ``root`` (absolute, ``..``),
    passes a symbolic link, or is not a regular file (a link, device, FIFO, socket or
    folder). A hard link is a regular file like any other (its bytes are checked by the
    caller: a dataset's journal has each image's size and CRC)."""
    root = Path(root)
    parts, dirfd = _parent_of(root, rel)
    if dirfd is None:
        return None
    try:
        return _checked(root, rel, dirfd, parts[-1])
    finally:
        os.close(dirfd)


def read_inside(root: str | Path, rel: str) -> tuple[bytes, os.stat_result]:
    """The bytes of the regular file ``root/rel`` and its ``stat``, read without
    following a link (see :func:`stat_inside`); :class:`InputError` when it is missing,
    unsafe or unreadable (one line naming it)."""
    root = Path(root)
    parts, dirfd = _parent_of(root, rel)
    if dirfd is None:
        raise InputError(f"{root / rel}: no such file")
    try:
        st = _checked(root, rel, dirfd, parts[-1])
        if st is None:
            raise InputError(f"{root / rel}: no such file")
        flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
        fd = os.open(parts[-1], flags, dir_fd=dirfd)
        with open(fd, "rb", closefd=True) as fh:
            now = os.fstat(fh.fileno())
            if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino) or not stat.S_ISREG(now.st_mode):
                raise _refuse(root, rel, f"{rel} changed while it was opened")
            return fh.read(), now
    except OSError as exc:
        raise InputError(f"{root / rel}: cannot read: {exc.strerror or exc}") from exc
    finally:
        os.close(dirfd)


def irregular_entries(root: str | Path) -> list[str]:
    """Every entry under ``root`` that is not a regular file or a folder — symbolic links
    (to files or folders, never followed), devices, FIFOs, sockets — as
    ``"REL is a symbolic link"`` lines (what ``dataset check`` reports and what
    ``dataset pack`` refuses)."""
    root = Path(root)
    out = []
    for dirpath, dirnames, filenames in os.walk(root):  # never follows links
        dirnames.sort()
        for name in sorted(dirnames + filenames):
            full = Path(dirpath) / name
            try:
                mode = os.lstat(full).st_mode
            except FileNotFoundError:
                continue
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                kind = _KINDS.get(stat.S_IFMT(mode), "not a regular file")
                out.append(f"{full.relative_to(root).as_posix()} is {kind}")
    return out
