"""``watchpose new-object`` on the simulator at the goal settings, timed, with the machine's
load recorded beside it (the machine is shared: absolute times depend on it).

Runs the command in a child process exactly as a user would type it (fresh interpreter,
nothing cached), samples the load average every 15 s while it runs, and writes
``OUT/bench.json`` (command, wall time, load average min/median/max, CPU count) beside
the run's own ``report.json``/``report.md``::

    .venv/bin/python -m bench.bench_new_object --out runs/bench-new-object
    .venv/bin/python -m bench.bench_new_object --out /tmp/nob --reduced   # minutes, not half an hour

``--kill-during-training`` SIGKILLs the child once training has checkpointed its first
epoch, then runs the same command again, which must resume at training (the bench
prints the train stage's attempts and interrupted seconds). ``--reduced`` is a cheaper
configuration (fewer frames, augmentations, epochs, views) for a quick look; its times
are not the goal's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, cast

ROOT = Path(__file__).resolve().parents[1]
NAME = "bench-object"
# the main job's config and camera (1024×768): at 640×480 the 100 mm squares at 2 m are
# too small to tell their flip, so the 2 m shell never reaches the goal (new-object.md,
# runs 10–11); everything else the command's defaults
GOAL_SETTINGS = ["--config", "configs/demo.toml"]
REDUCED = ["--max-collect-frames", "400", "--postprocess-args", "--rotations=-10,10 --zooms 1",
           "--train-args", "--epochs 6", "--heldout-views", "60", "--live-frames", "30"]  # fmt: skip


class LoadSampler:
    """The 1-minute load average every ``period_s`` on a background thread."""

    def __init__(self, period_s: float = 15.0) -> None:
        self.samples: list[float] = [os.getloadavg()[0]]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)
        self._thread.start()

    def _run(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            self.samples.append(os.getloadavg()[0])

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join()
        s = self.samples
        return {"min": min(s), "median": statistics.median(s), "max": max(s), "n": len(s)}


def _state(work: Path) -> dict[str, Any]:
    try:
        return cast("dict[str, Any]", json.loads((work / "state.json").read_text()))
    except (OSError, ValueError):
        return {}


def _terminated(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def run_child(argv: list[str], kill_in_training: bool, work: Path) -> int:
    """Run ``watchpose`` with ``argv``; a SIGTERM or Ctrl-C to the bench stops the child
    too (it would otherwise go on writing into ``--out``, which the next run clears)."""
    signal.signal(signal.SIGTERM, _terminated)
    proc = subprocess.Popen([sys.executable, "-m", "edge.cli", *argv], cwd=ROOT)
    try:
        if kill_in_training:
            while proc.poll() is None:
                st = _state(work).get("stages", {}).get("train", {})
                if st.get("status") == "running" and (work / "model" / "checkpoint.pt").exists():
                    print("bench: SIGKILL during training", flush=True)
                    proc.send_signal(signal.SIGKILL)
                    break
                time.sleep(0.5)
        return proc.wait()
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/bench-new-object"))
    p.add_argument("--reduced", action="store_true", help="the cheap configuration")
    p.add_argument("--kill-during-training", action="store_true")
    p.add_argument("--keep", action="store_true", help="resume the run in --out if there is one")
    p.add_argument("extra", nargs="*", help="more new-object flags (after --)")
    args = p.parse_args(argv)
    out = args.out.resolve()
    work = out / "work"
    if out.exists() and not args.keep:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    cmd = ["new-object", NAME, "--work", str(work), "--registry", str(out / "registry"),
           *GOAL_SETTINGS, *(REDUCED if args.reduced else []), *args.extra]  # fmt: skip
    print("bench: watchpose " + " ".join(cmd), flush=True)
    load = LoadSampler()
    t0 = time.monotonic()
    rc = run_child(cmd, args.kill_during_training, work)
    killed = args.kill_during_training and rc == -signal.SIGKILL
    if killed:
        rc = run_child(cmd, False, work)
    wall = time.monotonic() - t0
    loads = load.stop()
    state = _state(work)
    bench = {
        "command": "watchpose " + " ".join(cmd),
        "configuration": "reduced" if args.reduced else "goal",
        "exit_code": rc,
        "wall_seconds": wall,
        "killed_during_training": killed,
        "train_stage": state.get("stages", {}).get("train"),
        "load_average_1min": loads,
        "cpus": os.cpu_count(),
    }
    (out / "bench.json").write_text(json.dumps(bench, indent=2) + "\n")
    print(json.dumps({k: v for k, v in bench.items() if k != "train_stage"}, indent=2))
    if killed:
        tr = bench["train_stage"] or {}
        print(f"bench: train stage attempts {tr.get('attempts')}, interrupted "
              f"{tr.get('interrupted_seconds', 0):.1f} s, resumed from checkpoint: "
              f"{(tr.get('outputs') or {}).get('resumed_from_checkpoint')}")  # fmt: skip
    return rc


if __name__ == "__main__":
    sys.exit(main())
