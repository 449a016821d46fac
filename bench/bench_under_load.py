"""Run a test command repeatedly beside CPU load: no test may depend on the machine's speed.

Starts ``--busy`` Python processes that spin (``while True: pass``, each one core's worth
of load), runs the command ``--runs`` times in a row, and reports each run's exit code,
duration, the pytest summary line and the 1-minute load average; stops at the end (or on
Ctrl-C) with every busy process killed.

    python -m bench.bench_under_load --busy 4 --runs 5 -- .venv/bin/python -m pytest -q
    python -m bench.bench_under_load --busy 4 --runs 20 -- .venv/bin/python -m pytest -q tests/test_v4l2.py

Exit code 0 when every run passed, 1 otherwise. Not part of the default test run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

SPIN = "while True: pass"


def summary_line(output: str) -> str:
    """pytest's closing line (``N passed … in S s``), or the last line of the output."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if " passed" in ln or " failed" in ln or " error" in ln:
            return ln.strip("= ")
    return lines[-1] if lines else ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--busy", type=int, default=4, help="spinning processes beside the command (default 4)"
    )
    ap.add_argument("--runs", type=int, default=5, help="runs of the command in a row (default 5)")
    ap.add_argument("--out", type=Path, default=None, help="write the runs as JSON here")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("give the command after --")
    if args.busy < 0 or args.runs < 1:
        ap.error("--busy must be ≥ 0 and --runs ≥ 1")
    spinners = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(args.busy)]
    runs: list[dict[str, object]] = []
    try:
        for i in range(args.runs):
            t0 = time.monotonic()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            dt = time.monotonic() - t0
            run = {
                "run": i + 1,
                "rc": proc.returncode,
                "seconds": round(dt, 1),
                "load_1min": round(os.getloadavg()[0], 2),
                "summary": summary_line(proc.stdout + proc.stderr),
            }
            runs.append(run)
            print(
                f"run {i + 1}/{args.runs}: rc {proc.returncode}, {dt:.0f} s, load "
                f"{run['load_1min']}: {run['summary']}",
                flush=True,
            )
            if proc.returncode != 0:
                tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-60:])
                print(tail, flush=True)
    finally:
        for p in spinners:
            p.kill()
        for p in spinners:
            p.wait()
    passed = sum(1 for r in runs if r["rc"] == 0)
    print(f"{passed} of {len(runs)} runs passed beside {args.busy} busy processes")
    if args.out is not None:
        args.out.write_text(json.dumps({"command": cmd, "busy": args.busy, "runs": runs}, indent=2))
    return 0 if passed == len(runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
