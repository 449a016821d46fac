"""Render benchmark of the simulator (issue 3: 1024×768 in ≤ 25 ms median on one core).

Run::

    .venv/bin/python -m bench.bench_render            # prints the table
    .venv/bin/python -m bench.bench_render --json out.json

OpenCV is limited to one thread. The baseline, measured in the same run, is one
``cv2.warpPerspective`` of a full 1024×768 BGR image (the renderer's unit of work), so the
ratio column says how many full-frame warps one render costs, whatever the machine load.
Views: 12 of the ``random`` test trajectory (0.5–2 m from the object, looking at it),
cycled, per built-in scene. ``camera read`` is a whole ``SimCamera.read()`` (render, sensor
noise, auto exposure, ground truth): on the static ``random`` views (one render per frame)
and on the moving ``traditional`` walk, where motion blur renders several sub-exposures
(the mean count is printed); the last case repeats the walk with the earlier default
sub-exposure spacing of 0.75 px of image motion (twice the renders) for comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np

from bench.harness import Bench
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from plugins.sim.camera import SimCamera


def cpu_median_ms(fn: Callable[[], object], repeat: int, warmup: int = 3) -> float:
    """Median process CPU time of one call (ms): less sensitive than wall time to other
    processes competing for the cores (not to cache and hyper-thread contention)."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        samples.append(time.process_time() - t0)
    return statistics.median(samples) * 1e3


def _render_next(renderer: Any, views: Iterator[tuple[np.ndarray, np.ndarray]]) -> object:
    """One render at the next of ``views`` (``R_world←cam``, position)."""
    return renderer.render(*next(views))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=None, help="also write the results as JSON")
    ap.add_argument("--repeat", type=int, default=60)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    host = PluginHost()
    b = Bench("sim render, 1024x768, one OpenCV thread")
    rng = np.random.default_rng(0)
    src = rng.integers(0, 256, (768, 1024, 3), dtype=np.uint8)
    H = np.array([[1.02, 0.03, -8.0], [-0.02, 0.99, 5.0], [1e-5, -2e-5, 1.0]])
    base = b.time(
        "baseline: one cv2.warpPerspective 1024x768 BGR",
        lambda: cv2.warpPerspective(src, H, (1024, 768), flags=cv2.INTER_LINEAR),
        repeat=args.repeat,
    )
    sub: dict[str, float] = {}
    cpu = {
        "baseline": cpu_median_ms(
            lambda: cv2.warpPerspective(src, H, (1024, 768), flags=cv2.INTER_LINEAR), args.repeat
        )
    }
    for scene in ("pump-room", "narrow-bay"):
        cam = SimCamera(PluginContext(host=host), scene=scene, trajectory="random", frames=12)
        cam.open()
        poses = [cam.trajectory.pose(float(t)) for t in cam.trajectory.frame_times(12)]
        views = itertools.cycle(poses)
        r = cam.renderer
        b.time(
            f"{scene}: render (geometry, textures, depth)",
            functools.partial(_render_next, r, views),
            repeat=args.repeat,
            baseline=base,
        )
        cpu[scene] = cpu_median_ms(functools.partial(_render_next, r, views), args.repeat)
        cam.close()
        cam = SimCamera(PluginContext(host=host), scene=scene, trajectory="random", frames=0)
        cam.open()
        b.time(
            f"{scene}: camera read, static views",
            cam.read,
            repeat=min(args.repeat, 12),
            warmup=0,
            baseline=base,
        )
        cam.close()
        for spacing in (None, 0.75):
            cam = SimCamera(
                PluginContext(host=host), scene=scene, trajectory="traditional", frames=0
            )
            if spacing is not None:
                cam.settings = dataclasses.replace(cam.settings, subframe_px=spacing)
            cam.open()
            counts: list[int] = []

            def read(cam: SimCamera = cam, counts: list[int] = counts) -> None:
                frame = cam.read()
                assert frame is not None and frame.truth is not None
                counts.append(int(frame.truth["exposure"]["subframes"]))

            label = "walk, motion blur" if spacing is None else f"walk, blur at {spacing} px"
            t = b.time(
                f"{scene}: camera read, {label}",
                read,
                repeat=min(args.repeat, 8),
                warmup=1,
                baseline=base,
            )
            sub[t.label] = statistics.mean(counts[1:])
            cam.close()
    b.report(args.json)
    print("\nCPU time per call (process_time median, ms; ratio to the baseline's CPU time):")
    for k, v in cpu.items():
        print(f"  {k:<12} {v:8.3f}  {v / cpu['baseline']:6.2f}x")
    print("\nMean sub-exposure renders per blurred read (same walk, same frames):")
    for k, v in sub.items():
        print(f"  {k:<56} {v:5.1f}")


if __name__ == "__main__":
    main()
