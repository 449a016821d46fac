"""The paper's experiment (§4.3, Tables 2–4), rerun in simulation, scaled to this machine.

For the simulator's ``pump-room`` object:

* a **WatchPose** training set: a guided collection session (``watchpose collect`` with
  ``configs/demo.toml``: guided operator, nested-ArUco Nestmarker, shells 0.5/1/2 m,
  λ = 0.2, ρ = 0.5, object calibrated first); its kept viewpoints;
* a **traditional** training set: the simulator's ``traditional`` capture (a video walked
  around the object at 0.5, 1 and 2 m, 2 Hz), uniformly subsampled to the same number of
  images (the paper's step 2 of §4.1);
* the **test set**: random views 0.5–2.0 m from the object (``random`` trajectory) on which
  the marker is visible (the paper's test images have marker poses as ground truth),
  rendered without the marker;
* every training view is rendered with the marker and without it (the simulator's exact
  "inpainting"), labels are the simulator's ground truth (the paper's traditional labels
  came from SfM; ours are as exact as the WatchPose ones, which favours the baseline);
* **augmentation** (Table 4): each image also rotated in-plane by ±``ROT_DEG`` (exact: a
  roll about the optical axis) and zoomed about the principal point by ``ZOOMS`` (the
  camera moved forward along its axis to distance d/s, d = the object's depth — exact for
  a plane at that depth, as the paper's zoom-and-centre-crop).

The same regressor (PoseNet loss, β configurable, the paper's 40 000 for mm, quaternion
head on one hemisphere; a small CNN from scratch: see ``--backbone``) is trained on each
set. Run (each training run is a few minutes; the whole script ~30–60 min on 2 shared cores)::

    nice -n 10 .venv/bin/python -m bench.bench_paper_experiment --out runs/paper

It prints Markdown tables like Tables 2, 3 and 4 and writes ``runs/paper/results.json``.

``--scale paper`` runs the experiment at the paper's scale instead (issue 30), one part at
a time (``--part``; each part's results JSON goes to ``bench/results/``): see
:mod:`bench.paper_scale`.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench import paper_scale
from edge import geometry
from edge.cli import main as cli
from edge.cli.startup import register_config_sections
from edge.collection.object_calibration import ObjectCalibration
from edge.dataset import Dataset
from edge.host.registry import PluginHost
from edge.localization import Evaluation, mean_pose
from edge.localization.evaluation import table_rows
from models import simdata
from models.data import TrainData
from models.nets import NetConfig, input_spec
from models.train import Inputs, TrainConfig, fit, predict
from plugins.sim.scene import Scene

SCENE = "pump-room"
ROT_DEG = 20.0
ZOOMS = (1.25, 1.6)
log = logging.getLogger("bench.paper")


def collect_watchpose(out: Path, frames: int) -> Path:
    """A guided WatchPose collection session (as ``scripts/demo.sh``); returns the dataset."""
    cal = out / "object_calibration.json"
    if not cal.exists():
        cli(["--log-level", "warning", "calibrate-object", "--from-sim", SCENE, "--tracker",
             "aruco", "--output", str(cal)])  # fmt: skip
    ds = out / "watchpose-dataset"
    if not (ds / "manifest.json").exists():
        cli(["--log-level", "warning", "collect", "--config", "configs/demo.toml", "--out",
             str(ds), "--max-frames", str(frames), "--set",
             f"collect.object_calibration={cal}"])  # fmt: skip
    return ds


def world_views(ds_path: Path, scene: Scene) -> list[tuple[np.ndarray, np.ndarray]]:
    """The collected samples' camera poses as world views ``(R_world←cam, centre)``."""
    ds = Dataset.open(ds_path)
    cal = ds.object_calibration
    calib = ObjectCalibration.from_dict(cal) if cal else None
    pl = scene.primary
    out = []
    for s in ds.samples():
        pose = s.pose
        R_mc, x_m = pose.rotation_world_cam(), pose.position
        if s.pose_frame == "object" and calib is not None:
            R_mc = calib.R_mcs_object @ R_mc
            x_m = calib.R_mcs_object @ x_m + calib.t_mcs_object
        out.append((pl.R_world_mcs @ R_mc, pl.R_world_mcs @ x_m + pl.t_world_mcs))
    return out


def traditional_views(scene: Scene, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` frames uniformly subsampled from the traditional capture (2 Hz video)."""
    from plugins.sim.trajectory import make_trajectory

    traj = make_trajectory("traditional", scene.layout(), seed=seed)
    times = traj.frame_times()
    pick = np.linspace(0, len(times) - 1, n).round().astype(int)
    return [traj.pose(float(times[k])) for k in pick]


def visible_test_views(
    host: PluginHost, scene: Scene, n: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random views 0.5–2 m on which the primary rig is wholly visible."""
    from edge import PluginContext
    from plugins.sim.camera import SimCamera

    views = simdata.random_views(scene, 4 * n, seed)
    cam = SimCamera.with_scene(PluginContext(host=host), scene, simdata._Poses(views),
                               width=simdata.DEFAULT_SIZE[0], height=simdata.DEFAULT_SIZE[1])  # fmt: skip
    cam.open()
    keep = []
    for k, v in enumerate(views):
        t = (k + 0.5) / cam.trajectory.fps
        truth = cam.truth(t)
        els = [e for e in truth["elements"].values() if e["rig"] == scene.primary.rig.name]
        if any(e["visible"] for e in els):
            keep.append(v)
        if len(keep) == n:
            break
    cam.close()
    return keep


def augment(data: TrainData, centre_mm: np.ndarray) -> TrainData:
    """The data plus, per image, in-plane rotations by ±ROT_DEG and zooms by ZOOMS (see the
    module doc); ``centre_mm`` is the object's reference point in the labels' frame."""
    assert data.intrinsics is not None  # rendered views carry the camera's intrinsics
    K = data.intrinsics.K
    c = (float(K[0, 2]), float(K[1, 2]))
    h, w = data.images.shape[1:3]
    imgs, poses = [data.images], [data.poses]
    for a in (-ROT_DEG, ROT_DEG):
        M = cv2.getRotationMatrix2D(c, a, 1.0)  # pixels turn by −a: the camera rolls by +a
        Rz = geometry.rodrigues([0.0, 0.0, math.radians(a)])
        imgs.append(np.stack([cv2.warpAffine(im, M, (w, h), borderMode=cv2.BORDER_REFLECT)
                              for im in data.images]))  # fmt: skip
        p = data.poses.copy()
        for i, v in enumerate(p):
            R = geometry.matrix_from_quat(v[3:]) @ Rz
            p[i, 3:] = geometry.quat_from_matrix(R)
        poses.append(p)
    for s in ZOOMS:
        M = cv2.getRotationMatrix2D(c, 0.0, s)
        imgs.append(np.stack([cv2.warpAffine(im, M, (w, h), flags=cv2.INTER_AREA,
                                             borderMode=cv2.BORDER_REFLECT)
                              for im in data.images]))  # fmt: skip
        p = data.poses.copy()
        for i, v in enumerate(p):
            z_axis = geometry.matrix_from_quat(v[3:])[:, 2]
            depth = float(np.dot(centre_mm - v[:3], z_axis))  # along the optical axis
            p[i, :3] = v[:3] + (depth - depth / s) * z_axis
        poses.append(p)
    return TrainData(np.concatenate(imgs), np.concatenate(poses), data.object_id, data.frame,
                     data.intrinsics, data.rig_names, data.sources)  # fmt: skip


def train_and_test(
    name: str, cfg: TrainConfig, train: TrainData, tests: dict[str, TrainData]
) -> dict[str, Any]:
    t0 = time.monotonic()
    res = fit(cfg, train, None, None, progress=False)
    spec = input_spec(cfg.net)
    out: dict[str, Any] = {"train_images": len(train), "seconds": time.monotonic() - t0,
           "epoch_seconds": res.epoch_seconds}  # fmt: skip
    base = mean_pose(train.poses)
    for tname, test in tests.items():
        pred = predict(res.model, Inputs(res.model, test.images, spec), len(test))
        ev = Evaluation(truth=test.poses, pred=pred, baseline_pose=base)
        out[tname] = {"summary": ev.summary(), "baseline": ev.baseline_summary()}
    log.info("%s: %s", name, {k: v for k, v in out.items() if not isinstance(v, dict)})
    return out


def main(argv: list[str] | None = None) -> int:
    register_config_sections()  # the wings' config tables, as `watchpose` starts
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scale", choices=("small", "paper"), default="small",
                   help="small: this machine's rerun (default); paper: the paper's scale, by --part")  # fmt: skip
    p.add_argument("--part", default="", help="with --scale paper: the part to run (see "
                   "bench/paper_scale.py): " + ", ".join(paper_scale.PARTS))  # fmt: skip
    p.add_argument("--force", action="store_true", help="run a part whose JSON exists again")
    p.add_argument("--results", type=Path, default=None,
                   help="with --scale paper: where the parts' JSON go (default bench/results)")  # fmt: skip
    p.add_argument("--paper-lambdas", default="", help="sets part: λ per shell, e.g. "
                   "0.05,0.025,0.0125 (default: bench.paper_scale.LAMBDAS)")  # fmt: skip
    p.add_argument("--paper-target", type=int, default=0,
                   help="sets part: the kept images the traditional video is sized for (default: 1800)")  # fmt: skip
    p.add_argument("--paper-max-frames", type=int, default=0,
                   help="sets part: the collection's frame limit (default: 14000)")  # fmt: skip
    p.add_argument("--paper-epochs", type=int, default=0,
                   help="regressor part: epochs (default: bench.paper_scale.REG_TRAIN)")  # fmt: skip
    p.add_argument("--paper-runs", default="", help="regressor part: only these runs, "
                   "comma-separated (default: all)")  # fmt: skip
    p.add_argument("--paper-test-views", type=int, default=0,
                   help="sets part: test views (default: 200)")  # fmt: skip
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="heavy data (default runs/paper; --scale paper: runs/paper-scale)",
    )
    p.add_argument("--frames", type=int, default=1500, help="collection session length")
    p.add_argument("--test-views", type=int, default=200)
    p.add_argument("--backbone", default="small")
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=90)
    p.add_argument("--loss", default="posenet")
    p.add_argument("--beta", type=float, default=40000.0)
    p.add_argument("--rotation", default="quat")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.scale == "paper":
        if args.part not in paper_scale.PARTS:
            p.error(f"--scale paper needs --part, one of {', '.join(paper_scale.PARTS)}")
        args.out = args.out or Path("runs/paper-scale")
        return paper_scale.main(args, sys.argv[1:] if argv is None else argv)
    if args.part:
        p.error("--part is for --scale paper")
    args.out = args.out or Path("runs/paper")
    from plugins.sim.scene import Scene

    args.out.mkdir(parents=True, exist_ok=True)
    host = PluginHost()
    scene = Scene.load(SCENE)
    net = NetConfig(backbone=args.backbone, width=args.width, height=args.height,
                    rotation=args.rotation, freeze_blocks=11)  # fmt: skip
    spec = input_spec(net)
    t0 = time.monotonic()
    wp_views = world_views(collect_watchpose(args.out, args.frames), scene)
    n = len(wp_views)
    trad_views = traditional_views(scene, n, seed=0)
    test_views = visible_test_views(host, scene, args.test_views, seed=7)
    wp = simdata.render(host, spec, scene=SCENE, views=wp_views, seed=1)
    trad = simdata.render(host, spec, scene=SCENE, views=trad_views, seed=2)
    test = simdata.render(host, spec, scene=SCENE, views=test_views, seed=3)
    prep_s = time.monotonic() - t0
    log.info("data: %d WatchPose / %d traditional images, %d test views (%.0f s)", n,
             len(trad_views), len(test_views), prep_s)  # fmt: skip
    pl = scene.primary
    centre_mm = 1000.0 * (pl.R_world_mcs.T @ (scene.reference_m - pl.t_world_mcs))
    cfg = TrainConfig(net=net, loss=args.loss, beta=args.beta, epochs=args.epochs,
                      threads=args.threads, batch=16)  # fmt: skip
    tests = {"test_clean": test.without_marker(), "test_marker": test.marker}
    runs = {
        "traditional": train_and_test("traditional", cfg, trad.without_marker(), tests),
        "watchpose": train_and_test("watchpose", cfg, wp.without_marker(), tests),
        "watchpose_with_marker": train_and_test("watchpose_with_marker", cfg, wp.marker, tests),
        "traditional_augmented": train_and_test(
            "traditional_augmented", cfg, augment(trad.without_marker(), centre_mm), tests
        ),
        "watchpose_augmented": train_and_test(
            "watchpose_augmented", cfg, augment(wp.without_marker(), centre_mm), tests
        ),
    }
    print(f"\n{n} training images per set, {len(test_views)} test views (without marker)\n")
    print("Table 2 (original images, inpainted = rendered without the marker):")
    for line in table_rows([("traditional", runs["traditional"]["test_clean"]["summary"]),
                            ("WatchPose", runs["watchpose"]["test_clean"]["summary"]),
                            ("mean-pose baseline (WatchPose)",
                             runs["watchpose"]["test_clean"]["baseline"])]):  # fmt: skip
        print(line)
    print("\nTable 3 (training / testing with or without the marker, WatchPose data):")
    for line in table_rows([
        ("train without / test without", runs["watchpose"]["test_clean"]["summary"]),
        ("train without / test with", runs["watchpose"]["test_marker"]["summary"]),
        ("train with / test without", runs["watchpose_with_marker"]["test_clean"]["summary"]),
        ("train with / test with", runs["watchpose_with_marker"]["test_marker"]["summary"]),
    ]):  # fmt: skip
        print(line)
    print("\nTable 4 (augmented):")
    for line in table_rows([("traditional", runs["traditional_augmented"]["test_clean"]["summary"]),
                            ("WatchPose", runs["watchpose_augmented"]["test_clean"]["summary"])]):  # fmt: skip
        print(line)

    def ratio(a: str, b: str) -> tuple[float, float]:
        sa, sb = runs[a]["test_clean"]["summary"], runs[b]["test_clean"]["summary"]
        return sa.mean_mm / sb.mean_mm, sa.mean_deg / sb.mean_deg

    r2, r4 = (
        ratio("traditional", "watchpose"),
        ratio("traditional_augmented", "watchpose_augmented"),
    )
    print(f"\ntraditional / WatchPose mean error: original {r2[0]:.1f}× location, {r2[1]:.1f}× "
          f"orientation (paper 4.7×, 3.9×); augmented {r4[0]:.1f}×, {r4[1]:.1f}× (paper 23×, 15×)")  # fmt: skip

    def js(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: js(x) for k, x in v.items()}
        return v.to_dict() if hasattr(v, "to_dict") else v

    result = {"settings": vars(args) | {"out": str(args.out)}, "images_per_set": n,
              "test_views": len(test_views), "prepare_seconds": prep_s, "runs": js(runs),
              "ratios": {"original": r2, "augmented": r4}}  # fmt: skip
    (args.out / "results.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
