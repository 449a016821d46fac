"""Small probes behind figures in docs/trackers.md (issue 14), on ``bench_labels``' own
independently rendered views (same seeds, sizes and camera as the benchmark).

* ``crossings`` — edge crossings per frame of the aruco Nestmarker at 1.2 / 2 / 3 m;
* ``square-fit`` — how well lines-refined corners of big ARToolKit quads fit a square
  (RMS, px) at 0.3–0.8 m: the basis of the ``EDGES_OFF_SQUARE_PX`` rule;
* ``profile-cap`` — the aruco tracker's single-tag error at 0.3–0.8 m with and without
  the cap of profiles per edge;
* ``misses`` — the tilt of the Nestmarker views the aruco tracker misses at 3 and 4 m.

Usage: ``python -m bench.label_probes {crossings,square-fit,profile-cap,misses}``.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import cv2
import numpy as np

from bench import bench_labels as b
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import refine, refine_lines, side_length_px, square_fit_rms
from edge.rig import nestmarker
from edge.types import Intrinsics

NEST_SEED = 15
SINGLE_SEED = 14


def _nest_views(
    distances: tuple[float, ...], n: int, art: b.Artwork, intr: Intrinsics
) -> Iterator[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """``(distance, grey image, R, t)`` of ``n`` random views per distance."""
    for d in distances:
        rng = np.random.default_rng([NEST_SEED, round(d * 1000)])
        for _ in range(n):
            R, t = b.random_view(d, rng, intr, 1.2 * art.half_m)
            yield d, b.render(art, R, t, intr, rng.uniform(*b.BLUR), rng), R, t


def crossings(host: PluginHost) -> None:
    intr = Intrinsics.from_fov(b.WIDTH, b.HEIGHT, b.HFOV)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    art = b.printed_sheet(rig, host)
    tracker = host.create("tracker", "aruco", PluginContext(host=host, rig=rig), {})
    counts: dict[float, list[int]] = {}
    for d, g, _R, _t in _nest_views((1.2, 2.0, 3.0), 8, art, intr):
        dets = tracker.detect(g)
        n = sum(len(x.edges.points_px) for x in dets if x.edges is not None)
        counts.setdefault(d, []).append(n)
    for d, ns in counts.items():
        print(f"{d} m: edge crossings per frame {ns}")


def square_fit(host: PluginHost) -> None:
    intr = Intrinsics.from_fov(b.WIDTH, b.HEIGHT, b.HFOV)
    hiro_rig = b.single_rig("artoolkit", "hiro", {"pattern": str(b.HIRO_PATT / "hiro.patt")})
    art = b.printed_sheet(hiro_rig, host)
    tracker = host.create("tracker", "artoolkit", PluginContext(host=host, rig=hiro_rig), {})
    for d in (0.3, 0.5, 0.8):
        rng = np.random.default_rng([SINGLE_SEED, round(d * 1000)])
        sides, fits = [], []
        for _ in range(24):
            R, t = b.random_view(d, rng, intr, 1.2 * art.half_m)
            g = b.render(art, R, t, intr, rng.uniform(*b.BLUR), rng)
            for det in tracker.raw_detect(g):
                c, _ = refine_lines(g, det.corners)
                sides.append(side_length_px(c))
                fits.append(square_fit_rms(c, intr))
        print(f"{d} m: side {min(sides):.0f}-{max(sides):.0f} px, square-fit RMS median "
              f"{np.median(fits):.3f} px, max {max(fits):.3f} px")  # fmt: skip


def profile_cap(host: PluginHost) -> None:
    art = b.opencv_marker(cv2.aruco.DICT_4X4_50, 0, b.SINGLE_SIDE_M)
    saved = refine.MAX_PROFILES_PER_EDGE
    try:
        for cap in (saved, 1e9):
            refine.MAX_PROFILES_PER_EDGE = cap
            method = b.tracker_method(host, "aruco", b.single_rig("aruco:DICT_4X4_50", 0))
            table = b.evaluate(art, {"aruco": method}, (0.3, 0.5, 0.8), 24, seed=SINGLE_SEED)
            row = {d: (round(float(np.median(r.pos)), 3), round(float(np.percentile(r.pos, 95)), 3))
                   for d, r in table["aruco"].items()}  # fmt: skip
            print(f"cap {cap:g}: distance -> (median, p95) % of distance {row}")
    finally:
        refine.MAX_PROFILES_PER_EDGE = saved


def misses(host: PluginHost) -> None:
    intr = Intrinsics.from_fov(b.WIDTH, b.HEIGHT, b.HFOV)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    art = b.printed_sheet(rig, host)
    method = b.tracker_method(host, "aruco", rig)
    tilts: dict[float, list[float]] = {}
    missed: dict[float, list[float]] = {}
    for d, g, R, t in _nest_views((3.0, 4.0), 24, art, intr):
        c = -R.T @ t
        tilt = float(np.degrees(np.arccos(c[2] / np.linalg.norm(c))))
        tilts.setdefault(d, []).append(tilt)
        if method(g, intr) is None:
            missed.setdefault(d, []).append(round(tilt, 1))
    for d, ts in tilts.items():
        print(f"{d} m: missed at tilts {missed.get(d, [])} of {len(ts)} views, max tilt "
              f"{max(ts):.1f}°, views > 45°: {sum(x > 45 for x in ts)}")  # fmt: skip


PROBES = {"crossings": crossings, "square-fit": square_fit, "profile-cap": profile_cap,
          "misses": misses}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("probe", choices=sorted(PROBES))
    args = p.parse_args(argv)
    PROBES[args.probe](PluginHost())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
