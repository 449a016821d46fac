"""One-hour soak: does a long session stay flat? (issue 27; not in the default test run.)

A 640×480 simulator collection (the guided operator, endless; aruco, the collection
processor) runs in this process with the ``dataset``, ``live-view`` and ``mcap`` sinks
and the WT901 motion source reading a pseudo-terminal that a simulated WT901 writes in
real time (200 Hz, ``firmware_bridge.pty_pair``); headless Chromium (Debian's, the tests'
launcher) keeps the live view's page open the whole time. Every ``--every`` seconds it
records this process's RSS (MB), open file descriptors, threads, the capture queue's
depth and each sink queue's depth, the frames processed, and the bytes the MCAP file
and the dataset take on disk; at the end the slope of the RSS after the warm-up (a line
fitted to the samples after ``--warmup`` minutes, MB per 10 min; the goal is < 1) and a
plot.

    .venv/bin/python -m bench.bench_soak --minutes 60 --out runs/soak --plot docs/img/soak.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from edge.cli.collect import build_session
from edge.cli.startup import register_config_sections
from edge.host import config as config_mod
from edge.host.registry import PluginHost
from edge.types import ImuSample
from firmware_bridge.pty_pair import PtyPair, Wt901StreamWriter
from firmware_bridge.wt901 import Wt901Encoder

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from browser import chromium  # (the tests' Chromium launcher, same flags)

IMU_HZ = 200.0


def imu_samples(seconds: float) -> Iterator[ImuSample]:
    """A gentle hand tremor at 200 Hz, generated as the writer takes it (an hour is 720 000
    samples: never held in memory at once)."""
    rng = np.random.default_rng(0)
    for k in range(int(seconds * IMU_HZ)):
        t = k / IMU_HZ
        gyro = 0.05 * np.array([np.sin(1.3 * t), np.cos(0.7 * t), 0.2]) + rng.normal(0, 0.01, 3)
        yield ImuSample(round(t * 1e9), gyro, np.array([0.0, -9.80665, 0.0]))


def status_of(pid: int) -> dict[str, float]:
    """RSS (MB), threads and open descriptors of ``pid`` from /proc."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        fields[key] = value.strip()
    return {
        "rss_mb": int(fields["VmRSS"].split()[0]) / 1024.0,
        "threads": float(fields["Threads"]),
        "open_files": float(len(os.listdir(f"/proc/{pid}/fd"))),
    }


def disk_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def slope_mb_per_10min(rows: list[dict[str, Any]], warmup_min: float) -> float | None:
    pts = [(r["minute"], r["rss_mb"]) for r in rows
           if r["minute"] >= warmup_min and not r.get("after_end")]  # fmt: skip
    if len(pts) < 3:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0] * 10.0)


def plot(rows: list[dict[str, Any]], path: Path, slope: float | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r["minute"] for r in rows]
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for ax, key, label in (
        (axes[0, 0], "rss_mb", "RSS (MB)"),
        (axes[0, 1], "threads", "threads"),
        (axes[1, 0], "open_files", "open file descriptors"),
        (axes[1, 1], "capture_queue", "capture queue depth"),
    ):
        ax.plot(t, [r[key] for r in rows], marker=".")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("minutes")
    note = f"RSS slope after warm-up {slope:+.2f} MB / 10 min" if slope is not None else ""
    fig.suptitle(f"soak: 640×480 sim session, live view in Chromium, MCAP, WT901 on a pty\n{note}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0, help="how long (default 60)")
    ap.add_argument("--every", type=float, default=60.0, help="seconds between samples (60)")
    ap.add_argument("--warmup", type=float, default=10.0, help="minutes left out of the slope (10)")
    ap.add_argument("--out", type=Path, default=Path("runs/soak"), help="session folder")
    ap.add_argument("--plot", type=Path, default=None, help="write the plot here")
    ap.add_argument("--replot", type=Path, default=None, metavar="SOAK_JSON",
                    help="only draw --plot again from a finished run's soak.json")  # fmt: skip
    args = ap.parse_args(argv)
    if args.replot is not None:
        kept = [r for r in json.loads(args.replot.read_text())["samples"] if not r.get("after_end")]
        slope = slope_mb_per_10min(kept, args.warmup)
        plot(kept, args.plot or args.replot.with_suffix(".png"), slope)
        print(f"RSS slope after {args.warmup:g} min: {slope} MB / 10 min")
        return 0
    if args.minutes <= 0 or args.every <= 0:
        ap.error("--minutes and --every must be > 0")
    register_config_sections()
    seconds = args.minutes * 60.0
    args.out.mkdir(parents=True, exist_ok=True)
    dataset, mcap = args.out / "dataset", args.out / "session.mcap"
    with PtyPair() as pty:
        writer = Wt901StreamWriter(pty, imu_samples(seconds + 120.0), IMU_HZ,
                                   Wt901Encoder(with_time=True), realtime=True)  # fmt: skip
        writer.start()
        host = PluginHost(load=["sim", "aruco", "dataset", "live-view", "mcap", "wt901"])
        cfg = config_mod.load(
            overrides=["camera.sim.width=640", "camera.sim.height=480",
                       "camera.sim.trajectory=guided", "sink.live-view.port=0",
                       f"sink.mcap.path={mcap}", f"motion_source.wt901.port={pty.port}",
                       "motion_source.wt901.timestamps=host", "session.status_interval_s=60"],
            **{"session.camera": "sim", "session.tracker": "aruco",
               "session.sinks": ["dataset", "live-view", "mcap"],
               "session.motion_source": "wt901", "session.out": str(dataset),
               "session.duration_s": seconds},
        )  # fmt: skip
        session = build_session(host, cfg)
        out: dict[str, Any] = {}
        thread = threading.Thread(target=lambda: out.update(summary=session.run()), daemon=True)
        t0 = time.monotonic()
        thread.start()
        sink: Any = session.parts.sinks["live-view"]  # the live-view sink: its page's URL
        while getattr(sink, "station", None) is None and thread.is_alive():
            time.sleep(0.05)
        rows: list[dict[str, Any]] = []
        with chromium() as ctx:
            page = ctx.new_page()
            page.goto(sink.url)
            while thread.is_alive():
                time.sleep(min(args.every, max(0.0, t0 + seconds + 5.0 - time.monotonic())))
                queue = session._queue
                row: dict[str, Any] = {
                    "minute": round((time.monotonic() - t0) / 60.0, 2),
                    **status_of(os.getpid()),
                    "capture_queue": len(queue) if queue is not None else 0,
                    "sink_queues": {r.name: r.depth for r in session.runners},
                    "processed": session.summary.processed,
                    "page_frames": page.evaluate("() => window.__liveview.frames"),
                    "mcap_mb": mcap.stat().st_size / 1e6 if mcap.exists() else 0.0,
                    "dataset_mb": disk_bytes(dataset) / 1e6 if dataset.exists() else 0.0,
                }
                if not thread.is_alive():
                    row["after_end"] = True  # the session's parts are closed: not a sample of it
                rows.append(row)
                print(json.dumps(row), flush=True)
        thread.join(60)
        writer.stop()
    slope = slope_mb_per_10min(rows, args.warmup)
    result = {"minutes": args.minutes, "samples": rows, "rss_slope_mb_per_10min": slope,
              "summary": out["summary"].to_dict() if "summary" in out else None}  # fmt: skip
    (args.out / "soak.json").write_text(json.dumps(result, indent=2) + "\n")
    if args.plot is not None:
        plot(rows, args.plot, slope)
    print(f"RSS slope after {args.warmup:g} min: {slope} MB / 10 min; "
          f"MCAP {rows[-1]['mcap_mb'] if rows else 0:.0f} MB; {args.out / 'soak.json'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
