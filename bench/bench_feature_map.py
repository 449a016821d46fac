"""The feature map and the ``feature-map`` estimator against the simulator's truth (issue 26).

Stages (``--stage``, default ``all``; each reuses what the earlier ones left in ``--out``):

* ``collect`` — the README's main job on pump-plinth (``configs/demo.toml``: scripted
  object calibration, then the guided operator, ``--max-frames``), with one more sink that
  records every kept sample's true MCS pose (``OUT/truth.jsonl``);
* ``map`` — ``build_map`` on that dataset with its **marker labels** (time, size), then the
  refined labels and the marker labels against the truth (camera centre mm, rotation °);
* ``map-sift`` — the same build with SIFT features on a copy of the dataset (the refined
  labels of SIFT, beside ORB's; not used by the stages below);
* ``build-300`` — build time and size for ~300 views (333 static views of pump-plinth,
  1024×768, rendered and tracked by ``bench.simdata.make_dataset``);
* ``heldout`` — 200 ``sim render --clean`` random views (1280×720, 0.5–2 m, seed 4242,
  never used for mapping), each localized on its own (no prior, no tracking):
  mean/median error of the confident poses, % confident (of all, and of those in the
  map's coverage: a mapping view within 0.35 m and 15°), the worst confident pose, the
  time per view (a full relocalization);
* ``relit`` — the same views under other lights (``bench/scenes/pump-plinth-relit.toml``);
* ``timing`` — 300 frames of a handheld (``guided``) camera at 30 fps, 1280×720, written to
  disk and replayed from it, one ``locate`` per frame (prior and tracking included): median
  / p95 ms and the sources. Run this stage under ``taskset -c 0`` for the one-core figure.

Errors: position ``|x − x_true|`` in mm, rotation ``2·acos|⟨q₁,q₂⟩|`` in degrees (float64),
both in the MCS (the map's object-frame poses mapped back with the dataset's object
calibration). Run::

    .venv/bin/python -m bench.bench_feature_map --out /tmp/fm-bench
    taskset -c 0 .venv/bin/python -m bench.bench_feature_map --out /tmp/fm-bench --stage timing

The issue's goal configuration — the map new-object built from its own collection::

    .venv/bin/python -m bench.bench_feature_map --out /tmp/fm-no --stage heldout \
        --map runs/new-object/pump-42/map --dataset runs/new-object/pump-42/dataset
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.harness import imread
from edge import geometry
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.pipeline.goal import true_camera_pose
from edge.types import CameraPose, Frame, Intrinsics, Sample

ROOT = Path(__file__).resolve().parents[1]
SINK_NAME = "map-truth"
HELDOUT_SEED = 4242
TIMING_SEED = 4343
# a held-out view is "in the map's coverage" when a mapping view is this near (centre, axis)
COVER_M = 0.35
COVER_DEG = 15.0


class MapTruth:
    """Writes each kept sample's true MCS camera pose, in the order kept:
    ``{"frame_index", "mcs": [x y z (m), qw qx qy qz]}``."""

    wants_frames = False
    wants_overlay = False

    def __init__(self, ctx: PluginContext, path: str = "") -> None:
        self.path = Path(path)
        self.rig = ""
        self._fh: Any = None

    def open(self, info: SessionInfo) -> None:
        self.rig = info.rig.name if info.rig is not None else ""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w")  # noqa: SIM115 (closed in close)

    def on_frame(self, frame: Frame, result: Any) -> None:
        pass

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        true = true_camera_pose(frame, self.rig)
        if true is not None and self._fh is not None:
            rec = {"frame_index": sample.frame_index, "mcs": true.as_vector("m").tolist()}
            self._fh.write(json.dumps(rec) + "\n")

    def close(self, summary: SessionSummary) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [Registration(SINK_NAME, MapTruth, "every kept sample's true pose")]


def wp(*args: str) -> None:
    subprocess.run([str(ROOT / ".venv/bin/watchpose"), "--log-level", "warning", *args], check=True)


def stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max()), "n": len(a)}  # fmt: skip


def errors(pose: CameraPose, true: CameraPose) -> tuple[float, float]:
    return (1000.0 * float(np.linalg.norm(pose.position - true.position)),
            geometry.rotation_error_deg(pose.quaternion, true.quaternion))  # fmt: skip


def calibration(ds_root: Path) -> Any:
    from edge.collection.object_calibration import ObjectCalibration
    from edge.dataset import Dataset

    data = Dataset.open(ds_root, check_images=False).object_calibration
    return None if not data else ObjectCalibration.from_dict(data, source=str(ds_root))


# -- stages ------------------------------------------------------------------------------


def stage_collect(out: Path, max_frames: int) -> dict[str, Any]:
    from edge.cli.app import setup_logging
    from edge.cli.new_object import command

    setup_logging("warning")
    cal = out / "object_calibration.json"
    wp("calibrate-object", "--from-sim", "pump-plinth", "--tracker", "aruco", "--output", str(cal))
    host = PluginHost()
    host.register(sys.modules[__name__], name=SINK_NAME)
    t0 = time.perf_counter()
    command(argparse.Namespace(host=host), [
        "collect", "--config", str(ROOT / "configs/demo.toml"), "--out", str(out / "dataset"),
        "--max-frames", str(max_frames), "--set", f"collect.object_calibration={cal}",
        "--sink", "dataset", "--sink", SINK_NAME, "--no-live-view",
        "--set", f"sink.{SINK_NAME}.path={out / 'truth.jsonl'}"])  # fmt: skip
    n = len((out / "truth.jsonl").read_text().splitlines())
    return {"samples": n, "seconds": time.perf_counter() - t0}


def stage_map(out: Path, skip_build: bool = False, feature: str = "orb") -> dict[str, Any]:
    """Build the map (ORB: ``OUT/map`` from ``OUT/dataset``; SIFT: ``OUT/map-sift`` from a
    copy of the dataset in ``OUT/dataset-sift``, so both refined label sets are kept) and
    score the marker and refined labels against the truth."""
    import shutil

    from edge.dataset import Dataset, read_label_set
    from edge.localization import FeatureParams, build_map

    ds_dir, map_dir = out / "dataset", out / "map"
    if feature != "orb":
        ds_dir, map_dir = out / f"dataset-{feature}", out / f"map-{feature}"
        if not skip_build:
            shutil.rmtree(ds_dir, ignore_errors=True)
            shutil.copytree(out / "dataset", ds_dir)
    res: dict[str, Any] = {}
    if not skip_build:
        t0 = time.perf_counter()
        params = FeatureParams(kind=feature)
        res["report"] = build_map(ds_dir, map_dir, feature=params).to_dict()
        res["build_s"] = time.perf_counter() - t0
    ds = Dataset.open(ds_dir)
    cal = calibration(out / "dataset")
    by_frame = {r.sample.frame_index: r.index for r in ds}
    truth = {}
    for k, line in enumerate((out / "truth.jsonl").read_text().splitlines()):
        o = json.loads(line)
        v = np.asarray(o["mcs"], dtype=np.float64)
        # the sink sees samples in the order kept (= sample index in a fresh dataset)
        idx = by_frame.get(o["frame_index"], k) if "frame_index" in o else k
        truth[idx] = CameraPose(position=v[:3], quaternion=v[3:])
    for name in ("marker", "refined"):
        poses = read_label_set(ds, name)
        pos, rot = [], []
        for idx, p in poses.items():
            if idx not in truth:
                continue
            p_mcs = cal.to_mcs(p) if cal is not None and ds[0].sample.pose_frame == "object" else p
            e = errors(p_mcs, truth[idx])
            pos.append(e[0])
            rot.append(e[1])
        res[f"{name}_labels"] = {"position_mm": stats(pos), "rotation_deg": stats(rot)}
    return res


def stage_build_300(out: Path) -> dict[str, Any]:
    """Map build time and size for ~300 views: static views of pump-plinth at 0.5/1/2 m
    (``bench.simdata.make_dataset``: 160 a distance, those the tracker tracks),
    1024×768, marker labels."""
    from bench.simdata import make_dataset
    from edge.localization import build_map

    ds = out / "views-300"
    if not (ds / "manifest.json").is_file():
        make_dataset(ds, [0.5, 1.0, 2.0], 160, scene="pump-plinth", width=1024, height=768,
                     seed=21, object_id="pump-plinth")  # fmt: skip
    t0 = time.perf_counter()
    report = build_map(ds, out / "map-300")
    return {"build_s": time.perf_counter() - t0, "report": report.to_dict()}


def render(out: Path, scene: str, frames: int, seed: int, trajectory: str, fps: float = 0) -> Path:
    folder = out / f"render-{Path(scene).stem}-{trajectory}-{seed}"
    if not (folder / "truth.jsonl").is_file():
        args = ["sim", "render", "--scene", scene, "--trajectory", trajectory, "--frames",
                str(frames), "--seed", str(seed), "--width", "1280", "--height", "720",
                "--out", str(folder), "--force"]  # fmt: skip
        if trajectory == "random":
            args.append("--clean")
        if fps:
            args += ["--fps", str(fps)]
        wp(*args)
    return folder


def rendered(folder: Path, clean: bool) -> tuple[Intrinsics, list[tuple[Path, CameraPose]]]:
    intr = Intrinsics.load(folder / "intrinsics.json")
    rows = []
    for line in (folder / "truth.jsonl").read_text().splitlines():
        o = json.loads(line)
        rig = next(iter(o["rigs"].values()))
        v = np.asarray(rig["camera_pose_mcs"], dtype=np.float64)
        image = o["image"].replace("frames/", "clean/") if clean else o["image"]
        rows.append((folder / image, CameraPose(position=v[:3], quaternion=v[3:])))
    return intr, rows


def estimator(map_dir: Path, **options: Any) -> Any:
    host = PluginHost()
    return host.create("estimator", "feature-map", PluginContext(host=host),
                       {"map": str(map_dir), **options})  # fmt: skip


def stage_views(out: Path, scene: str, map_dir: Path, ds_dir: Path) -> dict[str, Any]:
    """Each held-out view on its own: no prior, no tracking (a full relocalization)."""
    folder = render(out, scene, 200, HELDOUT_SEED, "random")
    intr, rows = rendered(folder, clean=True)
    cal = calibration(ds_dir)
    est = estimator(map_dir)
    fmap = est.map
    views = [fmap.view_pose(v) for v in range(fmap.n_views)]
    views = [cal.to_mcs(p) for p in views] if cal is not None and fmap.frame == "object" else views
    centres = np.array([p.position for p in views])
    axes = np.array([p.rotation_world_cam()[:, 2] for p in views])
    pos, rot, times, worst = [], [], [], (0.0, 0.0)
    localized = 0
    covered, covered_confident = 0, 0
    for i, (path, true) in enumerate(rows):
        # in the map's coverage: a mapping view within COVER_M and COVER_DEG of this one
        ax = true.rotation_world_cam()[:, 2]
        near = (np.linalg.norm(centres - true.position, axis=1) <= COVER_M) & (
            np.degrees(np.arccos(np.clip(axes @ ax, -1.0, 1.0))) <= COVER_DEG
        )
        in_cover = bool(near.any())
        covered += in_cover
        image = imread(path)
        est.reset()
        t0 = time.perf_counter()
        e = est.locate(Frame(image, 0, intr, "replay", i))
        times.append(1000 * (time.perf_counter() - t0))
        if not e.confident or e.pose is None:
            continue
        localized += 1
        covered_confident += in_cover
        p = cal.to_mcs(e.pose) if cal is not None and est.map.frame == "object" else e.pose
        ep, er = errors(p, true)
        pos.append(ep)
        rot.append(er)
        worst = max(worst, (ep, er))
    return {"views": len(rows), "confident": localized, "confident_pct": 100 * localized / len(rows),
            "position_mm": stats(pos), "rotation_deg": stats(rot), "worst_confident": worst,
            "ms_per_view": stats(times), "in_coverage": covered,
            "confident_in_coverage_pct": 100 * covered_confident / max(covered, 1)}  # fmt: skip


def stage_timing(out: Path, map_dir: Path, ds_dir: Path) -> dict[str, Any]:
    folder = render(out, "pump-plinth", 300, TIMING_SEED, "guided", fps=30)
    intr, rows = rendered(folder, clean=False)
    cal = calibration(ds_dir)
    est = estimator(map_dir)
    images = [imread(p) for p, _ in rows]  # replayed from disk, decoded up front
    times, sources, pos = [], [], []
    for i, (image, (_, true)) in enumerate(zip(images, rows)):
        t0 = time.perf_counter()
        e = est.locate(Frame(image, i, intr, "replay", i))
        times.append(1000 * (time.perf_counter() - t0))
        sources.append(e.source if e.confident or e.source == "none" else e.source + "?")
        if e.confident and e.pose is not None:
            p = cal.to_mcs(e.pose) if cal is not None and est.map.frame == "object" else e.pose
            pos.append(errors(p, true)[0])
    by = {s: sources.count(s) for s in sorted(set(sources))}
    per_source = {s: stats([t for t, k in zip(times, sources) if k == s]) for s in by}
    return {"frames": len(rows), "ms_per_frame": stats(times), "sources": by,
            "ms_by_source": per_source, "confident_position_mm": stats(pos),
            "cpu_affinity": sorted(os.sched_getaffinity(0)), "load": os.getloadavg()}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--stage", default="all",
                    choices=("all", "collect", "map", "labels", "map-sift", "build-300", "heldout", "relit",
                             "timing"))  # fmt: skip
    ap.add_argument("--max-frames", type=int, default=3000, help="collection frames")
    ap.add_argument("--map", type=Path, default=None,
                    help="the map the heldout/relit/timing stages use (default OUT/map), e.g. "
                    "new-object's WORK/map")  # fmt: skip
    ap.add_argument(
        "--dataset",
        type=Path,
        default=None,
        help="its dataset, for the object calibration (default OUT/dataset)",
    )
    args = ap.parse_args(argv)
    map_dir = args.map or args.out / "map"
    ds_dir = args.dataset or args.out / "dataset"
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    stages = (
        ["collect", "map", "heldout", "relit", "timing"] if args.stage == "all" else [args.stage]
    )
    for stage in stages:
        if stage == "collect" and (args.out / "truth.jsonl").is_file() and args.stage == "all":
            continue
        t0 = time.perf_counter()
        if stage == "collect":
            res = stage_collect(args.out, args.max_frames)
        elif stage == "map":
            res = stage_map(args.out)
        elif stage == "labels":  # the labels against the truth again, without rebuilding
            res = stage_map(args.out, skip_build=True)
        elif stage == "map-sift":  # the same with SIFT features (labels only)
            res = stage_map(args.out, feature="sift")
        elif stage == "build-300":
            res = stage_build_300(args.out)
        elif stage == "heldout":
            res = stage_views(args.out, "pump-plinth", map_dir, ds_dir)
        elif stage == "relit":
            res = stage_views(args.out, str(ROOT / "bench/scenes/pump-plinth-relit.toml"), map_dir,
                              ds_dir)  # fmt: skip
        else:
            res = stage_timing(args.out, map_dir, ds_dir)
        res["stage_s"] = time.perf_counter() - t0
        res["load_before"] = os.getloadavg()
        results[stage] = res
        results_path.write_text(json.dumps(results, indent=2, default=float))
        print(stage, json.dumps(res, indent=1, default=float), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
