"""The batch engine: post-process a whole dataset into a new dataset folder, on all cores
(``local``) or over a Ray cluster (``ray``), resumable and idempotent.

Who does what. The driver (this process) reads each source image's bytes (checking size
and CRC-32), hands ``(position, journal object, bytes)`` to a worker, and writes what
comes back. Workers only compute (:func:`edge.postprocess.pipeline.process_sample`), so a
Ray cluster needs no shared file system. The output folder::

    OUT/manifest.json          the source's manifest + "postprocess": source, settings,
                               counts, bytes written, runs (written first, then at the end)
    OUT/images/NNNNNN.jpg      outputs; index = source position × slots + slot
    OUT/.postprocess/done.jsonl  progress: one line per finished source sample with its
                               output journal objects (appended after its images exist)
    OUT/samples.jsonl          the journal, sorted by index, written when all are done

Resume and idempotence: a run reads ``done.jsonl`` (a torn last line from a kill is cut
off), skips the samples it lists and does the rest; a run with nothing left rewrites the
same journal. A folder that holds another dataset (different source or settings, or not
a post-processing output) is refused. Images are replaced atomically (temp file +
rename), so a kill leaves at most temp files, which the next run removes.

Identical results: tasks are pure and the journal is sorted, so ``samples.jsonl`` and
every image are byte-identical whatever the engine, the worker count or the order in
which tasks finish; only ``manifest.json``'s ``postprocess.runs`` differs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edge.dataset import (
    IMAGES_DIR,
    JOURNAL_NAME,
    MANIFEST_NAME,
    TEMP_PREFIX,
    Dataset,
    read_journal,
)
from edge.errors import ConfigError, InputError
from edge.files import append_bytes, write_bytes_atomic, writing
from edge.postprocess.pipeline import Context, PostprocessSettings, TaskResult, process_sample

log = logging.getLogger("watchpose.postprocess")

PROGRESS_DIR = ".postprocess"
PROGRESS_NAME = "done.jsonl"
ENGINES = ("local", "ray")

Task = tuple[int, dict[str, Any], bytes]


@dataclass
class RunReport:
    """What one run did: samples done now and before, outputs, bytes written, seconds."""

    out: Path
    total: int
    done_before: int
    done_now: int
    outputs: int
    bytes_written: int
    seconds: float
    engine: str
    workers: int

    @property
    def images_per_s(self) -> float:
        return self.done_now / self.seconds if self.seconds > 0 else 0.0

    def line(self) -> str:
        return (
            f"{self.out}: {self.done_now} sample(s) post-processed now, {self.done_before} "
            f"before, {self.total} in all; {self.outputs} image(s) in the dataset; "
            f"{self.bytes_written / 1e6:.1f} MB written in {self.seconds:.1f} s "
            f"({self.images_per_s:.2f} samples/s, {self.engine}, {self.workers} worker(s))"
        )


def source_digest(ds: Dataset) -> str:
    """SHA-256 of the source's journal bytes (what a resumed run must be fed again)."""
    journal = ds.root / ds.manifest.get("journal", JOURNAL_NAME)
    try:
        return hashlib.sha256(journal.read_bytes()).hexdigest()
    except OSError as exc:
        raise InputError(f"{journal}: cannot read the journal: {exc.strerror}") from exc


# -- workers ------------------------------------------------------------------------------

_CTX: Context | None = None


def _init_worker(ctx: Context) -> None:
    global _CTX
    import cv2

    cv2.setNumThreads(1)  # one task per core; OpenCV's own threads would oversubscribe
    _CTX = ctx


def _init_pool_worker(ctx: Context) -> None:
    """A pool worker: :func:`_init_worker`, and gone as soon as the run that owns it.

    A run killed with SIGKILL cannot stop its pool. A worker busy with a task then dies
    quietly of SIGPIPE on writing its result (Python ignores SIGPIPE; restored here) instead
    of printing a ``BrokenPipeError`` traceback on the user's terminal; an idle one, blocked
    on a task queue whose write end it holds itself, would wait for ever: a watchdog thread
    ends it when the owner's sentinel (a pipe multiprocessing keeps open in the owner)
    closes. The run's files are safe either way: a sample counts only once the driver has
    journalled it."""
    _init_worker(ctx)
    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    threading.Thread(target=_exit_with_owner, daemon=True).start()


def _exit_with_owner() -> None:
    """End this process (no clean-up: the owner is gone) once the process that started
    it has exited."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    owner = mp.parent_process()
    if owner is not None:
        wait([owner.sentinel])
        os._exit(1)


def _run_task(task: Task) -> TaskResult:
    assert _CTX is not None
    return process_sample(_CTX, *task)


def run_serial(ctx: Context, tasks: Iterable[Task], workers: int) -> Iterator[TaskResult]:
    """In this process, one after another (``workers == 1``; the baseline)."""
    _init_worker(ctx)
    for task in tasks:
        yield _run_task(task)


def run_local(ctx: Context, tasks: Iterable[Task], workers: int) -> Iterator[TaskResult]:
    """A process pool of ``workers`` (results in the order they finish)."""
    if workers <= 1:
        yield from run_serial(ctx, tasks, workers)
        return
    import multiprocessing as mp

    # forkserver (spawn where there is none): a forked child of a process whose OpenCV or
    # tqdm threads already ran can deadlock on their locks (seen here with fork)
    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    with mp.get_context(method).Pool(
        workers, initializer=_init_pool_worker, initargs=(ctx,)
    ) as pool:
        yield from pool.imap_unordered(_run_task, tasks, chunksize=1)


def run_ray(
    ctx: Context, tasks: Iterable[Task], workers: int, address: str | None = None
) -> Iterator[TaskResult]:
    """Ray tasks (one CPU each) on the cluster at ``address`` (``None``: a local Ray
    started here with ``workers`` CPUs; ``"auto"``: the cluster this machine belongs
    to), at most ``2 × workers`` in flight."""
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--engine ray needs Ray: pip install -e '.[ray]'") from exc
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=max(1, workers), **kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_ray_task)
        ctx_ref = ray.put(ctx)
        window = max(2, 2 * workers)
        pending: list[Any] = []
        for task in tasks:
            pending.append(remote.remote(ctx_ref, task))
            if len(pending) >= window:
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


def _ray_task(ctx: Context, task: Task) -> TaskResult:
    _init_worker(ctx)
    return _run_task(task)


# -- the driver ---------------------------------------------------------------------------


class Output:
    """The output folder: checks, progress journal, atomic writes."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = root
        self.manifest = manifest
        self.images = root / IMAGES_DIR
        self.progress = root / PROGRESS_DIR / PROGRESS_NAME
        self.bytes_written = 0

    def write_atomic(self, rel: str, data: bytes, count: bool = True) -> None:
        """``rel`` ← ``data`` (temp file + rename, :func:`edge.files.write_bytes_atomic`:
        a full disk is one :class:`edge.files.WriteError`, the temp file removed);
        ``count`` adds it to the bytes written. Not fsync'd (a kill, not a power cut, is
        what resumption is for; the journal is written last)."""
        write_bytes_atomic(self.root / rel, data, fsync=False)
        if count:
            self.bytes_written += len(data)

    def write_manifest(self) -> None:
        """The manifest (a few kB, not counted in the bytes written: images and journals are)."""
        data = (json.dumps(self.manifest, indent=2, allow_nan=False) + "\n").encode()
        self.write_atomic(MANIFEST_NAME, data, count=False)

    def done(self) -> dict[int, list[dict[str, Any]]]:
        """Finished source positions → their journal objects; cuts a torn last line."""
        scan = read_journal(self.progress)
        if scan.torn_tail:
            log.warning("%s: torn last progress line cut off (a run was killed)", self.progress)
            with open(self.progress, "r+b") as fh:
                fh.truncate(scan.good_bytes)
        return {int(o["position"]): o["records"] for o in scan.objects if "position" in o}

    def append_done(self, position: int, records: list[dict[str, Any]]) -> None:
        line = json.dumps({"position": position, "records": records}, allow_nan=False) + "\n"
        data = line.encode()
        append_bytes(self.progress, data)  # one write: a kill leaves it whole or torn
        self.bytes_written += len(data)

    def remove_temp_files(self) -> None:
        for folder in (self.root, self.images):
            if folder.is_dir():
                for entry in os.listdir(folder):
                    if entry.startswith(TEMP_PREFIX):
                        with contextlib.suppress(FileNotFoundError):
                            os.unlink(folder / entry)


def prepare_output(out: Path, ds: Dataset, settings: PostprocessSettings) -> Output:
    """Create ``out`` or check it is this run's (same source journal and settings)."""
    out = Path(out)
    if out.resolve() == ds.root.resolve():
        raise ConfigError(f"--out {out} is the source dataset; post-processing never touches it")
    src = source_digest(ds)
    identity = {"source_journal_sha256": src, "settings_sha256": settings.digest()}
    manifest_path = out / MANIFEST_NAME
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(
                f"--out {out}: unreadable manifest ({exc}); choose another folder"
            ) from exc
        pp = old.get("postprocess") if isinstance(old, dict) else None
        if not isinstance(pp, dict) or pp.get("identity") != identity:
            what = (
                "another dataset"
                if not isinstance(pp, dict)
                else ("the post-processing of another source or with other settings")
            )
            raise ConfigError(f"--out {out} holds {what}; choose another folder")
        output = Output(out, old)
    elif out.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out} is not empty and holds no dataset; choose another folder")
    else:
        with writing(out):
            (out / IMAGES_DIR).mkdir(parents=True, exist_ok=True)
        manifest = json.loads(json.dumps(ds.manifest))
        manifest["journal"] = JOURNAL_NAME
        manifest["images_dir"] = IMAGES_DIR
        manifest["image"] = (
            {"format": "jpeg", "lossless": False, "jpeg_quality": settings.jpeg_quality}
            if settings.image_format == "jpeg"
            else {"format": "png", "lossless": True, "png_compression": 1}
        )
        manifest["postprocess"] = {
            "identity": identity,
            "source": {
                "path": str(ds.root.resolve()),
                "samples": len(ds),
                "object_id": ds.object_id,
            },
            "settings": settings.to_dict(),
            "slots_per_sample": settings.slots,
            "index_rule": "output index = source position (0-based, in index order) x "
            "slots_per_sample + slot; slot 0 = inpainted original, slot 1 + i*zooms + j = "
            "rotation i, zoom j; empty slots leave gaps",
            "complete": False,
            "runs": [],
        }
        output = Output(out, manifest)
        output.write_manifest()
    with writing(out):
        (out / IMAGES_DIR).mkdir(parents=True, exist_ok=True)
        (out / PROGRESS_DIR).mkdir(exist_ok=True)
    output.remove_temp_files()
    return output


def postprocess(
    source: str | Path,
    out: str | Path,
    settings: PostprocessSettings,
    *,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    limit: int | None = None,
    on_result: Callable[[TaskResult], None] | None = None,
) -> RunReport:
    """Post-process ``source`` into ``out`` (see the module doc). ``workers`` defaults to
    every core; ``limit`` stops after that many samples this run (for tests of
    resumption); ``on_result`` is called after each sample is durable."""
    if engine not in ENGINES:
        raise ConfigError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    t0 = time.perf_counter()
    ds = Dataset.open(source)
    if not len(ds):
        raise InputError(f"{source}: the dataset holds no samples")
    ctx = Context(settings, ds.manifest)
    ctx.intrinsics  # noqa: B018  (fail early, one line, on a manifest without them)
    ctx.rig  # noqa: B018
    output = prepare_output(Path(out), ds, settings)
    done = output.done()
    todo = [i for i in range(len(ds)) if i not in done]
    if limit is not None:
        todo = todo[:limit]
    n_workers = max(1, workers or os.cpu_count() or 1)

    scan = read_journal(ds.root / ds.manifest.get("journal", JOURNAL_NAME))
    objects = {o.get("index"): o for o in scan.objects}  # the later line wins, as in Dataset

    def tasks() -> Iterator[Task]:
        for i in todo:
            yield (i, objects[ds[i].index], ds.read_image_bytes(i))

    runner = {"local": run_local, "ray": run_ray}[engine]
    kwargs = {"address": address} if engine == "ray" else {}
    from tqdm import tqdm

    done_before = len(done)
    bar = tqdm(
        total=len(ds),
        initial=done_before,
        unit="sample",
        desc="postprocess",
        disable=not progress,
        smoothing=0.1,
    )
    done_now = 0
    try:
        for result in runner(ctx, tasks(), n_workers, **kwargs):
            for name, blob in result.files:
                output.write_atomic(name, blob)
            output.append_done(result.position, result.records)
            done[result.position] = result.records
            done_now += 1
            bar.update(1)
            bar.set_postfix_str(f"{output.bytes_written / 1e6:.0f} MB", refresh=False)
            if on_result is not None:
                on_result(result)
    finally:
        bar.close()
    complete = len(done) == len(ds)
    records = sorted((r for recs in done.values() for r in recs), key=lambda r: r["index"])
    if complete:
        journal = "".join(json.dumps(r, allow_nan=False) + "\n" for r in records).encode()
        output.write_atomic(JOURNAL_NAME, journal)
    seconds = time.perf_counter() - t0
    pp = output.manifest["postprocess"]
    pp["complete"] = complete
    pp["outputs"] = len(records)
    pp["runs"].append(
        {
            "engine": engine,
            "workers": n_workers,
            "address": address,
            "samples_done": done_now,
            "bytes_written": output.bytes_written,
            "seconds": round(seconds, 3),
            "finished_unix_s": time.time(),
        }
    )
    output.write_manifest()
    return RunReport(
        output.root,
        len(ds),
        done_before,
        done_now,
        len(records),
        output.bytes_written,
        seconds,
        engine,
        n_workers,
    )
