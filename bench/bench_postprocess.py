"""Benchmarks of post-processing (issue 11). Run from the repository root::

    .venv/bin/python -m bench.bench_postprocess --only inpaint --views 50     # per distance
    .venv/bin/python -m bench.bench_postprocess --only zoom
    .venv/bin/python -m bench.bench_postprocess --only throughput --images 2000
    .venv/bin/python -m bench.bench_postprocess --json out.json --pictures docs/img

Sections:

* ``inpaint`` — ``--views`` simulated views at each of 0.5, 1 and 2 m from the marker
  (pump-room, 1024×768, sensor noise on, exposure locked), each with the simulator's
  marker-free twin; every method fills the sample's marker mask; PSNR and SSIM inside the
  mask against the twin, time per image (median), and whether any of the three trackers
  (aruco, apriltag, artoolkit, each with its own default Nestmarker and with the scene's
  rig) still finds a marker. ``--patchmatch-views`` limits PyPatchMatch (seconds an
  image) to that many views per distance.
* ``zoom`` — the forward-move zoom's label error against the exact (focal-scaled)
  version, on the same views: the marker corners as the exact zoom shows them, solved
  with the original intrinsics (``SOLVEPNP_IPPE_SQUARE``, what an error-free tracker
  reports), against the moved label: rotation (°), position (mm, % of distance); and the
  largest per-corner image gap (px) of the label, for zooms 1.11–1.67.
* ``pictures`` — only the sample pictures of ``inpaint`` (``--pictures DIR``).
* ``retrack`` — rotation labels against tracking the rotated image, per distance
  (median and 90th percentile of the rotation and position disagreement).
* ``throughput`` — a simulated dataset of ``--images`` raw images (640×480 PNG;
  ``--unique`` distinct views repeated, so that rendering does not dominate the setup),
  post-processed with the CLI defaults (Telea, 4 rotations × 4 zooms, JPEG q90) serially
  (the baseline), on 1 and 2 local workers and on a local Ray with 2 CPUs: samples/s,
  output images/s, GB written, the ratio to the serial run; then a run killed (SIGKILL)
  half-way and resumed, which must do only the rest.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.harness import imread
from bench.simdata import make_dataset
from edge import geometry
from edge.dataset import Dataset, ball_centre, frame_to_mcs
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.postprocess.augment import View, augment, object_depth
from edge.postprocess.inpaint import InpaintSettings, inpaint
from edge.postprocess.mask import cam_from_mcs, marker_mask
from edge.postprocess.quality import psnr_in, ssim_in
from edge.rig import Rig
from edge.types import Frame, Intrinsics

DISTANCES = [0.5, 1.0, 2.0]
METHODS = ["telea", "ns", "exemplar", "patchmatch"]
TRACKERS = ("aruco", "apriltag", "artoolkit")


SPARE_VIEWS = 1.6  # candidates rendered per wanted view: some are not tracked at 1-2 m


def camera_and_rig(ds: Dataset) -> tuple[Intrinsics, Rig]:
    """The intrinsics and rig of a dataset this bench made (its manifest has both)."""
    if ds.intrinsics is None or ds.rig is None:
        raise RuntimeError(f"{ds.root}: a bench dataset without intrinsics or rig")
    return ds.intrinsics, ds.rig


def views_dataset(
    work: Path, per_distance: int, host: PluginHost
) -> tuple[Dataset, Path, list[tuple[int, Any, float]]]:
    """The benchmark's views: ``(dataset, truth folder, [(i, record, distance m)])``, the
    first ``per_distance`` *tracked* views at each distance (more candidates are rendered
    than wanted, since the tracker misses some at 1-2 m as collection would)."""
    root, truth = work / f"views-{per_distance}", work / f"views-{per_distance}-truth"
    if not (root / "manifest.json").exists():
        make_dataset(
            root,
            DISTANCES,
            math.ceil(per_distance * SPARE_VIEWS),
            width=1024,
            height=768,
            truth_dir=truth,
            host=host,
            seed=7,
        )
    ds = Dataset.open(root)
    dist = {
        o["index"]: o["distance_m"]
        for o in map(json.loads, (truth / "truth.jsonl").read_text().splitlines())
    }
    chosen: list[tuple[int, Any, float]] = []
    count: dict[float, int] = {}
    for i, rec in enumerate(ds):
        d = dist[rec.index]
        if count.get(d, 0) < per_distance:
            count[d] = count.get(d, 0) + 1
            chosen.append((i, rec, d))
    short = {d: n for d, n in count.items() if n < per_distance}
    if short or len(count) < len(DISTANCES):
        raise SystemExit(f"tracked views per distance {count}: fewer than {per_distance}")
    return ds, truth, chosen


def bench_inpaint(args: argparse.Namespace, work: Path, host: PluginHost) -> dict[str, Any]:
    ds, truth, chosen = views_dataset(work, args.views, host)
    trackers = {
        n: host.create("tracker", n, PluginContext(host=host, intrinsics=ds.intrinsics), {})
        for n in TRACKERS
    }
    trackers["scene rig"] = host.create(
        "tracker", "aruco", PluginContext(host=host, rig=ds.rig, intrinsics=ds.intrinsics), {}
    )
    rows: dict[tuple[str, float], dict[str, list[Any]]] = {}
    pictures: dict[str, list[Any]] = {}
    count: dict[float, int] = {}
    for i, rec, d in chosen:
        count[d] = count.get(d, 0) + 1
        img = ds.load_image(i)
        clean = imread(str(truth / "clean" / f"{rec.index:06d}.png"))
        R_cm, t_cm = cam_from_mcs(
            rec.sample.pose, *frame_to_mcs(ds.manifest, rec.sample.pose_frame)
        )
        mask = marker_mask(*camera_and_rig(ds), R_cm, t_cm, extra_px=rec.sample.reprojection_error)
        for method in METHODS:
            if method == "patchmatch" and count[d] > args.patchmatch_views:
                continue
            t0 = time.perf_counter()
            out = inpaint(img, mask, InpaintSettings(method=method), ds.intrinsics, (R_cm, t_cm))
            dt = time.perf_counter() - t0
            found = 0
            for trk in trackers.values():
                if hasattr(trk, "rig_tracker"):
                    trk.rig_tracker.reset()
                found += len(trk.track(Frame(out, 0, ds.intrinsics, "bench", 0)).observations)
            r = rows.setdefault((method, d), {"psnr": [], "ssim": [], "ms": [], "found": []})
            r["psnr"].append(psnr_in(mask, out, clean))
            r["ssim"].append(ssim_in(mask, out, clean))
            r["ms"].append(dt * 1e3)
            r["found"].append(found)
            if count[d] == 1:
                pictures.setdefault(f"{d:g}", []).append((method, out, mask))
        if count[d] == 1:
            pictures.setdefault(f"{d:g}", []).insert(0, ("raw", img, mask))
            pictures[f"{d:g}"].append(("clean render", clean, mask))
    for trk in trackers.values():
        trk.close()
    print(f"\n== inpainting inside the marker mask vs the marker-free render ({len(chosen)} views)")
    print(
        f"{'method':<11}{'dist m':>7}{'views':>6}{'PSNR dB':>9}{'SSIM':>7}{'ms/img':>8}{'markers found':>15}"
    )
    table = []
    for (method, d), r in sorted(rows.items(), key=lambda kv: (METHODS.index(kv[0][0]), kv[0][1])):
        row = {
            "method": method,
            "distance_m": d,
            "views": len(r["psnr"]),
            "psnr_db_median": statistics.median(r["psnr"]),
            "ssim_median": statistics.median(r["ssim"]),
            "ms_median": statistics.median(r["ms"]),
            "views_with_a_marker_found": int(sum(1 for f in r["found"] if f)),
        }
        table.append(row)
        print(f"{method:<11}{d:>7g}{row['views']:>6}{row['psnr_db_median']:>9.2f}{row['ssim_median']:>7.3f}"
              f"{row['ms_median']:>8.0f}{row['views_with_a_marker_found']:>15}")  # fmt: skip
    if args.pictures:
        write_pictures(Path(args.pictures), pictures)
    return {"inpaint": table}


def bench_pictures(args: argparse.Namespace, work: Path, host: PluginHost) -> dict[str, Any]:
    """Only the sample pictures of ``inpaint`` (the first view at each distance)."""
    ds, truth, chosen = views_dataset(work, args.views, host)
    pictures: dict[str, list[Any]] = {}
    for i, rec, d in chosen:
        key = f"{d:g}"
        if key in pictures:
            continue
        img = ds.load_image(i)
        R_cm, t_cm = cam_from_mcs(
            rec.sample.pose, *frame_to_mcs(ds.manifest, rec.sample.pose_frame)
        )
        mask = marker_mask(*camera_and_rig(ds), R_cm, t_cm, extra_px=rec.sample.reprojection_error)
        items = [("raw", img, mask)]
        for method in METHODS:
            items.append(
                (
                    method,
                    inpaint(img, mask, InpaintSettings(method=method), ds.intrinsics, (R_cm, t_cm)),
                    mask,
                )
            )
        items.append(("clean render", imread(str(truth / "clean" / f"{rec.index:06d}.png")), mask))
        pictures[key] = items
    write_pictures(Path(args.pictures or "docs/img"), pictures)
    return {}


def write_pictures(folder: Path, pictures: dict[str, list[Any]]) -> None:
    """One strip per distance: raw, each method, clean render (crops around the marker)."""
    folder.mkdir(parents=True, exist_ok=True)
    for d, items in pictures.items():
        mask = items[0][2]
        ys, xs = np.nonzero(mask)
        cy, cx = int(ys.mean()), int(xs.mean())
        half = int(max(np.ptp(ys), np.ptp(xs)) * 0.9) + 20
        crops = []
        for label, img, _ in items:
            h, w = img.shape[:2]
            y0, x0 = max(0, cy - half), max(0, cx - half)
            c = cv2.resize(
                img[y0 : min(h, cy + half), x0 : min(w, cx + half)],
                (200, 200),
                interpolation=cv2.INTER_AREA,
            )
            cv2.putText(
                c, label, (5, 192), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA
            )
            crops.append(c)
        cv2.imwrite(
            str(folder / f"postprocess-inpaint-{d}m.jpg"),
            np.hstack(crops),
            [cv2.IMWRITE_JPEG_QUALITY, 85],
        )


def bench_zoom(args: argparse.Namespace, work: Path, host: PluginHost) -> dict[str, Any]:
    ds, _, chosen = views_dataset(work, args.views, host)
    K, rig = camera_and_rig(ds)
    big = rig.element("big").corners_mcs()
    zooms = [1.0 / 0.9, 1.25, 1.0 / 0.7, 1.0 / 0.6]
    out = []
    print("\n== forward-move zoom: label error against the exact (focal-scaled) zoom")
    print(
        f"{'zoom':>6}{'views':>6}{'rot° med':>9}{'rot° max':>9}{'pos mm med':>11}{'pos % med':>10}{'corner px max':>14}"
    )
    for s in zooms:
        rot, pos, pct, gap = [], [], [], []
        for _, rec, _ in chosen:
            pose = rec.sample.pose
            depth = object_depth(pose, ball_centre(ds.manifest, rec.sample.pose_frame))
            R, t = pose.as_cam_marker()
            px, _ = cv2.projectPoints(big, cv2.Rodrigues(R)[0], t, K.K, K.dist)
            c = K.K[:2, 2]
            zoomed = (px.reshape(-1, 2) - c) * s + c
            w, h = K.size
            if not np.all((zoomed > 0) & (zoomed < [w - 1, h - 1])):
                continue
            label = augment(View(np.zeros((2, 2), np.uint8), K, pose), 0.0, s, "pose", depth).pose
            _ok, rv, tv = cv2.solvePnP(
                np.ascontiguousarray(big),
                np.ascontiguousarray(zoomed),
                K.K,
                K.dist,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            seen = geometry.rodrigues(rv.ravel())
            from edge.types import CameraPose

            seen_pose = CameraPose.from_cam_marker(seen, tv.ravel())
            rot.append(geometry.rotation_error_deg(seen_pose.quaternion, label.quaternion))
            e = geometry.translation_error(seen_pose.position, label.position)
            pos.append(e * 1e3)
            pct.append(100 * e / float(np.linalg.norm(label.position)))
            Rl, tl = label.as_cam_marker()
            lp, _ = cv2.projectPoints(big, cv2.Rodrigues(Rl)[0], tl, K.K, K.dist)
            gap.append(float(np.max(np.linalg.norm(lp.reshape(-1, 2) - zoomed, axis=1))))
        row = {
            "zoom": s,
            "views": len(rot),
            "rotation_deg_median": statistics.median(rot),
            "rotation_deg_max": max(rot),
            "position_mm_median": statistics.median(pos),
            "position_pct_median": statistics.median(pct),
            "corner_gap_px_max": max(gap),
        }
        out.append(row)
        print(f"{s:>6.2f}{len(rot):>6}{row['rotation_deg_median']:>9.2f}{row['rotation_deg_max']:>9.2f}"
              f"{row['position_mm_median']:>11.1f}{row['position_pct_median']:>10.2f}{row['corner_gap_px_max']:>14.1f}")  # fmt: skip
    return {"zoom": out}


ROLLS_DEG = (-10.0, -5.0, 5.0, 10.0)


def rolled_renders(
    chosen: list[tuple[int, Any, float]], per_distance: int, host: PluginHost
) -> dict[tuple[int, float], np.ndarray]:
    """The simulator's render of every chosen view with the camera itself rolled about its
    optical axis by each of :data:`ROLLS_DEG` (``R_world←cam · Rz(+θ)``, what
    :func:`augment` claims its output is): the same scene, camera and noise settings as
    :func:`views_dataset`. Keyed ``(dataset index, angle)``."""
    from bench.simdata import MarkerViews, marker_views
    from plugins.sim.camera import SimCamera
    from plugins.sim.scene import Scene, load_rig

    sc = Scene.load("pump-room").with_primary_rig(load_rig("aruco"))
    views = marker_views(sc.layout(), DISTANCES, math.ceil(per_distance * SPARE_VIEWS), seed=7)
    poses, keys = [], []
    for i, rec, _ in chosen:
        R, p, _ = views[rec.sample.frame_index]
        for angle in ROLLS_DEG:
            poses.append((R @ geometry.rodrigues([0.0, 0.0, math.radians(angle)]), p))
            keys.append((i, angle))
    cam = SimCamera.with_scene(PluginContext(host=host), sc, MarkerViews(poses), width=1024,
                               height=768, auto_exposure=False, noise=True, seed=7)  # fmt: skip
    cam.open()
    out = {}
    try:
        for key in keys:
            frame = cam.read()
            assert frame is not None  # one frame per view
            out[key] = frame.image
    finally:
        cam.close()
    return out


def bench_retrack(args: argparse.Namespace, work: Path, host: PluginHost) -> dict[str, Any]:
    """Rotation labels against re-tracking, per distance: the augmented image, and — the
    floor — the simulator's render of the camera really rolled by the same angle, both
    tracked and compared with the same label (the augmentation applied to the tracked
    pose of the original). Where the two agree equally badly, the limit is the tracker's
    repeatability on another pixel grid, not the label."""
    ds, _, chosen = views_dataset(work, args.views, host)
    trk = host.create(
        "tracker", "aruco", PluginContext(host=host, rig=ds.rig, intrinsics=ds.intrinsics), {}
    )
    real = rolled_renders(chosen, args.views, host)

    def disagreement(image: np.ndarray, label: Any) -> tuple[float, float] | None:
        trk.rig_tracker.reset()
        tk = trk.track(Frame(image, 0, ds.intrinsics, "bench", 0))
        if tk.rig_pose is None:
            return None
        got = tk.rig_pose.camera_pose()
        rot = geometry.rotation_error_deg(got.quaternion, label.quaternion)
        dist = float(np.linalg.norm(label.position))
        return rot, 100 * geometry.translation_error(got.position, label.position) / dist

    by_d: dict[float, dict[str, dict[str, list[Any]]]] = {}
    for i, rec, d in chosen:
        view = View(ds.load_image(i), camera_and_rig(ds)[0], rec.sample.pose)
        for angle in ROLLS_DEG:
            out = augment(view, angle)
            for kind, image in (("augmented", out.image), ("real roll", real[(i, angle)])):
                r = by_d.setdefault(d, {}).setdefault(kind, {"rot": [], "pos": [], "lost": []})
                e = disagreement(image, out.pose)
                if e is None:
                    r["lost"].append(1)
                    continue
                r["rot"].append(e[0])
                r["pos"].append(e[1])
    trk.close()
    print("\n== rotation labels vs re-tracking (aruco; ±5°, ±10°): the augmented image, and the"
          " camera really rolled (simulator)")  # fmt: skip
    print(f"{'dist m':>7} {'image':<10}{'images':>7}{'rot° med':>9}{'rot° p90':>9}"
          f"{'pos % med':>10}{'pos % p90':>10}{'lost':>6}")  # fmt: skip
    rows = []
    p90 = lambda v: v[min(len(v) - 1, int(0.9 * len(v)))]  # noqa: E731
    for d, kinds in sorted(by_d.items()):
        for kind, r in kinds.items():
            rot, pos = sorted(r["rot"]), sorted(r["pos"])
            row = {"distance_m": d, "image": kind, "images": len(rot),
                   "rotation_deg_median": statistics.median(rot), "rotation_deg_p90": p90(rot),
                   "position_pct_median": statistics.median(pos), "position_pct_p90": p90(pos),
                   "lost": len(r["lost"])}  # fmt: skip
            rows.append(row)
            print(f"{d:>7g} {kind:<10}{len(rot):>7}{row['rotation_deg_median']:>9.3f}"
                  f"{row['rotation_deg_p90']:>9.3f}{row['position_pct_median']:>10.3f}"
                  f"{row['position_pct_p90']:>10.3f}{row['lost']:>6}")  # fmt: skip
    return {"retrack": rows}


def throughput_dataset(work: Path, n: int, unique: int, host: PluginHost) -> Path:
    """``n`` raw samples made of ``unique`` rendered views repeated (poses and images)."""
    base = work / f"raw-{unique}"
    if not (base / "manifest.json").exists():
        make_dataset(base, DISTANCES, max(1, unique // 3), host=host, seed=3)
    root = work / f"raw-{n}"
    if (root / "manifest.json").exists():
        return root
    src = Dataset.open(base)
    shutil.copytree(base, root, ignore=shutil.ignore_patterns("images", "samples.jsonl", ".lock"))
    (root / "images").mkdir()
    lines = [json.loads(ln) for ln in (base / "samples.jsonl").read_text().splitlines()]
    out = []
    for k in range(n):
        obj = dict(lines[k % len(lines)])
        name = f"images/{k:06d}.png"
        os.link(base / obj["image"], root / name)
        obj.update(index=k, image=name, t_ns=int(obj["t_ns"]) + k)
        out.append(json.dumps(obj) + "\n")
    (root / "samples.jsonl").write_text("".join(out))
    assert len(Dataset.open(root)) == n and len(src)
    return root


def bench_throughput(args: argparse.Namespace, work: Path, host: PluginHost) -> dict[str, Any]:
    root = throughput_dataset(work, args.images, args.unique, host)
    cli = [sys.executable, "-m", "edge.cli", "--log-level", "warning", "postprocess", str(root)]
    results = []
    runs = [
        ("serial", ["--workers", "1"]),
        ("local, 2 workers", ["--workers", "2"]),
        ("ray, 2 CPUs", ["--engine", "ray", "--workers", "2"]),
    ]
    for label, extra in runs:
        out = work / f"out-{label.split(',')[0]}"
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        subprocess.run([*cli, "--out", str(out), *extra], check=True)
        wall = time.perf_counter() - t0
        m = json.loads((out / "manifest.json").read_text())["postprocess"]
        run = m["runs"][-1]
        results.append(
            {
                "run": label,
                "samples": args.images,
                "outputs": m["outputs"],
                "wall_s": wall,
                "samples_per_s": args.images / wall,
                "outputs_per_s": m["outputs"] / wall,
                "gb_written": run["bytes_written"] / 1e9,
            }
        )
    base = results[0]["wall_s"]
    print(f"\n== post-processing throughput, {args.images} raw 640x480 images (CLI defaults)")
    print(f"{'run':<20}{'wall s':>8}{'samples/s':>10}{'images/s':>9}{'GB':>7}{'vs serial':>10}")
    for r in results:
        r["speedup_vs_serial"] = base / r["wall_s"]
        print(f"{r['run']:<20}{r['wall_s']:>8.1f}{r['samples_per_s']:>10.2f}{r['outputs_per_s']:>9.1f}"
              f"{r['gb_written']:>7.2f}{r['speedup_vs_serial']:>9.2f}x")  # fmt: skip
    # kill -9 half-way, then resume
    out = work / "out-killed"
    shutil.rmtree(out, ignore_errors=True)
    progress = out / ".postprocess" / "done.jsonl"
    proc = subprocess.Popen([*cli, "--out", str(out), "--workers", "2", "--no-progress"])
    while proc.poll() is None:
        if progress.exists() and progress.read_bytes().count(b"\n") >= args.images // 2:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    at_kill = progress.read_bytes().count(b"\n")
    done = subprocess.run(
        [*cli, "--out", str(out), "--workers", "2", "--no-progress"],
        check=True,
        capture_output=True,
        text=True,
    )
    print(f"killed (SIGKILL) after {at_kill} samples; the re-run: {done.stdout.strip()}")
    same = (out / "samples.jsonl").read_bytes() == (
        work / "out-serial" / "samples.jsonl"
    ).read_bytes()
    print(f"journal after resume identical to the serial run's: {same}")
    return {
        "throughput": results,
        "killed_after": at_kill,
        "resume": done.stdout.strip(),
        "resume_identical": same,
    }


SECTIONS = {
    "inpaint": bench_inpaint,
    "pictures": bench_pictures,
    "zoom": bench_zoom,
    "retrack": bench_retrack,
    "throughput": bench_throughput,
}


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--only", nargs="+", choices=sorted(SECTIONS), default=list(SECTIONS))
    p.add_argument("--views", type=int, default=50, help="views per distance (inpaint, zoom)")
    p.add_argument(
        "--patchmatch-views", type=int, default=15, help="PyPatchMatch views per distance"
    )
    p.add_argument("--images", type=int, default=2000, help="raw images (throughput)")
    p.add_argument("--unique", type=int, default=60, help="distinct rendered views (throughput)")
    p.add_argument("--work", help="work folder (kept; default a temporary one)")
    p.add_argument("--json", help="write the figures here")
    p.add_argument("--pictures", help="folder for the inpainting sample pictures")
    args = p.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench-pp-"))
    work.mkdir(parents=True, exist_ok=True)
    host = PluginHost()
    figures = {}
    for name in args.only:
        figures.update(SECTIONS[name](args, work, host))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
