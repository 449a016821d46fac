"""Benchmark of the ``artoolkit`` tracker on the ARToolKit Nestmarker: speed against the
raw quad search and against ``cv2.aruco.ArucoDetector.detectMarkers`` on the same frame,
range and accuracy of each element and of the rig by distance, jitter and flip rate of a
static camera, ZNCC confidences of right and wrong matches (the ``min_confidence``
choice) and the corner refinement choice.

Run: ``.venv/bin/python -m bench.bench_artoolkit [--quick] [--json OUT]``

Views are rendered with :func:`edge.markers.synth.render_elements` (exact ground truth) through an
ideal pinhole of 60° horizontal field (the paper's webcam, as in ``bench_apriltag``),
1024×768 unless stated, Gaussian noise of 2 grey levels. A detection counts when the
element's corners are within 3 px of the truth. Speed: medians of repeated calls and the
ratio to a baseline measured in the same run (absolute times depend on the machine's
load; the ratios are the result).
"""

from __future__ import annotations

import argparse
import functools
import json
from typing import Any

import cv2
import numpy as np

from bench.harness import Bench
from edge import geometry
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import synth
from edge.rig import Rig
from edge.types import Frame, Intrinsics
from plugins.artoolkit.detect import dark_mask, detect_quads
from plugins.artoolkit.family import ArtoolkitFamily, default_rig
from plugins.artoolkit.tracker import (
    DEFAULT_MAX_SHAPE_ERROR,
    ArtoolkitTracker,
    PatternDetection,
    shape_error,
)

HFOV_DEG = 60.0
NOISE = 2.0
FAMILY = ArtoolkitFamily()


def _view(rig: Rig, intr: Intrinsics, dist: float, tilt: float, az: float, roll: float,
          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    R, t = synth.look_at_pose(dist, tilt, az, roll_deg=roll)
    img = synth.render_elements(rig.elements, FAMILY.artwork, R, t, intr, 200)
    return synth.add_noise(img, NOISE, rng), R, t


def _truth_corners(
    rig: Rig, name: str, R: np.ndarray, t: np.ndarray, intr: Intrinsics
) -> np.ndarray:
    pts = rig.element(name).corners_mcs()
    return cv2.projectPoints(pts, cv2.Rodrigues(R)[0], t, intr.K, intr.dist)[0].reshape(4, 2)


def _contours(img: np.ndarray) -> object:
    """The quad search's first step alone: threshold and contours."""
    return cv2.findContours(dark_mask(img), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)


def _tracker(rig: Rig, **opts: Any) -> ArtoolkitTracker:
    return ArtoolkitTracker(PluginContext(host=PluginHost(entry_points=False), rig=rig), **opts)


def speed(bench: Bench, repeat: int) -> None:
    rig = default_rig()
    rng = np.random.default_rng(1)
    aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    for w, h in ((1280, 720), (1920, 1080)):
        intr = Intrinsics.from_fov(w, h, HFOV_DEG)
        img, _, _ = _view(rig, intr, 0.5, 30.0, 30.0, 10.0, rng)
        tracker = _tracker(rig)
        base = bench.time(
            f"{w}x{h}: quad search (threshold+contours)",
            functools.partial(_contours, img),
            repeat=repeat,
        )
        ar = bench.time(
            f"{w}x{h}: cv2.aruco detectMarkers (reference)",
            functools.partial(aruco.detectMarkers, img),
            repeat=repeat,
            baseline=base,
        )
        bench.time(
            f"{w}x{h}: detect_quads (+arGetLine, refine)",
            functools.partial(detect_quads, img),
            repeat=repeat,
            baseline=base,
        )
        bench.time(
            f"{w}x{h}: tracker.detect (+sampling, ZNCC)",
            functools.partial(tracker.detect, img),
            repeat=repeat,
            baseline=base,
        )
        frame = Frame(img, 0, intr, "bench", 0)
        full = bench.time(
            f"{w}x{h}: tracker.track (+pose, rig)",
            functools.partial(tracker.track, frame),
            repeat=repeat,
            baseline=base,
        )
        print(
            f"  {w}x{h}: whole tracker / aruco detectMarkers = {full.median_ms / ar.median_ms:.2f}"
        )


def range_and_accuracy(n_views: int, distances: list[float]) -> dict[float, dict[str, float]]:
    rig = default_rig()
    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    tracker = _tracker(rig)
    rng = np.random.default_rng(7)
    out = {}
    print("\n== range and accuracy, 1024x768, tilt 0-45°, random azimuth and roll")
    print(
        f"{'dist m':>7} {'small %':>8} {'big %':>6} {'rig %':>6} "
        f"{'pos med mm':>10} {'pos p95 mm':>10} {'rot med °':>9} {'rot p95 °':>9}"
    )
    for d in distances:
        hits = {"small": 0, "big": 0, "rig": 0}
        perr, rerr = [], []
        for _ in range(n_views):
            img, R, t = _view(
                rig, intr, d, rng.uniform(0, 45), rng.uniform(0, 360), rng.uniform(0, 360), rng
            )
            tracker.close()  # independent views: no temporal history
            tk = tracker.track(Frame(img, 0, intr, "bench", 0))
            for o in tk.observations:
                err = np.linalg.norm(o.corners - _truth_corners(rig, o.element, R, t, intr), axis=1)
                if err.max() < 3.0:
                    hits[o.element] += 1
            if tk.rig_pose is not None:
                hits["rig"] += 1
                perr.append(1000 * np.linalg.norm(tk.rig_pose.t - t))
                rerr.append(geometry.rotation_error_deg_matrices(tk.rig_pose.R, R))
        row = {k: 100.0 * v / n_views for k, v in hits.items()}
        if perr:
            row.update(
                pos_med_mm=float(np.median(perr)),
                pos_p95_mm=float(np.percentile(perr, 95)),
                rot_med_deg=float(np.median(rerr)),
                rot_p95_deg=float(np.percentile(rerr, 95)),
            )
        out[d] = row
        print(
            f"{d:7.2f} {row['small']:8.0f} {row['big']:6.0f} {row['rig']:6.0f} "
            f"{row.get('pos_med_mm', np.nan):10.2f} {row.get('pos_p95_mm', np.nan):10.2f} "
            f"{row.get('rot_med_deg', np.nan):9.3f} {row.get('rot_p95_deg', np.nan):9.3f}"
        )
    for key in ("small", "big", "rig"):
        ok = [d for d in distances if out[d][key] >= 95.0]
        span = f"{min(ok):.2f}–{max(ok):.2f} m" if ok else "none"
        print(f"  {key}: detected in ≥ 95 % of views from {span}")
    return out


def jitter(n_frames: int, distances: list[float]) -> dict[float, dict[str, float]]:
    """Static camera, new noise each frame: std of the rig position and the flip rate
    (frames whose rotation is > 10° off the truth)."""
    rig = default_rig()
    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    out = {}
    print("\n== static camera (tilt 20°), new noise per frame")
    print(f"{'dist m':>7} {'frames':>6} {'pos std mm':>10} {'rot std °':>9} {'flip %':>7}")
    for d in distances:
        tracker = _tracker(rig)
        R, t = synth.look_at_pose(d, 20.0, 35.0, roll_deg=5.0)
        clean = synth.render_elements(rig.elements, FAMILY.artwork, R, t, intr, 200)
        rng = np.random.default_rng(3)
        pos, rot, flips, n = [], [], 0, 0
        for k in range(n_frames):
            img = synth.add_noise(clean, NOISE, rng)
            tk = tracker.track(Frame(img, k * 33_333_333, intr, "bench", k))
            if tk.rig_pose is None:
                continue
            n += 1
            pos.append(tk.rig_pose.t)
            rot.append(geometry.axis_angle(tk.rig_pose.R @ R.T))
            if geometry.rotation_error_deg_matrices(tk.rig_pose.R, R) > 10.0:
                flips += 1
        p = np.array(pos)
        row = {
            "frames": n,
            "pos_std_mm": float(1000 * np.sqrt(np.sum(p.var(axis=0)))) if n > 1 else float("nan"),
            "rot_std_deg": float(np.degrees(np.sqrt(np.sum(np.array(rot).var(axis=0)))))
            if n > 1
            else float("nan"),
            "flip_pct": 100.0 * flips / max(n, 1),
        }
        out[d] = row
        print(
            f"{d:7.2f} {n:6d} {row['pos_std_mm']:10.3f} {row['rot_std_deg']:9.4f} "
            f"{row['flip_pct']:7.1f}"
        )
    return out


def confidences(n_views: int) -> dict[str, Any]:
    """ZNCC of right matches (corners on the truth) vs wrong ones (other quads, including
    adversarial clutter of nested dark/light rectangles)."""
    rig = default_rig()
    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    tracker = _tracker(rig, min_confidence=-1.0)
    rng = np.random.default_rng(11)
    # (confidence, shape error = square-fit RMS / mean side)
    right: list[tuple[float, float]] = []
    wrong: list[tuple[float, float]] = []

    def shape(det: PatternDetection) -> float:
        el = "small" if det.marker_id == "nest_small" else "big"
        return shape_error(det.corners, rig.element(el).size_m, intr)

    for _ in range(n_views):
        d = float(np.exp(rng.uniform(np.log(0.06), np.log(3.5))))
        img, R, t = _view(
            rig, intr, d, rng.uniform(0, 45), rng.uniform(0, 360), rng.uniform(0, 360), rng
        )
        for det in tracker.detect(img):
            el = "small" if det.marker_id == "nest_small" else "big"
            err = np.linalg.norm(det.corners - _truth_corners(rig, el, R, t, intr), axis=1)
            (right if err.max() < 3.0 else wrong).append((det.confidence, shape(det)))
    clutter_frames = n_views
    for _ in range(clutter_frames):
        img = np.full((768, 1024), int(rng.integers(120, 230)), np.uint8)
        for _ in range(60):
            x, y = int(rng.integers(0, 1000)), int(rng.integers(0, 740))
            w, h = (int(v) for v in rng.integers(10, 150, size=2))
            cv2.rectangle(img, (x, y), (x + w, y + h), int(rng.integers(0, 110)), -1)
            if rng.random() < 0.3:
                cv2.rectangle(
                    img,
                    (int(x + 0.3 * w), int(y + 0.3 * h)),
                    (int(x + 0.6 * w), int(y + 0.7 * h)),
                    int(rng.integers(150, 255)),
                    -1,
                )
        for det in tracker.detect(synth.add_noise(img, NOISE, rng)):
            wrong.append((det.confidence, shape(det)))
    r_all, w_all = np.array(right), np.array(wrong)
    rs, ws = r_all[:, 1], w_all[:, 1]
    rc, wc = r_all[:, 0], w_all[:, 0]
    print("\n== ZNCC confidence (min_confidence choice)")
    print(
        f"  right matches: n={rc.size} min {rc.min():.3f} p5 {np.percentile(rc, 5):.3f} "
        f"median {np.median(rc):.3f}"
    )
    print(
        f"  wrong matches: n={wc.size} max {wc.max():.3f} p95 {np.percentile(wc, 95):.3f} "
        f"median {np.median(wc):.3f}  (over {n_views} marker views + {clutter_frames} clutter frames)"
    )
    print(
        f"  shape error (square-fit RMS / side) of right matches: max {rs.max():.4f}, "
        f"p95 {np.percentile(rs, 95):.4f}; of wrong ones with confidence >= 0.5: "
        + np.array2string(np.sort(ws[wc >= 0.5]), precision=3)
    )
    frames = n_views + clutter_frames
    shape_r, shape_w = rs <= DEFAULT_MAX_SHAPE_ERROR, ws <= DEFAULT_MAX_SHAPE_ERROR
    table = {}
    for th in (0.5, 0.6, 0.7, 0.8):
        table[th] = {
            "recall": float(np.mean(rc >= th)),
            "false_per_frame": float(np.sum(wc >= th) / frames),
            "recall_with_shape": float(np.mean((rc >= th) & shape_r)),
            "false_with_shape": float(np.sum((wc >= th) & shape_w) / frames),
        }
        print(
            f"  cut-off {th:.1f}: recall {table[th]['recall']:.3f}, false matches per "
            f"frame {table[th]['false_per_frame']:.3f}; with the shape check "
            f"(<= {DEFAULT_MAX_SHAPE_ERROR}): recall {table[th]['recall_with_shape']:.3f}, "
            f"false {table[th]['false_with_shape']:.3f}"
        )
    return {"right_min": float(rc.min()), "wrong_max": float(wc.max()), "cutoffs": table}


def refinement(n_views: int) -> dict[str, Any]:
    rig = default_rig()
    intr = Intrinsics.from_fov(1024, 768, HFOV_DEG)
    rng = np.random.default_rng(7)
    errs: dict[str, list[float]] = {"none": [], "subpix": [], "lines": []}
    for k in range(n_views):
        img, R, t = _view(
            rig,
            intr,
            rng.uniform(0.15, 1.5),
            rng.uniform(0, 45),
            rng.uniform(0, 360),
            rng.uniform(0, 360),
            rng,
        )
        if k % 2:
            img = cv2.GaussianBlur(img, (0, 0), 1.0)
        truths = [_truth_corners(rig, n, R, t, intr) for n in ("small", "big")]
        for m in errs:
            quads = detect_quads(img, refine=m)
            for tr in truths:
                for q in quads:
                    d = [np.min(np.linalg.norm(tr - c, axis=1)) for c in q.corners]
                    if max(d) < 3.0:
                        errs[m].extend(d)
                        break
    print("\n== corner refinement after the arGetLine fit (half the views blurred σ = 1 px)")
    out = {}
    for m, v in errs.items():
        a = np.array(v)
        out[m] = {"median_px": float(np.median(a)), "p95_px": float(np.percentile(a, 95))}
        print(
            f"  {m:7s} corners {a.size:4d}  median {out[m]['median_px']:.3f} px  "
            f"p95 {out[m]['p95_px']:.3f} px"
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer views (a smoke run)")
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args()
    q = args.quick
    bench = Bench("artoolkit tracker speed (Nestmarker at 0.5 m)")
    speed(bench, repeat=10 if q else 30)
    bench.report()
    dists = [0.05, 0.08, 0.13, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0, 3.0, 4.0, 5.0]
    results = {
        "range_accuracy": range_and_accuracy(6 if q else 20, dists),
        "jitter": jitter(20 if q else 100, [0.3, 1.0, 3.0]),
        "confidence": confidences(15 if q else 60),
        "refinement": refinement(10 if q else 40),
        "speed": [
            {"label": t.label, "median_ms": t.median_ms, "ratio": t.ratio} for t in bench.results
        ],
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2, default=float)


if __name__ == "__main__":
    main()
