"""Benchmark of the ``apriltag`` tracker: speed against the raw detector call, accuracy and
range of the nested tagCustom48h12 rig by distance, ``quad_decimate`` 1 vs 2, and the
corner refinement choice.

Run: ``.venv/bin/python -m bench.bench_apriltag [--quick] [--json OUT]``

Scenes are rendered with :func:`edge.markers.synth.render_elements` (exact ground truth) through
an ideal pinhole of the paper's webcam field of view (60° horizontal), Gaussian noise of
2 grey levels. Speed: medians of repeated calls and the ratio to the raw
``pupil_apriltags.Detector.detect`` measured in the same run (absolute times depend on
the machine and its load; the ratio is the result).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import cv2
import numpy as np

from bench.harness import Bench
from edge import geometry
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import refine, synth
from edge.rig import Rig, square_corners
from edge.types import Frame, Intrinsics
from plugins.apriltag import families as fams
from plugins.apriltag.detector import DetectorParams, shared_detector
from plugins.apriltag.tracker import AprilTagTracker

HFOV_DEG = 60.0
NOISE = 2.0


def _scene(rig: Rig, intr: Intrinsics, dist: float, tilt: float, az: float, roll: float,
           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    R, t = synth.look_at_pose(dist, tilt, az, roll_deg=roll)
    img = synth.render_elements(rig.elements, fams.AprilTagFamily().artwork, R, t, intr, 200)
    return synth.add_noise(img, NOISE, rng), R, t


def speed(bench: Bench, repeat: int) -> list[dict[str, Any]]:
    """Raw ``Detector.detect`` and ``tracker.track`` on the same frame, *interleaved*
    (raw, tracker, raw, tracker …) so that load from other processes hits both alike;
    reports the medians and the median of the per-pair ratios."""
    import time

    from bench.harness import Timing

    rig = fams.nested_rig()
    rng = np.random.default_rng(1)
    det = shared_detector()
    rows = []
    for w, h in ((1280, 720), (1920, 1080)):
        intr = Intrinsics.from_fov(w, h, HFOV_DEG)
        img, _, _ = _scene(rig, intr, 0.5, 30.0, 30.0, 10.0, rng)
        for dec in (1.0, 2.0):
            tracker = AprilTagTracker(
                PluginContext(host=PluginHost(entry_points=False), rig=rig),
                families="tagCustom48h12",
                quad_decimate=dec,
            )
            frame = Frame(img, 0, intr, "bench", 0)
            raw_s, trk_s = [], []
            for i in range(repeat + 3):
                t0 = time.perf_counter()
                det.detect_raw(img, ("tagCustom48h12",), tracker.params)
                t1 = time.perf_counter()
                tracker.track(frame)
                t2 = time.perf_counter()
                if i >= 3:  # warm-up
                    raw_s.append(t1 - t0)
                    trk_s.append(t2 - t1)
            base = Timing(f"{w}x{h} decimate {dec:g}: raw Detector.detect", raw_s)
            full = Timing(f"{w}x{h} decimate {dec:g}: tracker.track (+pose, rig)", trk_s, base)
            bench.results += [base, full]
            pair = float(np.median(np.asarray(trk_s) / np.asarray(raw_s)))
            rows.append(
                {
                    "size": f"{w}x{h}",
                    "quad_decimate": dec,
                    "raw_median_ms": base.median_ms,
                    "tracker_median_ms": full.median_ms,
                    "ratio_of_medians": full.ratio,
                    "median_pair_ratio": pair,
                }
            )
    return rows


def accuracy(frames: int, distances: list[float], decimate: float) -> list[dict[str, Any]]:
    """Per distance: detection rate of each element and of the rig, and the rig pose's
    median / 95th-percentile position (mm) and rotation (deg) errors, flip rate (rotation
    error > 10°), at view angles uniform in 0–45°."""
    rig = fams.nested_rig()
    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    rng = np.random.default_rng(7)
    out = []
    for dist in distances:
        tracker = AprilTagTracker(
            PluginContext(host=PluginHost(entry_points=False), rig=rig),
            families="tagCustom48h12",
            quad_decimate=decimate,
        )
        seen = {"big": 0, "small": 0, "rig": 0}
        pos_err, rot_err = [], []
        for _ in range(frames):
            tilt = float(rng.uniform(0.0, 45.0))
            img, R, t = _scene(
                rig, intr, dist, tilt, rng.uniform(0, 360), rng.uniform(-180, 180), rng
            )
            tracker.reset()  # independent frames: no temporal flip help
            trk = tracker.track(Frame(img, 0, intr, "bench", 0))
            for o in trk.observations:
                seen[o.element] += 1
            if trk.rig_pose is not None:
                seen["rig"] += 1
                pos = trk.rig_pose.camera_pose().position
                pos_err.append(1000.0 * float(np.linalg.norm(pos - (-R.T @ t))))
                rot_err.append(geometry.rotation_error_deg_matrices(trk.rig_pose.R, R))
        row = {"distance_m": dist, **{f"rate_{k}": v / frames for k, v in seen.items()}}
        if pos_err:
            row.update(
                pos_median_mm=float(np.median(pos_err)),
                pos_p95_mm=float(np.percentile(pos_err, 95)),
                rot_median_deg=float(np.median(rot_err)),
                rot_p95_deg=float(np.percentile(rot_err, 95)),
                flip_rate=float(np.mean(np.asarray(rot_err) > 10.0)),
            )
        out.append(row)
    return out


def corner_refinement(frames: int) -> list[dict[str, Any]]:
    """Corner error (px) against truth of tag36h11 (80 mm) for each refinement method,
    blurred (Gaussian σ 0.8 px) and noisy, side 20–200 px; with the cost per tag."""
    import time

    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    el_rig = fams.nested_rig((3,), families=("tag36h11",), size_m=0.08, names=("tag",))
    rng = np.random.default_rng(3)
    det = shared_detector()
    errs: dict[str, list[float]] = {m: [] for m in refine.REFINE_METHODS}
    cost: dict[str, list[float]] = {m: [] for m in refine.REFINE_METHODS}
    for _ in range(frames):
        dist = float(rng.uniform(0.3, 3.0))
        img, R, t = _scene(
            el_rig, intr, dist, rng.uniform(0, 45), rng.uniform(0, 360), rng.uniform(0, 360), rng
        )
        img = cv2.GaussianBlur(img, (0, 0), 0.8)
        found = det.detect(img, ("tag36h11",), DetectorParams())
        if not found:
            continue
        rvec, _ = cv2.Rodrigues(R)
        truth = cv2.projectPoints(square_corners(0.08), rvec, t, intr.K, intr.dist)[0]
        truth = truth.reshape(4, 2)
        for m in refine.REFINE_METHODS:
            t0 = time.perf_counter()
            c = refine.refine_corners(img, found[0].corners, m)
            cost[m].append(time.perf_counter() - t0)
            errs[m].extend(np.linalg.norm(c - truth, axis=1).tolist())
    return [
        {
            "method": m,
            "median_px": float(np.median(errs[m])),
            "p95_px": float(np.percentile(errs[m], 95)),
            "cost_ms": 1e3 * float(np.median(cost[m])),
        }
        for m in refine.REFINE_METHODS
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    ap.add_argument("--json", help="write all figures to this JSON file")
    ap.add_argument("--only", choices=("speed", "accuracy", "corners"), help="run one part only")
    args = ap.parse_args()
    results: dict[str, Any] = {}
    repeat = 10 if args.quick else 40
    frames = 6 if args.quick else 30
    b = Bench("apriltag tracker vs raw pupil_apriltags detector (nested tagCustom48h12 rig)")
    if args.only in (None, "speed"):
        results["speed"] = speed(b, repeat)
        b.report()
        for r in results["speed"]:
            print(
                f"{r['size']} decimate {r['quad_decimate']:g}: median of paired ratios "
                f"tracker/raw = {r['median_pair_ratio']:.3f}"
            )
    dists = [0.05, 0.1, 0.2, 0.4, 0.8, 1.2, 1.6, 2.0, 2.5, 3.0, 4.0]
    for dec in (1.0, 2.0) if args.only in (None, "accuracy") else ():
        rows = accuracy(frames, dists, dec)
        results[f"accuracy_decimate_{dec:g}"] = rows
        print(f"\n== nested rig accuracy, 1024x768, quad_decimate {dec:g}, {frames} frames/row")
        print(
            f"{'dist m':>6} {'big':>5} {'small':>5} {'rig':>5} {'pos med':>8} {'pos p95':>8} "
            f"{'rot med':>8} {'rot p95':>8} {'flips':>6}"
        )
        for r in rows:
            print(
                f"{r['distance_m']:6.2f} {r['rate_big']:5.2f} {r['rate_small']:5.2f} "
                f"{r['rate_rig']:5.2f} {r.get('pos_median_mm', float('nan')):8.1f} "
                f"{r.get('pos_p95_mm', float('nan')):8.1f} {r.get('rot_median_deg', float('nan')):8.2f} "
                f"{r.get('rot_p95_deg', float('nan')):8.2f} {r.get('flip_rate', float('nan')):6.2f}"
            )
    rows = corner_refinement(frames * 2) if args.only in (None, "corners") else []
    results["corner_refinement"] = rows
    if rows:
        print("\n== corner refinement on AprilTag quads (tag36h11, blur 0.8 px, noise 2)")
    for r in rows:
        print(
            f"{r['method']:>8}: median {r['median_px']:.3f} px, p95 {r['p95_px']:.3f} px, "
            f"{r['cost_ms']:.3f} ms/tag"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
