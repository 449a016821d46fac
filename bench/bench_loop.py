"""Frame-loop overhead per frame at 1280×720.

Baseline: reading N frames straight from a camera object. Measured: the same camera
through the whole loop (capture thread, bounded queue, a no-op tracker, event hooks, a
no-op sink that wants every frame, on its own thread). Overhead per frame is
``(loop − direct) / N``; the target is ≤ 0.3 ms.

    .venv/bin/python -m bench.bench_loop [--frames 2000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

from edge.cli.startup import register_config_sections
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import Frame, Intrinsics, Sample, Tracking

W, H = 1280, 720


class MemoryCamera:
    """N frames of one pre-allocated 1280×720 BGR image (no I/O in the measurement)."""

    live = False

    def __init__(self, ctx: PluginContext, frames: int = 1000) -> None:
        self.n = frames
        self.i = 0
        self.image = np.zeros((H, W, 3), np.uint8)
        self.intr = Intrinsics.from_fov(W, H, 65)

    def open(self) -> Intrinsics:
        return self.intr

    def read(self) -> Frame | None:
        if self.i >= self.n:
            return None
        self.i += 1
        return Frame(self.image, self.i * 33_333_333, self.intr, "memory", self.i)

    def close(self) -> None:
        pass


class NoopTracker:
    def __init__(self, ctx: PluginContext) -> None:
        pass

    def track(self, frame: Frame) -> Tracking:
        return Tracking()

    def close(self) -> None:
        pass


class NoopSink:
    wants_frames = True

    def __init__(self, ctx: PluginContext) -> None:
        self.n = 0

    def open(self, info: SessionInfo) -> None:
        pass

    def on_frame(self, frame: Frame, result: FrameResult) -> None:
        self.n += 1

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        pass

    def close(self, summary: SessionSummary) -> None:
        pass


class BenchPlugin:
    @hookimpl
    def watchpose_register_cameras(self) -> list[Registration]:
        return [Registration("memory", MemoryCamera)]

    @hookimpl
    def watchpose_register_trackers(self) -> list[Registration]:
        return [Registration("noop", NoopTracker)]

    @hookimpl
    def watchpose_register_sinks(self) -> list[Registration]:
        return [Registration("noop", NoopSink)]


def direct(n: int) -> float:
    cam = MemoryCamera(PluginContext(host=PluginHost(entry_points=False)), n)
    cam.open()
    t0 = time.perf_counter()
    while cam.read() is not None:
        pass
    return time.perf_counter() - t0


def through_loop(n: int, host: PluginHost) -> tuple[float, dict[str, Any]]:
    cfg = config_mod.from_dict(
        {
            "session": {
                "camera": "memory",
                "tracker": "noop",
                "sinks": ["noop"],
                "status_interval_s": 1e9,
            },
            "camera": {"memory": {"frames": n}},
        }
    )
    session = Session(host, cfg, build_parts(host, cfg))
    t0 = time.perf_counter()
    summary = session.run()
    return time.perf_counter() - t0, summary.to_dict()


def main() -> None:
    register_config_sections()  # the wings' config tables, as `watchpose` starts
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    host = PluginHost(entry_points=False)
    host.register(BenchPlugin(), "bench")
    direct_s, loop_s = [], []
    for _ in range(args.repeat):
        direct_s.append(direct(args.frames))
        t, summary = through_loop(args.frames, host)
        loop_s.append(t)
        assert summary["processed"] == args.frames, summary
    d = statistics.median(direct_s) / args.frames * 1e3
    lp = statistics.median(loop_s) / args.frames * 1e3
    print(f"frame loop at {W}x{H}, {args.frames} frames x {args.repeat} runs (medians)")
    print(f"  direct camera.read():             {d:8.4f} ms/frame  (baseline)")
    print(f"  through the loop (noop tracker+sink): {lp:8.4f} ms/frame  ({lp / d:.1f}x)")
    print(f"  overhead per frame:               {lp - d:8.4f} ms  (target <= 0.3 ms)")


if __name__ == "__main__":
    main()
