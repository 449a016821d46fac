"""The new-object run's state file: which stage is pending, running or done, how long each
took, what each left behind — written atomically, so a run stopped at any moment (Ctrl-C,
``kill -9``, a power cut) leaves a state it can resume from.

``WORK/state.json`` (format ``watchpose-new-object-state/1``)::

    {"format": …, "object_id": "pump-42", "settings": {…}, "created_unix_s": …,
     "stages": {"calibrate": {"status": "done", "attempts": 1, "seconds": 4.1,
                              "interrupted_seconds": 0.0, "started_unix_s": …,
                              "heartbeat_unix_s": …, "outputs": {…}}, …}}

A stage is ``pending`` → ``running`` → ``done`` (or ``skipped``, with a ``note``). While it
runs, a heartbeat thread rewrites ``heartbeat_unix_s`` every :data:`HEARTBEAT_S`
seconds; a stage found ``running`` when the run starts was interrupted: the time from its
start to its last heartbeat is added to ``interrupted_seconds`` and it runs again
(``attempts`` + 1). ``seconds`` is the successful attempt's wall time;
:meth:`StageState.total_seconds` adds the interrupted attempts' time to it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from edge.errors import ConfigError, InputError
from edge.files import read_json, write_json_atomic

FORMAT = "watchpose-new-object-state/1"
STATE_NAME = "state.json"
HEARTBEAT_S = 2.0
STATUSES = ("pending", "running", "done", "skipped")


@dataclass
class StageState:
    """One stage's record (times in seconds, Unix times in seconds since the epoch)."""

    status: str = "pending"
    attempts: int = 0
    seconds: float = 0.0
    interrupted_seconds: float = 0.0
    started_unix_s: float | None = None
    heartbeat_unix_s: float | None = None
    outputs: dict[str, Any] = field(default_factory=dict)
    note: str = ""

    @property
    def total_seconds(self) -> float:
        """Wall time spent on the stage, interrupted attempts included."""
        return self.seconds + self.interrupted_seconds


class RunState:
    """The state file of one run (see the module doc). Thread-safe: the heartbeat thread
    and the stage runner both write through :meth:`save`."""

    def __init__(self, path: Path, object_id: str, stages: Sequence[str],
                 settings: dict[str, Any]) -> None:  # fmt: skip
        self.path = Path(path)
        self.object_id = object_id
        self.settings = dict(settings)
        self.created_unix_s = time.time()
        self.stages: dict[str, StageState] = {name: StageState() for name in stages}
        self._lock = threading.Lock()

    # -- file --------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "object_id": self.object_id,
            "settings": self.settings,
            "created_unix_s": self.created_unix_s,
            "stages": {k: asdict(v) for k, v in self.stages.items()},
        }

    def save(self) -> None:
        with self._lock:
            write_json_atomic(self.path, self.to_dict())

    @classmethod
    def open(cls, work: Path, object_id: str, stages: Sequence[str],
             settings: dict[str, Any]) -> RunState:  # fmt: skip
        """The run in ``work``: a new state, or the one on disk when it is for the same
        object and settings (:class:`ConfigError` naming the first difference otherwise)."""
        path = Path(work) / STATE_NAME
        state = cls(path, object_id, stages, settings)
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            state.save()
            return state
        raw = read_json(path, "new-object state", InputError)
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise InputError(f"new-object state {path}: not a {FORMAT} file")
        if raw.get("object_id") != object_id:
            raise ConfigError(
                f"{work} holds the run of object {raw.get('object_id')!r}, not {object_id!r}; "
                "give another --work folder"
            )
        old = raw.get("settings") or {}
        for key in sorted(set(old) | set(settings)):
            if old.get(key) != settings.get(key):
                raise ConfigError(
                    f"{work}: this run was started with {key} = {old.get(key)!r}, now "
                    f"{settings.get(key)!r}; rerun with the same settings to resume, or "
                    "--restart to start over"
                )
        state.created_unix_s = float(raw.get("created_unix_s") or state.created_unix_s)
        for name, rec in (raw.get("stages") or {}).items():
            if name in state.stages and isinstance(rec, dict):
                known = {k: v for k, v in rec.items() if k in StageState.__dataclass_fields__}
                state.stages[name] = StageState(**known)
        return state

    # -- stages ------------------------------------------------------------------------

    def is_finished(self, name: str) -> bool:
        return self.stages[name].status in ("done", "skipped")

    def skip(self, name: str, note: str) -> None:
        st = self.stages[name]
        st.status, st.note = "skipped", note
        self.save()

    @contextmanager
    def running(self, name: str) -> Iterator[StageState]:
        """Mark ``name`` running (counting an interrupted earlier attempt), heartbeat while
        the body runs, mark it done when the body returns. An exception leaves it
        ``running`` with its last heartbeat: the next run resumes it."""
        st = self.stages[name]
        if st.status == "running" and st.started_unix_s is not None:
            last = st.heartbeat_unix_s or st.started_unix_s
            st.interrupted_seconds += max(0.0, last - st.started_unix_s)
        st.status = "running"
        st.attempts += 1
        t0 = time.time()
        st.started_unix_s = st.heartbeat_unix_s = t0
        self.save()
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(HEARTBEAT_S):
                st.heartbeat_unix_s = time.time()
                self.save()

        thread = threading.Thread(target=beat, name=f"heartbeat-{name}", daemon=True)
        thread.start()
        try:
            yield st
        finally:
            stop.set()
            thread.join()
            st.heartbeat_unix_s = time.time()
            self.save()
        st.seconds = time.time() - t0
        st.status = "done"
        self.save()
