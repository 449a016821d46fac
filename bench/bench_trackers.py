"""Tracker benchmark: range, accuracy, jitter, flip rate and speed, for any tracker by name.

Views are exact-ground-truth renderings of the tracker's rig (artwork from the marker
families via the plugin host, :mod:`edge.markers.synth`), camera 1024×768 with the paper's
webcam field of view (65° horizontal), Gaussian sensor noise σ = 2 grey levels.

    .venv/bin/python -m bench.bench_trackers --tracker aruco            # everything
    .venv/bin/python -m bench.bench_trackers --tracker aruco --only speed

* **range**: per distance, 12 views (tilt 0°, 22.5°, 45° × 4 azimuths, marker roll varied);
  an element (or the rig) is "in range" where it is found in ≥ 95 % of them; the reported
  interval is the widest contiguous run of such distances;
* **accuracy**: camera position error (mm) and rotation error (deg) of the rig pose vs
  ground truth by distance, median and 95th percentile (``edge.geometry``);
* **jitter**: static camera, 100 frames with fresh noise, std of camera position (mm) and
  rotation (deg, about the mean) — and the **flip rate**, the share of those frames whose
  rotation is > 10° from the truth;
* **refine**: corner error of each corner refinement method (see :func:`bench_refine`);
* **sim**: the simulator camera on its own trajectory (see :func:`bench_sim`);
* **speed**: per frame at 1280×720 and 1920×1080 (the rig at 0.6 m and 1.5 m), the whole
  ``tracker.track`` vs the raw detector call in the same run (``bench.harness``).
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from bench.harness import Bench
from edge import geometry
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import refine
from edge.markers.synth import add_noise, look_at_pose, render_elements
from edge.rig import RigElement
from edge.types import Frame, Intrinsics

if TYPE_CHECKING:  # bench_labels imports this module: its names for annotations only
    from bench.bench_labels import Artwork

HFOV = 65.0
NOISE = 2.0


@dataclass
class Setup:
    host: PluginHost
    name: str
    options: dict[str, Any]

    def tracker(self) -> Any:
        return self.host.create("tracker", self.name, PluginContext(host=self.host), self.options)

    def art(self, e: RigElement, k: float) -> np.ndarray:
        art: np.ndarray = self.host.marker_family(e.family).artwork(e, k)
        return art


def views(distance: float) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    for tilt in (0.0, 22.5, 45.0):
        for j, az in enumerate((0.0, 90.0, 180.0, 270.0)):
            yield look_at_pose(distance, tilt, azimuth_deg=az + 10.0, roll_deg=25.0 * j)


def bench_range_accuracy(
    s: Setup, distances: np.ndarray, rng: np.random.Generator
) -> dict[str, Any]:
    intr = Intrinsics.from_fov(1024, 768, HFOV)
    tr = s.tracker()
    rig = tr.rig
    names = [e.name for e in rig.elements]
    rows: list[dict[str, Any]] = []
    for d in distances:
        found = {n: 0 for n in [*names, "rig"]}
        pos, rot = [], []
        n = 0
        for R, t in views(float(d)):
            img = add_noise(render_elements(rig.elements, s.art, R, t, intr), NOISE, rng)
            if hasattr(tr, "rig_tracker"):
                tr.rig_tracker.reset()
            tk = tr.track(Frame(img, 0, intr, "bench", n))
            n += 1
            for o in tk.observations:
                if o.element in found:
                    found[o.element] += 1
            if tk.rig_pose is not None:
                found["rig"] += 1
                rp = tk.rig_pose
                pos.append(1000 * geometry.translation_error(-rp.R.T @ rp.t, -R.T @ t))
                rot.append(geometry.rotation_error_deg_matrices(rp.R, R))
        row = {"distance_m": float(d), **{f"rate_{k}": v / n for k, v in found.items()}}
        if pos:
            row.update(
                pos_median_mm=float(np.median(pos)),
                pos_p95_mm=float(np.percentile(pos, 95)),
                rot_median_deg=float(np.median(rot)),
                rot_p95_deg=float(np.percentile(rot, 95)),
            )
        rows.append(row)
        print(
            f"{d:6.3f} m  "
            + "  ".join(f"{k} {row[f'rate_{k}']:4.2f}" for k in [*names, "rig"])
            + (
                f"  pos med {row['pos_median_mm']:7.2f} p95 {row['pos_p95_mm']:7.2f} mm"
                f"  rot med {row['rot_median_deg']:5.2f} p95 {row['rot_p95_deg']:5.2f}°"
                if pos
                else ""
            ),
            flush=True,
        )
    ranges: dict[str, Any] = {}
    for k in [*names, "rig"]:
        ok = [r[f"rate_{k}"] >= 0.95 for r in rows]
        best: tuple[int, int] | tuple[None, None] = (None, None)
        cur: int | None = None
        for i, good in enumerate(ok):
            if good and cur is None:
                cur = i
            if (not good or i == len(ok) - 1) and cur is not None:
                end = i if good else i - 1
                if best[0] is None or end - cur > best[1] - best[0]:
                    best = (cur, end)
                cur = None
        ranges[k] = (
            [rows[best[0]]["distance_m"], rows[best[1]]["distance_m"]]
            if best[0] is not None
            else None
        )
    print("range (>= 95 % of views up to 45°):", ranges)
    tr.close()
    return {"rows": rows, "ranges_m": ranges}


def bench_jitter(
    s: Setup, distance: float, tilt: float, rng: np.random.Generator, frames: int = 100
) -> dict[str, Any]:
    intr = Intrinsics.from_fov(1024, 768, HFOV)
    tr = s.tracker()
    R, t = look_at_pose(distance, tilt, azimuth_deg=30.0)
    clean = render_elements(tr.rig.elements, s.art, R, t, intr)
    P, Q, flips, lost = [], [], 0, 0
    for i in range(frames):
        tk = tr.track(Frame(add_noise(clean, NOISE, rng), i * 33_000_000, intr, "bench", i))
        if tk.rig_pose is None:
            lost += 1
            continue
        rp = tk.rig_pose
        P.append(-rp.R.T @ rp.t)
        Q.append(rp.R)
        flips += geometry.rotation_error_deg_matrices(rp.R, R) > 10.0
    tr.close()
    if not P:
        return {"distance_m": distance, "tilt_deg": tilt, "lost": lost}
    P_all = np.array(P)
    mean_R = Q[0]
    ang = [geometry.rotation_error_deg_matrices(q, mean_R) for q in Q]
    res = {
        "distance_m": distance,
        "tilt_deg": tilt,
        "pos_std_mm": float(1000 * np.sqrt(np.sum(np.var(P_all, axis=0)))),
        "rot_std_deg": float(np.std(ang)),
        "flip_rate": flips / len(P),
        "lost": lost,
    }
    print(
        f"jitter at {distance} m, tilt {tilt}°: position std {res['pos_std_mm']:.3f} mm, "
        f"rotation std {res['rot_std_deg']:.4f}°, flip rate {res['flip_rate']:.3f}, lost {lost}"
    )
    return res


# The label-accuracy grid (issue 29): distances 0.05–6 m × tilts × blurs, the camera of the
# issue's goals (1280×720, 65° horizontal), each view at a random azimuth and roll.
LABEL_DISTANCES = (0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0, 3.0, 4.0, 5.0, 6.0)
LABEL_TILTS = (0.0, 22.5, 45.0)
LABEL_BLURS = (0.0, 0.6, 1.0)  # Gaussian σ, px


def single_rig(name: str) -> tuple[Any, dict[str, Any]]:
    """A one-element rig of a 100 mm single marker for tracker ``name`` (the single-marker
    tail of issue 29): ``DICT_4X4_50`` id 0, ``tag36h11`` id 0 or the Hiro pattern."""
    from bench.bench_labels import HIRO_PATT
    from bench.bench_labels import single_rig as make

    if name == "aruco":
        return make("aruco:DICT_4X4_50", 0), {}
    if name == "apriltag":
        return make("apriltag:tag36h11", 0), {"families": "tag36h11"}
    return make("artoolkit", "hiro", {"pattern": str(HIRO_PATT / "hiro.patt")}), {}


def sheet_artwork(s: Setup, rig: Any, single: bool) -> Artwork:
    """The printed artwork of ``bench.bench_labels`` for ``rig``: OpenCV's
    ``generateImageMarker`` for a single ArUco / AprilTag marker, else the PNG ``watchpose
    marker make`` writes (the Nestmarkers, the Hiro pattern), on a white A4 page."""
    from bench.bench_labels import SINGLE_SIDE_M, opencv_marker, printed_sheet

    if single and s.name == "aruco":
        return opencv_marker(cv2.aruco.DICT_4X4_50, 0, SINGLE_SIDE_M)
    if single and s.name == "apriltag":
        return opencv_marker(cv2.aruco.DICT_APRILTAG_36h11, 0, SINGLE_SIDE_M)
    return printed_sheet(rig, s.host)


def label_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median, p95 and max of the camera position error (% of the distance) and the
    rotation error (deg) over ``rows`` with a pose; the predicted σ against the real error:
    the share of position errors within 2 ``position_std_pct`` (and rotation errors within
    2 ``rotation_std_deg``), and median σ / median error; the share the tracking gate keeps
    (:data:`edge.collection.gates.GateLimits` defaults) and the worst error it keeps."""
    from edge.collection.gates import GateLimits

    lim = GateLimits()
    posed = [r for r in rows if r.get("pos_pct") is not None]
    out: dict[str, Any] = {"views": len(rows), "posed": len(posed)}
    if not posed:
        return out
    e = np.array([r["pos_pct"] for r in posed])
    q = np.array([r["rot_deg"] for r in posed])
    sp = np.array([r["position_std_pct"] for r in posed])
    sq = np.array([r["rotation_std_deg"] for r in posed])
    kept = [
        r
        for r in posed
        if r["reliability"] >= lim.min_reliability
        and r["reprojection_error"] <= lim.max_reprojection_error_px
        and not r["rotation_std_deg"] > lim.max_rotation_std_deg
        and not r["position_std_pct"] > getattr(lim, "max_position_std_pct", np.inf)
    ]
    ke = [r["pos_pct"] for r in kept]
    out.update(
        pos_median_pct=float(np.median(e)),
        pos_p95_pct=float(np.percentile(e, 95)),
        pos_max_pct=float(e.max()),
        rot_median_deg=float(np.median(q)),
        rot_p95_deg=float(np.percentile(q, 95)),
        rot_max_deg=float(q.max()),
        pos_within_2sigma=float(np.mean(e <= 2 * sp)),
        rot_within_2sigma=float(np.mean(q <= 2 * sq)),
        pos_sigma_over_error=float(np.median(sp) / max(float(np.median(e)), 1e-12)),
        rot_sigma_over_error=float(np.median(sq) / max(float(np.median(q)), 1e-12)),
        kept_share=len(kept) / len(rows),
        kept_pos_median_pct=float(np.median(ke)) if ke else None,
        kept_pos_max_pct=float(np.max(ke)) if ke else None,
    )
    return out


def _label_line(key: str, st: dict[str, Any]) -> str:
    if not st.get("posed"):
        return f"{key:>10}  {st['views']:4d} views, no pose"
    kp = st["kept_pos_max_pct"]
    return (
        f"{key:>10}  {st['posed']:3d}/{st['views']:<3d} pos % med {st['pos_median_pct']:6.3f} "
        f"p95 {st['pos_p95_pct']:7.3f} max {st['pos_max_pct']:8.3f}  rot ° med "
        f"{st['rot_median_deg']:6.3f} p95 {st['rot_p95_deg']:6.3f} max {st['rot_max_deg']:7.2f}"
        f"  in 2σ pos {st['pos_within_2sigma']:4.2f} rot {st['rot_within_2sigma']:4.2f}"
        f"  σ/err pos {st['pos_sigma_over_error']:5.2f} rot {st['rot_sigma_over_error']:5.2f}"
        f"  kept {st['kept_share']:4.2f}" + (f" (max {kp:.3f} %)" if kp is not None else "")
    )


def bench_labels_truth(
    s: Setup,
    rng: np.random.Generator,
    per_cell: int = 2,
    single: bool = False,
    distances: tuple[float, ...] = LABEL_DISTANCES,
    size: tuple[int, int] = (1280, 720),
    renderer: str = "sheet",
) -> dict[str, Any]:
    """Every tracker's rig pose against the exact truth by distance, tilt and blur
    (:data:`LABEL_DISTANCES` × :data:`LABEL_TILTS` × :data:`LABEL_BLURS`, ``per_cell``
    views each at a random azimuth and roll; tracker reset per view): median, p95 and max
    of the camera position error in % of the distance and of the rotation error, the
    predicted σ (``RigPose.position_std_pct``, ``rotation_std_deg``) against the real
    error, and what the tracking gate keeps (:func:`label_stats`). ``single``: a 100 mm
    single marker (:func:`single_rig`) instead of the tracker's Nestmarker. ``renderer``:
    ``sheet`` — the printed artwork warped by the exact homography, 4× super-sampled from
    mip levels (``bench.bench_labels.render``, :func:`sheet_artwork`), or ``synth`` — the
    project's :func:`edge.markers.synth.render_elements`."""
    from edge.host.hookspecs import PluginContext as Ctx

    intr = Intrinsics.from_fov(size[0], size[1], HFOV)
    if single:
        rig, extra = single_rig(s.name)
        tr = s.host.create("tracker", s.name, Ctx(host=s.host, rig=rig), {**s.options, **extra})
    else:
        tr = s.tracker()
    sheet = sheet_artwork(s, tr.rig, single) if renderer == "sheet" else None
    rows: list[dict[str, Any]] = []
    for d in distances:
        for tilt in LABEL_TILTS:
            for blur in LABEL_BLURS:
                for _ in range(per_cell):
                    R, t = look_at_pose(
                        float(d), tilt, float(rng.uniform(0, 360)), float(rng.uniform(0, 360))
                    )
                    if sheet is not None:
                        from bench.bench_labels import render

                        img = render(sheet, R, t, intr, blur, rng)
                    else:
                        img = render_elements(tr.rig.elements, s.art, R, t, intr)
                        if blur > 0:
                            img = cv2.GaussianBlur(img, (0, 0), blur)
                        img = add_noise(img, NOISE, rng)
                    if hasattr(tr, "rig_tracker"):
                        tr.rig_tracker.reset()
                    rp = tr.track(Frame(img, 0, intr, "bench", len(rows))).rig_pose
                    row: dict[str, Any] = {
                        "distance_m": float(d),
                        "tilt_deg": tilt,
                        "blur_px": blur,
                    }
                    if rp is not None:
                        c_est, c = -rp.R.T @ rp.t, -R.T @ t
                        row.update(
                            pos_pct=100 * float(np.linalg.norm(c_est - c) / np.linalg.norm(c)),
                            rot_deg=geometry.rotation_error_deg_matrices(rp.R, R),
                            # (nan on a tree from before issue 29, for its "before" figures)
                            position_std_pct=getattr(rp, "position_std_pct", np.nan),
                            rotation_std_deg=rp.rotation_std_deg,
                            reliability=rp.reliability,
                            reprojection_error=rp.reprojection_error,
                            elements=list(rp.elements),
                        )
                    rows.append(row)
    tr.close()
    what = "single 100 mm marker" if single else "Nestmarker"
    print(f"labels: {s.name} tracker, {what}, {renderer} renders, {size[0]}x{size[1]}, "
          f"{len(rows)} views")  # fmt: skip
    out: dict[str, Any] = {"rows": rows}
    for key, values in (
        ("distance_m", distances),
        ("tilt_deg", LABEL_TILTS),
        ("blur_px", LABEL_BLURS),
    ):
        table = {}
        for v in values:
            st = label_stats([r for r in rows if r[key] == v])
            table[str(v)] = st
            print(_label_line(f"{v:g}{key.rsplit('_', 1)[1]}", st))
        out[f"by_{key}"] = table
    out["all"] = label_stats(rows)
    print(_label_line("all", out["all"]))
    for lo, hi in ((0.3, 2.0), (3.0, 3.0), (4.0, 6.0)):
        sub = [r for r in rows if lo <= r["distance_m"] <= hi and r["blur_px"] <= 1.0]
        out[f"{lo:g}-{hi:g}m"] = st = label_stats(sub)
        print(_label_line(f"{lo:g}-{hi:g}m", st))
    return out


def raw_detector(name: str, tracker: Any) -> Callable[[np.ndarray], object] | None:
    """The raw detector call the tracker is compared with."""
    if name == "aruco":
        det = cv2.aruco.ArucoDetector(tracker.dictionary, tracker.params)
        return lambda g: det.detectMarkers(g)
    raw = getattr(tracker, "raw_detect", None)
    return raw


def cpu_ms(fn: Callable[[], object], repeat: int) -> float:
    """Median process CPU time of ``fn()`` in ms (batches of 5 calls: process_time has a
    coarse tick on some systems)."""
    for _ in range(3):
        fn()
    samples = []
    for _ in range(max(1, repeat // 5)):
        t0 = time.process_time()
        for _ in range(5):
            fn()
        samples.append((time.process_time() - t0) / 5)
    return 1e3 * float(np.median(samples))


def bench_speed(s: Setup, rng: np.random.Generator, repeat: int = 40) -> list[dict[str, Any]]:
    out = []
    for (w, h), d in (((1280, 720), 0.6), ((1920, 1080), 1.5)):
        intr = Intrinsics.from_fov(w, h, HFOV)
        tr = s.tracker()
        R, t = look_at_pose(d, 30.0, azimuth_deg=40.0)
        img = add_noise(render_elements(tr.rig.elements, s.art, R, t, intr), NOISE, rng)
        frame = Frame(img, 0, intr, "bench", 0)
        b = Bench(f"{s.name} tracker speed at {w}x{h}")
        raw = raw_detector(s.name, tr)
        base = (
            b.time("raw detector", functools.partial(raw, frame.gray), repeat=repeat)
            if raw
            else None
        )
        whole = b.time(
            "tracker.track (detect+pose+rig)",
            functools.partial(tr.track, frame),
            repeat=repeat,
            baseline=base,
        )
        b.report()
        # CPU time of this process (all threads): far less sensitive than wall-clock time
        # to the other jobs sharing the machine
        cpu_raw = cpu_ms(functools.partial(raw, frame.gray), repeat) if raw else None
        cpu_track = cpu_ms(functools.partial(tr.track, frame), repeat)
        cpu_ratio = cpu_track / cpu_raw if cpu_raw else None
        print(
            f"CPU time per frame: raw {cpu_raw:.3f} ms, track {cpu_track:.3f} ms, "
            f"ratio {cpu_ratio:.2f}x"
            if cpu_raw
            else f"CPU time per frame: track {cpu_track:.3f} ms"
        )
        out.append(
            {
                "size": [w, h],
                "raw_ms": base.median_ms if base else None,
                "track_ms": whole.median_ms,
                "ratio": whole.ratio,
                "cpu_raw_ms": cpu_raw,
                "cpu_track_ms": cpu_track,
                "cpu_ratio": cpu_ratio,
            }
        )
        tr.close()
    return out


def bench_refine(s: Setup, rng: np.random.Generator, views_n: int = 40) -> dict[str, Any]:
    """Corner error (px) of each ``edge.markers.refine.refine_corners`` method vs the exact
    projection, on the tracker's own unrefined detections (needs ``tracker.detect`` and a
    ``refine`` option), 40 random views 0.2–1.5 m, tilt 0–45°, blur σ 0.3–1.2 px, noise."""

    intr = Intrinsics.from_fov(1024, 768, HFOV)
    tr = s.host.create(
        "tracker", s.name, PluginContext(host=s.host), {**s.options, "refine": "none"}
    )
    errs: dict[str, list[float]] = {m: [] for m in refine.REFINE_METHODS}
    cpu = dict.fromkeys(refine.REFINE_METHODS, 0.0)
    quads = 0
    for _ in range(views_n):
        R, t = look_at_pose(
            float(rng.uniform(0.2, 1.5)),
            float(rng.uniform(0, 45)),
            float(rng.uniform(0, 360)),
            float(rng.uniform(0, 360)),
        )
        img = render_elements(tr.rig.elements, s.art, R, t, intr)
        img = add_noise(cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.3, 1.2))), NOISE, rng)
        for det in tr.detect(img):
            el = tr.rig.find(det.family, det.marker_id)
            if el is None:
                continue
            truth = cv2.projectPoints(el.corners_mcs(), cv2.Rodrigues(R)[0], t, intr.K, intr.dist)[
                0
            ].reshape(4, 2)
            quads += 1
            for m in refine.REFINE_METHODS:
                t0 = time.process_time()
                out = refine.refine_corners(img, det.corners, m)
                cpu[m] += time.process_time() - t0
                errs[m] += list(np.linalg.norm(out - truth, axis=1))
    res = {}
    for m in refine.REFINE_METHODS:
        e = np.array(errs[m])
        res[m] = {
            "median_px": float(np.median(e)),
            "p95_px": float(np.percentile(e, 95)),
            "cpu_ms_per_quad": 1e3 * cpu[m] / max(quads, 1),
        }
        print(
            f"refine {m:7s} on {quads} quads: corner error median {res[m]['median_px']:.3f} px, "
            f"p95 {res[m]['p95_px']:.3f} px, CPU {res[m]['cpu_ms_per_quad']:.3f} ms/quad"
        )
    return res


def bench_sim(
    s: Setup, frames: int = 60, seed: int = 1, trajectory: str = "traditional"
) -> dict[str, Any]:
    """The ``sim`` camera (blur, noise, exposure, textured scene) on its own trajectory:
    share of frames with a visible element that give a rig pose, per-element detection
    rate where visible, camera position error (mm) vs the simulator's truth, CPU/frame."""
    cam = s.host.create(
        "camera",
        "sim",
        PluginContext(host=s.host),
        {"frames": frames, "seed": seed, "trajectory": trajectory},
    )
    cam.open()
    rig = cam.scene.rigs[0].rig
    tr = s.host.create("tracker", s.name, PluginContext(host=s.host, rig=rig), s.options)
    seen: dict[str, list[int]] = {}
    visible = tracked = 0
    errs: list[float] = []
    cpu = 0.0
    for f in iter(cam.read, None):
        vis = {k.split("/", 1)[1] for k, e in f.truth["elements"].items() if e["visible"]}
        t0 = time.process_time()
        tk = tr.track(f)
        cpu += time.process_time() - t0
        found = {o.element for o in tk.observations}
        for name in vis:
            seen.setdefault(name, [0, 0])
            seen[name][0] += name in found
            seen[name][1] += 1
        if vis:
            visible += 1
            tracked += tk.rig_pose is not None
        if tk.rig_pose is not None:
            gt = f.truth["rigs"][rig.name]
            rp = tk.rig_pose
            errs.append(1000 * geometry.translation_error(-rp.R.T @ rp.t, -gt["R"].T @ gt["t"]))
    cam.close()
    tr.close()
    res = {
        "frames": frames,
        "visible_frames": visible,
        "tracked_frames": tracked,
        "element_found_where_visible": {k: f"{a}/{b}" for k, (a, b) in seen.items()},
        "pos_median_mm": float(np.median(errs)) if errs else None,
        "pos_p95_mm": float(np.percentile(errs, 95)) if errs else None,
        "cpu_ms_per_frame": 1e3 * cpu / max(frames, 1),
    }
    print(f"sim ({trajectory}, seed {seed}, options {s.options}): {res}")
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tracker", default="aruco")
    p.add_argument(
        "--only", choices=["range", "jitter", "speed", "refine", "sim", "labels"], action="append"
    )
    p.add_argument("--per-cell", type=int, default=2, help="labels: views per cell")
    p.add_argument("--single", action="store_true", help="labels: a single 100 mm marker")
    p.add_argument("--distances", help="labels: comma-separated distances (m)")
    p.add_argument("--renderer", choices=["sheet", "synth"], default="sheet", help="labels")
    p.add_argument("-o", "--option", action="append", default=[], metavar="KEY=JSON")
    p.add_argument("--json", metavar="FILE", help="write all figures as JSON")
    args = p.parse_args(argv)
    opts = {k: json.loads(v) for k, v in (o.split("=", 1) for o in args.option)}
    s = Setup(PluginHost(), args.tracker, opts)
    rng = np.random.default_rng(0)
    parts = args.only or ["range", "jitter", "speed", "refine", "sim", "labels"]
    result: dict[str, Any] = {"tracker": args.tracker, "options": opts}
    if "range" in parts:
        dists = np.round(np.geomspace(0.05, 6.0, 22), 3)
        result["range"] = bench_range_accuracy(s, dists, rng)
    if "jitter" in parts:
        result["jitter"] = [
            bench_jitter(s, d, tilt, rng) for d, tilt in ((0.5, 30.0), (1.0, 30.0), (2.0, 15.0))
        ]
    if "speed" in parts:
        result["speed"] = bench_speed(s, rng)
    if "refine" in parts:
        result["refine"] = bench_refine(s, np.random.default_rng(1))
    if "sim" in parts:
        result["sim"] = bench_sim(s)
    if "labels" in parts:
        label_dists = (
            tuple(float(v) for v in args.distances.split(","))
            if args.distances
            else LABEL_DISTANCES
        )
        result["labels"] = bench_labels_truth(
            s, np.random.default_rng(29), args.per_cell, args.single, label_dists,
            renderer=args.renderer,
        )  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
