"""The paper's experiment at the paper's scale (issue 30), in parts that each fit a session.

``python -m bench.bench_paper_experiment --scale paper --part PART [--out DIR] [--force]``

A part is one object's step (``pump-…`` on the simulator's ``pump-plinth`` scene: the
pump-room pump set with the Nestmarker placed as the paper places it, ``configs/demo.toml``;
``narrow-bay-…``: the valve manifold at the end of a corridor,
``configs/paper-narrow-bay.toml``) or the ``report``:

* ``OBJ-sets`` — the three image sets of the object, written under ``OUT/OBJ/``:

  - ``calibration.json``: the scripted object calibration (``watchpose calibrate-object
    --from-sim``), so the virtual balls are centred on the object;
  - ``watchpose/``: a guided WatchPose collection session (``watchpose collect`` with the
    object's config, λ and the frame budget of :data:`OBJECTS`, the simulator's seed
    fixed), the simulator rendering every frame's marker-free twin too
    (``camera.sim.render_clean``); a sink of this module writes the kept samples' true MCS
    poses (``watchpose-truth.jsonl``) and their twins (``watchpose-clean/``: the
    simulator's exact "inpainting", same blur and noise);
  - ``traditional/``: the traditional capture (``sim render`` of the ``traditional``
    trajectory: a video walked around the object at 0.5, 1 and 2 m) at the frame rate
    that gives at least :data:`TRAD_OVERSAMPLE` × the WatchPose count, with the
    collection's camera settings, and its marker-free twins; the set is the
    ``n_watchpose`` frames picked uniformly from it (:func:`traditional_pick`);
  - ``test/``: 200 ``sim render --clean`` random views 0.5–2 m, 1024×768, a seed used
    nowhere else.

  Its JSON: the kept counts per shell, coverage, the gates' rejections, the marker labels'
  error against the truth, the traditional video's length, and a SHA-256 of the kept
  labels and of the test truth (a part that regenerates the sets checks it gets them back).
* ``OBJ-sfm`` — labels for the traditional set from structure-from-motion, as the paper's:
  pycolmap (SIFT, sequential matching, incremental mapper) on the picked frames with the
  camera's intrinsics, aligned to the MCS by an Umeyama similarity fitted to the frames on
  which the ``aruco`` tracker tracks the marker. Its JSON: the share of frames registered,
  the alignment residual, the SfM labels' error against the truth, the times.
  ``OUT/OBJ/sfm/labels.jsonl`` keeps the labels (MCS, metres) for the later parts.
* ``OBJ-regressor`` — the pose regressor (:data:`REG_NET`, :data:`REG_TRAIN`: the
  pretrained efficientnet-lite0, the same settings and epochs for every run) trained on the
  traditional set (true labels; SfM labels, its registered frames), the WatchPose set
  (without the marker: the twins; with it), and augmented (the paper's 4 rotations × 4
  zooms: :func:`augmented_images`) traditional-SfM and WatchPose sets, each tested on the
  test views without and with the marker: Tables 2–4. ``--paper-runs`` picks runs.
* ``OBJ-map`` — the feature map (``edge.localization.build_map``) of the WatchPose set (its
  marker labels), of the traditional set with its SfM labels and with its true labels
  (each written as a dataset by the ``dataset`` sink), and the ``feature-map`` estimator on
  every test view on its own (no prior, no tracking): the share localized confidently and
  their errors.
* ``report`` — the tables of every part whose JSON exists (Markdown on stdout).

Each part writes ``bench/results/paper-PART.json`` (numbers only, with the commit, the
command, the seconds taken and the load average before and after) and is skipped when that
file exists, unless ``--force``. A part whose inputs (an earlier part's heavy data under
``--out``) are missing regenerates them first (deterministic: fixed seeds; the sets part
then checks its labels' SHA-256 against its committed JSON).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.harness import imread
from edge import geometry
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.types import CameraPose, Frame, Sample

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
TRUTH_SINK = "paper-truth"
TEST_VIEWS = 200
# the traditional video is rendered with at least this many frames per WatchPose image,
# then subsampled uniformly to the WatchPose count
TRAD_OVERSAMPLE = 1.25
log = logging.getLogger("bench.paper_scale")


@dataclass(frozen=True)
class ObjectSpec:
    """One object of the experiment: its scene, collection config and settings."""

    key: str
    scene: str
    config: str  # collection config, relative to the repository
    collect_seed: int
    traditional_seed: int
    test_seed: int


# The WatchPose collection (the same for both objects; docs/models.md says why): the paper's
# shells, λ per shell ∝ 1/r (the operator walks at a constant speed, so a constant λ keeps
# 4× fewer views a frame on the 2 m ball than on the 0.5 m one: λ·r = 2.5 cm of walk between
# kept views on every shell); the coverage reach REACH instead of the default 0.25 (which
# ~100 views reach: at the configs' goal coverage 0.9 the operator moved on to the next ball
# after ~100 views, then kept the rest on the last ball; at 0.1 the 1 m ball held ~640 views
# at 90 %). One session, with new-object's goal sink: it ends the session once every ball
# is at GOAL_COVERAGE, and gives up a ball that brought no new view in STALL_FRAMES
# frames (the hint goes on to the next ball below the goal): without it a session stalled
# at 0.5 m with 89.7 % coverage, 6 views in 1 000 frames, and never reached the 2 m ball.
# At most MAX_FRAMES frames. TARGET_KEPT sizes the traditional video.
SHELLS = (0.5, 1.0, 2.0)
LAMBDAS = (0.05, 0.025, 0.0125)
REACH = 0.1
GOAL_COVERAGE = 0.9
TARGET_KEPT = 1800
STALL_FRAMES = 300
MAX_FRAMES = 14000
OBJECTS = {
    "pump": ObjectSpec("pump", "pump-plinth", "configs/demo.toml", 30, 31, 3030),
    "narrow-bay": ObjectSpec(
        "narrow-bay", "narrow-bay", "configs/paper-narrow-bay.toml", 40, 41, 4040
    ),
}
PER_OBJECT = ("sets", "sfm", "regressor", "map")
PARTS = [f"{o}-{p}" for o in OBJECTS for p in PER_OBJECT] + ["report"]


# -- the truth sink --------------------------------------------------------------------


class PaperTruth:
    """Writes each kept sample's true MCS camera pose (``{"session", "frame_index", "mcs":
    [x y z (m), qw qx qy qz]}``: a session's frame indices restart on ``--resume``, and the
    sinks run in threads of their own, so the dataset's sample index is not known here) to
    ``path`` and its marker-free twin (``frame.truth["clean_image"]``) as
    ``clean_dir/SESSION-FRAME_INDEX.png``; appends on ``--resume``."""

    wants_frames = False
    wants_overlay = False

    def __init__(self, ctx: PluginContext, path: str = "", clean_dir: str = "") -> None:
        self.path = Path(path)
        self.clean_dir = Path(clean_dir) if clean_dir else None
        self.rig = ""
        self._fh: Any = None

    def open(self, info: SessionInfo) -> None:
        self.rig = info.rig.name if info.rig is not None else ""
        self.session = info.session_id
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.clean_dir is not None:
            self.clean_dir.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a" if info.resume else "w")  # noqa: SIM115 (closed in close)

    def on_frame(self, frame: Frame, result: Any) -> None:
        pass

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        from edge.pipeline.goal import true_camera_pose

        true = true_camera_pose(frame, self.rig)
        if true is None or self._fh is None:
            raise RuntimeError("the paper-truth sink needs the simulator's truth")
        clean = (frame.truth or {}).get("clean_image")
        if self.clean_dir is not None:
            if clean is None:
                raise RuntimeError("no clean image: set camera.sim.render_clean=true")
            cv2.imwrite(str(self.clean_dir / clean_name(self.session, sample.frame_index)), clean)
        rec = {
            "session": self.session,
            "frame_index": sample.frame_index,
            "mcs": true.as_vector("m").tolist(),
        }
        self._fh.write(json.dumps(rec) + "\n")

    def close(self, summary: SessionSummary) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def clean_name(session: str, frame_index: int) -> str:
    """The file name of a kept sample's marker-free twin (:class:`PaperTruth`)."""
    return f"{session}-{frame_index:06d}.png"


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [Registration(TRUTH_SINK, PaperTruth, "each kept sample's true pose and clean twin")]


# -- helpers ---------------------------------------------------------------------------


def stats(values: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"n": 0}
    return {"mean": float(a.mean()), "median": float(np.median(a)),
            "p95": float(np.percentile(a, 95)), "max": float(a.max()), "n": int(a.size)}  # fmt: skip


def pose_errors(a: CameraPose, b: CameraPose) -> tuple[float, float]:
    """Camera-centre distance (mm) and rotation angle (degrees) between two poses."""
    return (1000.0 * float(np.linalg.norm(a.position - b.position)),
            geometry.rotation_error_deg(a.quaternion, b.quaternion))  # fmt: skip


def sha256_rows(rows: list[np.ndarray]) -> str:
    """SHA-256 of float vectors rounded to 1e-9 (metres/quaternion units), in order."""
    h = hashlib.sha256()
    for r in rows:
        h.update(np.round(np.asarray(r, dtype=np.float64), 9).astype("<f8").tobytes())
    return h.hexdigest()


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True, check=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out + ("-dirty" if dirty.strip() else "")


def wp_cli(argv: list[str], host: PluginHost | None = None) -> None:
    """``watchpose ARGV`` in-process (on ``host``, so an in-process sink is available)."""
    from edge.cli.new_object import command

    command(argparse.Namespace(host=host or PluginHost()), ["--log-level", "warning", *argv])


def camera_options(config: Path) -> dict[str, Any]:
    """The collection config's ``[camera.sim]`` settings that make the picture (exposure,
    noise), for rendering the other sets with the same camera."""
    from edge.host.config import read_file

    sim = dict((read_file(str(config)).get("camera") or {}).get("sim") or {})
    keep = ("auto_exposure", "isp_noise_factor", "exposure_s", "noise", "motion_blur",
            "width", "height", "hfov_deg", "defocus_px")  # fmt: skip
    return {k: v for k, v in sim.items() if k in keep}


def sim_render(folder: Path, options: dict[str, Any]) -> int:
    """``watchpose sim render``'s writer (its Python function) with ``options``."""
    from plugins.sim.camera import SimCamera
    from plugins.sim.export import write_dataset

    host = PluginHost()
    cam = SimCamera(PluginContext(host=host), **options)
    return write_dataset(cam, folder, options, progress=True, force=True)


def read_render_truth(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (folder / "truth.jsonl").read_text().splitlines()]


def render_pose(rec: dict[str, Any]) -> CameraPose:
    """The primary rig's true camera pose (MCS) of a ``sim render`` truth record."""
    v = np.asarray(next(iter(rec["rigs"].values()))["camera_pose_mcs"], dtype=np.float64)
    return CameraPose(position=v[:3], quaternion=v[3:])


def traditional_pick(n_video: int, n: int) -> np.ndarray:
    """The ``n`` frame indices picked uniformly from a video of ``n_video`` frames."""
    if n > n_video:
        raise ValueError(f"cannot pick {n} frames from a video of {n_video}")
    return np.linspace(0, n_video - 1, n).round().astype(int)


# -- part: sets ------------------------------------------------------------------------


def obj_dir(out: Path, spec: ObjectSpec) -> Path:
    return out / spec.key


def sets_done(d: Path) -> bool:
    return all((d / f).is_file() for f in ("watchpose/manifest.json", "watchpose-truth.jsonl",
               "traditional/manifest.json", "test/manifest.json"))  # fmt: skip


def render_other_sets(spec: ObjectSpec, d: Path, fps: float, test_views: int) -> dict[str, Any]:
    """The traditional video at ``fps`` and the test views (run beside the collection, in a
    process of its own: neither depends on it)."""
    from plugins.sim.scene import Scene

    cam_opts = camera_options(ROOT / spec.config)
    t0 = time.perf_counter()
    n_video = sim_render(d / "traditional", {**cam_opts, "scene": spec.scene,
                         "trajectory": "traditional", "fps": fps, "seed": spec.traditional_seed,
                         "render_clean": True})  # fmt: skip
    trad_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    n_test = sim_render(d / "test", {**cam_opts, "scene": spec.scene, "trajectory": "random",
                        "frames": test_views, "seed": spec.test_seed, "render_clean": True})  # fmt: skip
    test = read_render_truth(d / "test")
    primary = Scene.load(spec.scene).primary.rig.name
    visible = sum(any(e["visible"] for e in t["elements"].values() if e.get("rig") == primary)
                  for t in test)  # fmt: skip
    return {"video_frames": n_video, "traditional_seconds": trad_s,
            "test": {"views": n_test, "seed": spec.test_seed, "marker_visible": visible,
                     "labels_sha256": sha256_rows([render_pose(t).as_vector("m") for t in test]),
                     "seconds": time.perf_counter() - t0}}  # fmt: skip


def part_sets(spec: ObjectSpec, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """Calibrate, collect, render the traditional video and the test views (module doc)."""
    import shutil
    from concurrent.futures import ProcessPoolExecutor

    from edge.collection.object_calibration import ObjectCalibration
    from edge.dataset import Dataset
    from edge.pipeline import goal
    from plugins.sim.scene import Scene
    from plugins.sim.trajectory import make_trajectory

    lambdas = [float(x) for x in settings.get("lambdas") or LAMBDAS]
    target = int(settings.get("target") or TARGET_KEPT)
    max_frames = int(settings.get("max_frames") or MAX_FRAMES)
    test_views = int(settings.get("test_views") or TEST_VIEWS)
    d = obj_dir(out, spec)
    for sub in ("watchpose", "watchpose-clean", "traditional", "test"):
        shutil.rmtree(d / sub, ignore_errors=True)
    (d / "watchpose-truth.jsonl").unlink(missing_ok=True)
    d.mkdir(parents=True, exist_ok=True)
    config = ROOT / spec.config
    res: dict[str, Any] = {"object": spec.key, "scene": spec.scene, "config": spec.config,
                           "shells": list(SHELLS), "lambdas": lambdas, "reach": REACH,
                           "goal_coverage": GOAL_COVERAGE, "stall_frames": STALL_FRAMES,
                           "max_frames": max_frames, "target_kept": target}  # fmt: skip
    t0 = time.perf_counter()
    cal = d / "calibration.json"
    wp_cli(["calibrate-object", "--from-sim", spec.scene, "--tracker", "aruco", "--output",
            str(cal)])  # fmt: skip
    res["calibration_seconds"] = time.perf_counter() - t0

    # the traditional video (≥ TRAD_OVERSAMPLE × the target's frames) and the test views,
    # in a process beside the collection
    traj = make_trajectory(
        "traditional", Scene.load(spec.scene).layout(), seed=spec.traditional_seed
    )
    fps = float(np.ceil(TRAD_OVERSAMPLE * target / traj.duration_s))
    import multiprocessing

    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    other = pool.submit(render_other_sets, spec, d, fps, test_views)

    # the WatchPose set: one guided collection session, ended by the coverage goal
    t0 = time.perf_counter()
    host = PluginHost()
    host.register(sys.modules[__name__], name=TRUTH_SINK)
    goal.register(host)
    summary = d / "collect-summary.json"
    wp_cli(["collect", "--config", str(config), "--out", str(d / "watchpose"),
            "--max-frames", str(max_frames), "--shells", ",".join(str(x) for x in SHELLS),
            "--lambda", ",".join(str(x) for x in lambdas),
            "--set", f"collect.reach={REACH}",
            "--set", f"collect.goal_coverage={GOAL_COVERAGE}",
            "--set", f"camera.sim.seed={spec.collect_seed}",
            "--set", "camera.sim.render_clean=true",
            "--set", f"collect.object_calibration={cal}",
            "--sink", "dataset", "--sink", TRUTH_SINK, "--sink", goal.SINK_NAME,
            "--no-live-view",
            "--set", f"sink.{TRUTH_SINK}.path={d / 'watchpose-truth.jsonl'}",
            "--set", f"sink.{TRUTH_SINK}.clean_dir={d / 'watchpose-clean'}",
            "--set", f"sink.{goal.SINK_NAME}.stall_frames={STALL_FRAMES}",
            "--summary-json", str(summary)], host)  # fmt: skip
    summ = json.loads(summary.read_text())
    collect_s = time.perf_counter() - t0
    ds = Dataset.open(d / "watchpose", check_images=False)
    calib = ObjectCalibration.load(cal)
    truth = [json.loads(x) for x in (d / "watchpose-truth.jsonl").read_text().splitlines()]
    by_key = {(t["session"], t["frame_index"]): np.asarray(t["mcs"], dtype=np.float64)
              for t in truth}  # fmt: skip
    pos_err, rot_err, label_rows = [], [], []
    per_shell: dict[str, int] = {}
    for r in ds.records:
        s = r.sample
        label = calib.to_mcs(s.pose) if s.pose_frame == "object" else s.pose
        v = by_key[(r.session_id, s.frame_index)]
        e = pose_errors(label, CameraPose(position=v[:3], quaternion=v[3:]))
        pos_err.append(e[0])
        rot_err.append(e[1])
        label_rows.append(s.pose.as_vector("m"))
        key = f"{s.shell_m}m"
        per_shell[key] = per_shell.get(key, 0) + 1
    n = len(ds.records)
    res["watchpose"] = {
        "frames": summ["processed"], "tracked": summ["tracked"], "kept": n,
        "kept_per_shell": per_shell, "coverage": summ.get("coverage"),
        "rejected": summ.get("rejected"), "fps": summ.get("fps"),
        "marker_label_error": {"position_mm": stats(pos_err), "rotation_deg": stats(rot_err)},
        "labels_sha256": sha256_rows(label_rows),
        "seconds": collect_s,
    }  # fmt: skip
    log.info("%s: %d kept of %d frames (%.0f s; %s)", spec.key, n, summ["processed"],
             collect_s, summ.get("end_reason"))  # fmt: skip
    t0 = time.perf_counter()
    rendered = other.result()
    pool.shutdown()
    res["waited_for_renders_seconds"] = time.perf_counter() - t0
    pick = traditional_pick(rendered["video_frames"], n)
    trad = read_render_truth(d / "traditional")
    res["traditional"] = {"video_seconds": traj.duration_s, "fps": fps,
                          "video_frames": rendered["video_frames"], "picked": len(pick),
                          "labels_sha256": sha256_rows([render_pose(trad[k]).as_vector("m")
                                                         for k in pick]),
                          "seconds": rendered["traditional_seconds"]}  # fmt: skip
    res["test"] = rendered["test"]
    return res


def ensure_sets(spec: ObjectSpec, out: Path, results: Path) -> None:
    """Regenerate the object's sets under ``out`` when missing, and check them against the
    committed sets JSON (same labels: the part is deterministic)."""
    d = obj_dir(out, spec)
    if sets_done(d):
        return
    committed = results / f"paper-{spec.key}-sets.json"
    settings = {}
    if committed.is_file():
        settings = json.loads(committed.read_text()).get("settings", {})
    log.info(
        "%s: the sets are missing under %s: regenerating them (the sets part's time)", spec.key, d
    )
    res = part_sets(spec, out, settings)
    if committed.is_file():
        want = json.loads(committed.read_text())["results"]
        for k in ("watchpose", "traditional", "test"):
            if want[k]["labels_sha256"] != res[k]["labels_sha256"]:
                raise RuntimeError(f"{spec.key}: regenerated {k} labels differ from {committed}")


# -- part: sfm -------------------------------------------------------------------------


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``dst ≈ s R src + t`` (least squares, Umeyama 1991): ``(s, R, t)``."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    var = float((a**2).sum() / len(src))
    s = float(np.trace(np.diag(D) @ S) / var)
    return s, R, mu_d - s * R @ mu_s


def robust_similarity(
    src: np.ndarray, dst: np.ndarray, rounds: int = 5, floor: float = 0.01
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`umeyama` refitted without the pairs whose residual exceeds 3× the inliers'
    median (at least ``floor``, metres): a marker pose flipped by the planar ambiguity is
    metres off and would pull the fit. Returns ``(s, R, t, inlier mask)``."""
    keep = np.ones(len(src), dtype=bool)
    s, R, t = umeyama(src, dst)
    for _ in range(rounds):
        r = np.linalg.norm((s * (R @ src.T)).T + t - dst, axis=1)
        new = r <= max(3.0 * float(np.median(r[keep])), floor)
        if new.sum() < 3 or bool((new == keep).all()):
            break
        keep = new
        s, R, t = umeyama(src[keep], dst[keep])
    return s, R, t, keep


def track_marker(spec: ObjectSpec, folder: Path, picks: np.ndarray) -> dict[int, CameraPose]:
    """The ``aruco`` tracker's camera pose (MCS) on each picked frame it tracks."""
    from edge.types import Intrinsics
    from plugins.sim.scene import Scene

    host = PluginHost()
    intr = Intrinsics.load(folder / "intrinsics.json")
    rig = Scene.load(spec.scene).primary.rig
    trk = host.create("tracker", "aruco", PluginContext(host=host, rig=rig, intrinsics=intr), {})
    out = {}
    try:
        for k in picks:
            img = imread(folder / "frames" / f"{int(k):06d}.png")
            if hasattr(trk, "rig_tracker"):
                trk.rig_tracker.reset()  # each frame on its own (no temporal prior)
            tk = trk.track(Frame(img, int(k), intr, "replay", int(k)))
            if tk.rig_pose is not None:
                out[int(k)] = tk.rig_pose.camera_pose()
    finally:
        trk.close()
    return out


def part_sfm(
    spec: ObjectSpec, out: Path, settings: dict[str, Any], results: Path = RESULTS
) -> dict[str, Any]:
    """SfM labels for the picked traditional frames (module doc)."""
    import shutil

    import pycolmap

    from edge.types import Intrinsics

    d = obj_dir(out, spec)
    sets = json.loads((results / f"paper-{spec.key}-sets.json").read_text())["results"]
    n = int(sets["watchpose"]["kept"])
    folder = d / "traditional"
    trad = read_render_truth(folder)
    picks = traditional_pick(len(trad), n)
    work = d / "sfm"
    shutil.rmtree(work, ignore_errors=True)
    (work / "images").mkdir(parents=True)
    names = []
    for k in picks:
        name = f"{int(k):06d}.png"
        os.symlink((folder / "frames" / name).resolve(), work / "images" / name)
        names.append(name)
    intr = Intrinsics.load(folder / "intrinsics.json")
    K = intr.K
    res: dict[str, Any] = {"object": spec.key, "frames": n}
    threads = int(settings.get("threads") or 2)

    t0 = time.perf_counter()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    db = work / "database.db"
    pycolmap.extract_features(db, work / "images", image_names=names,
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)  # fmt: skip
    res["extract_seconds"] = time.perf_counter() - t0
    log.info("%s sfm: features of %d frames (%.0f s)", spec.key, n, res["extract_seconds"])

    t0 = time.perf_counter()
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = int(settings.get("overlap") or 10)
    pairing.loop_detection = False
    pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing,
                              device=pycolmap.Device.cpu)  # fmt: skip
    res["match_seconds"] = time.perf_counter() - t0
    res["sequential_overlap"] = pairing.overlap
    log.info("%s sfm: sequential matching (%.0f s)", spec.key, res["match_seconds"])

    t0 = time.perf_counter()
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = threads
    opts.random_seed = 0
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    (work / "sparse").mkdir()
    recs = pycolmap.incremental_mapping(db, work / "images", work / "sparse", options=opts)
    res["mapper_seconds"] = time.perf_counter() - t0
    res["models"] = len(recs)
    if not recs:
        res["registered"] = 0
        res["registered_share"] = 0.0
        return res
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    log.info("%s sfm: %d models, the largest %d of %d frames (%.0f s)", spec.key, len(recs),
             rec.num_reg_images(), n, res["mapper_seconds"])  # fmt: skip
    sfm: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame → (R_sfm←cam, centre)
    for img in rec.images.values():
        if not img.has_pose:
            continue
        T = img.cam_from_world() if callable(img.cam_from_world) else img.cam_from_world
        R_cw = np.asarray(T.rotation.matrix())
        t_cw = np.asarray(T.translation)
        sfm[int(Path(img.name).stem)] = (R_cw.T, -R_cw.T @ t_cw)
    res["registered"] = len(sfm)
    res["registered_share"] = len(sfm) / n
    res["points3d"] = rec.num_points3D()
    res["mean_reprojection_px"] = float(rec.compute_mean_reprojection_error())

    # alignment to the MCS: the frames where the marker is tracked
    t0 = time.perf_counter()
    marker = track_marker(spec, folder, picks)
    both = sorted(set(marker) & set(sfm))
    res["marker_tracked"] = len(marker)
    res["alignment_frames"] = len(both)
    if len(both) < 3:
        return res
    src = np.array([sfm[k][1] for k in both])
    dst = np.array([marker[k].position for k in both])
    s, R, t, inl = robust_similarity(src, dst)
    resid = np.linalg.norm((s * (R @ src.T)).T + t - dst, axis=1) * 1000.0
    res["alignment"] = {"scale": s, "inliers": int(inl.sum()), "residual_mm": stats(resid[inl]),
                        "residual_all_mm": stats(resid)}  # fmt: skip
    res["track_seconds"] = time.perf_counter() - t0
    truth = {int(k): render_pose(trad[int(k)]) for k in picks}
    pos, rot, lines = [], [], []
    for k, (R_sc, c) in sorted(sfm.items()):
        pose = CameraPose(position=s * R @ c + t, quaternion=geometry.quat_from_matrix(R @ R_sc))
        e = pose_errors(pose, truth[k])
        pos.append(e[0])
        rot.append(e[1])
        lines.append(json.dumps({"frame": k, "mcs": pose.as_vector("m").tolist()}))
    (work / "labels.jsonl").write_text("\n".join(lines) + "\n")
    mpos, mrot = [], []
    for k, p in marker.items():
        e = pose_errors(p, truth[k])
        mpos.append(e[0])
        mrot.append(e[1])
    res["sfm_label_error"] = {"position_mm": stats(pos), "rotation_deg": stats(rot)}
    res["marker_label_error"] = {"position_mm": stats(mpos), "rotation_deg": stats(mrot)}
    return res


def ensure_sfm(spec: ObjectSpec, out: Path, results: Path) -> None:
    """Rerun the SfM part's work when its labels are missing under ``out`` (COLMAP's mapper
    on two threads is not bit-reproducible: the JSON of that rerun is not rewritten, its
    registered count is logged beside the committed one)."""
    if (obj_dir(out, spec) / "sfm" / "labels.jsonl").is_file():
        return
    log.info("%s: the SfM labels are missing: running the SfM part's work again", spec.key)
    res = part_sfm(spec, out, {}, results)
    committed = results / f"paper-{spec.key}-sfm.json"
    if committed.is_file():
        log.info("%s: SfM registered %s frames now, %s in %s", spec.key, res.get("registered"),
                 json.loads(committed.read_text())["results"].get("registered"), committed)  # fmt: skip


# -- part: regressor -------------------------------------------------------------------

# The regressor of every run (the project's, as `watchpose new-object` trains it: the
# pretrained efficientnet-lite0 with its first 15 blocks frozen and cached, the 6-D
# rotation head, learned loss weights), the same settings and epochs for every set.
REG_NET: dict[str, Any] = {"backbone": "efficientnet-lite0", "width": 224, "height": 126, "rotation": "6d",
           "freeze_blocks": 15}  # fmt: skip
REG_TRAIN: dict[str, Any] = {"loss": "learned", "epochs": 15, "batch": 32, "seed": 0}
# the paper's augmentation (§4.3.2): each image rotated 4 times (in-plane, a roll of the
# camera about its axis: exact), then each of those and the original zoomed 4 times about
# the principal point to imitate 0.9, 0.8, 0.7 and 0.6 × the camera distance (the camera
# moved along its axis: exact for a plane at the object's depth): 25 images per image
AUG_ROLLS_DEG = (-20.0, -10.0, 10.0, 20.0)
AUG_DISTANCES = (0.9, 0.8, 0.7, 0.6)


@dataclass
class ImageSet:
    """Full-resolution image paths with their MCS poses (metres)."""

    paths: list[Path]
    poses: list[CameraPose]
    intrinsics: Any

    def poses_mm(self) -> np.ndarray:
        return np.stack([p.as_vector("mm") for p in self.poses])


def watchpose_set(d: Path, clean: bool) -> ImageSet:
    """The collected images (or their marker-free twins) with the marker labels in the MCS."""
    from edge.collection.object_calibration import ObjectCalibration
    from edge.dataset import Dataset

    ds = Dataset.open(d / "watchpose", check_images=False)
    calib = ObjectCalibration.load(d / "calibration.json")
    paths, poses = [], []
    for r in ds.records:
        s = r.sample
        paths.append(d / "watchpose-clean" / clean_name(r.session_id, s.frame_index)
                     if clean else ds.root / r.image)  # fmt: skip
        poses.append(calib.to_mcs(s.pose) if s.pose_frame == "object" else s.pose)
    return ImageSet(paths, poses, ds.intrinsics)


def render_set(folder: Path, clean: bool, picks: np.ndarray | None = None,
               labels: dict[int, CameraPose] | None = None) -> ImageSet:  # fmt: skip
    """A ``sim render`` folder's frames (``picks``; all when None) with their true MCS
    poses, or with ``labels`` (frame → pose) for the frames that have one."""
    from edge.types import Intrinsics

    truth = read_render_truth(folder)
    ks = range(len(truth)) if picks is None else [int(k) for k in picks]
    paths, poses = [], []
    for k in ks:
        if labels is not None and k not in labels:
            continue
        paths.append(folder / ("clean" if clean else "frames") / f"{k:06d}.png")
        poses.append(labels[k] if labels is not None else render_pose(truth[k]))
    return ImageSet(paths, poses, Intrinsics.load(folder / "intrinsics.json"))


def sfm_labels(d: Path) -> dict[int, CameraPose]:
    out = {}
    for line in (d / "sfm" / "labels.jsonl").read_text().splitlines():
        o = json.loads(line)
        v = np.asarray(o["mcs"], dtype=np.float64)
        out[int(o["frame"])] = CameraPose(position=v[:3], quaternion=v[3:])
    return out


def augmented_images(
    img: np.ndarray, pose_mm: np.ndarray, K: np.ndarray, centre_mm: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The image, its 4 rolls, and 4 zooms of each of those five (module constants), with
    their poses (mm, camera→world quaternion)."""
    import math

    h, w = img.shape[:2]
    c = (float(K[0, 2]), float(K[1, 2]))
    rolled = [(img, pose_mm)]
    for a in AUG_ROLLS_DEG:
        M = cv2.getRotationMatrix2D(c, a, 1.0)  # pixels turn by −a: the camera rolls by +a
        R = geometry.matrix_from_quat(pose_mm[3:]) @ geometry.rodrigues([0.0, 0.0, math.radians(a)])
        p = pose_mm.copy()
        p[3:] = geometry.quat_from_matrix(R)
        rolled.append((cv2.warpAffine(img, M, (w, h), borderMode=cv2.BORDER_REFLECT), p))
    out = []
    for im, p in rolled:
        out.append((im, p))
        z = geometry.matrix_from_quat(p[3:])[:, 2]
        depth = float(np.dot(centre_mm - p[:3], z))  # the object's depth along the axis
        for f in AUG_DISTANCES:
            M = cv2.getRotationMatrix2D(c, 0.0, 1.0 / f)
            q = p.copy()
            q[:3] = p[:3] + (1.0 - f) * depth * z
            out.append((cv2.warpAffine(im, M, (w, h), flags=cv2.INTER_AREA,
                                       borderMode=cv2.BORDER_REFLECT), q))  # fmt: skip
    return out


def load_train(
    images: ImageSet, spec: Any, object_id: str, augment_centre_mm: np.ndarray | None = None
) -> Any:
    """:class:`models.data.TrainData` of ``images`` (preprocessed for ``spec``), augmented
    about ``augment_centre_mm`` when given."""
    from edge.localization import crop_resize, input_intrinsics
    from models.data import TrainData

    imgs, poses = [], []
    for path, pose in zip(images.paths, images.poses):
        img = imread(path)
        p = pose.as_vector("mm")
        pairs = [(img, p)] if augment_centre_mm is None else augmented_images(
            img, p, images.intrinsics.K, augment_centre_mm)  # fmt: skip
        for im, q in pairs:
            imgs.append(crop_resize(im, spec))
            poses.append(q)
    return TrainData(np.stack(imgs), np.stack(poses), object_id, "mcs",
                     input_intrinsics(images.intrinsics, spec), [], [])  # fmt: skip


def part_regressor(spec: ObjectSpec, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """Train the regressor on each training set and test it (module doc, Tables 2–4)."""
    from edge.localization import Evaluation, mean_pose
    from models.nets import NetConfig, input_spec
    from models.train import Inputs, TrainConfig, fit, predict
    from plugins.sim.scene import Scene

    d = obj_dir(out, spec)
    net = NetConfig(**REG_NET)
    ispec = input_spec(net)
    cfg = TrainConfig(net=net, threads=int(settings.get("threads") or 2),
                      **{**REG_TRAIN, **({"epochs": int(settings["epochs"])}
                                         if settings.get("epochs") else {})})  # fmt: skip
    sc = Scene.load(spec.scene)
    pl = sc.primary
    centre_mm = 1000.0 * (pl.R_world_mcs.T @ (sc.reference_m - pl.t_world_mcs))
    n = len(watchpose_set(d, clean=True).paths)
    trad_folder = d / "traditional"
    picks = traditional_pick(len(read_render_truth(trad_folder)), n)
    sfm = sfm_labels(d)
    t0 = time.perf_counter()
    tests = {"test_clean": render_set(d / "test", clean=True),
             "test_marker": render_set(d / "test", clean=False)}  # fmt: skip
    test_data = {k: load_train(v, ispec, spec.scene) for k, v in tests.items()}
    res: dict[str, Any] = {"object": spec.key, "net": REG_NET, "train": cfg.to_dict(),
                           "rolls_deg": list(AUG_ROLLS_DEG), "zoom_distances": list(AUG_DISTANCES),
                           "test_load_seconds": time.perf_counter() - t0, "runs": {}}  # fmt: skip
    runs: list[tuple[str, Callable[[], ImageSet], bool]] = [
        ("traditional_truth", lambda: render_set(trad_folder, True, picks), False),
        ("traditional_sfm", lambda: render_set(trad_folder, True, picks, sfm), False),
        ("watchpose", lambda: watchpose_set(d, clean=True), False),
        ("watchpose_with_marker", lambda: watchpose_set(d, clean=False), False),
        ("traditional_sfm_augmented", lambda: render_set(trad_folder, True, picks, sfm), True),
        ("watchpose_augmented", lambda: watchpose_set(d, clean=True), True),
    ]
    only = settings.get("runs")
    for name, make, aug in runs:
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        train = load_train(make(), ispec, spec.scene, centre_mm if aug else None)
        load_s = time.perf_counter() - t0
        log.info("%s regressor %s: %d images (%.0f s to load)", spec.key, name, len(train), load_s)
        fitted = fit(cfg, train, None, None, progress=True)
        base = mean_pose(train.poses)
        run: dict[str, Any] = {"train_images": len(train), "load_seconds": load_s,
                               "train_seconds": fitted.seconds,
                               "cache_seconds": fitted.cache_seconds,
                               "epoch_seconds": fitted.epoch_seconds}  # fmt: skip
        for tname, test in test_data.items():
            pred = predict(fitted.model, Inputs(fitted.model, test.images, ispec), len(test))
            ev = Evaluation(truth=test.poses, pred=pred, baseline_pose=base)
            bs = ev.baseline_summary()
            run[tname] = {"model": ev.summary().to_dict(),
                          "mean_pose_baseline": None if bs is None else bs.to_dict()}  # fmt: skip
        res["runs"][name] = run
        m = run["test_clean"]["model"]
        log.info("%s regressor %s: %.1f mm / %.2f° mean on the clean test views (%.0f s)", spec.key,
                 name, m["position_mm"]["mean"], m["rotation_deg"]["mean"], time.perf_counter() - t0)  # fmt: skip
    return res


# -- part: map -------------------------------------------------------------------------


def write_dataset(root: Path, images: ImageSet, scene: str, object_id: str, labels: str) -> Path:
    """A WatchPose dataset of ``images`` with their poses as its labels (MCS), written by the
    ``dataset`` sink as a collection session writes one (``labels`` names where they came
    from, recorded as the samples' tracker)."""
    import shutil

    from plugins.sim.scene import Scene

    shutil.rmtree(root, ignore_errors=True)
    host = PluginHost()
    sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=root),
                       {"min_free_mb": 0.0, "warn_free_mb": 0.0, "fsync": False})  # fmt: skip
    rig = Scene.load(scene).primary.rig
    sink.open(SessionInfo(session_id=f"paper-{labels}", started_unix_s=0.0, camera="sim",
                          tracker=labels, sinks=["dataset"], intrinsics=images.intrinsics,
                          rig=rig, out_dir=root,
                          config={"collect": {"object_id": object_id, "lambdas": [0.0]}}))  # fmt: skip
    try:
        for k, (path, pose) in enumerate(zip(images.paths, images.poses)):
            frame = Frame(imread(path), k * 100_000_000, images.intrinsics, "replay", k)
            sink.on_sample(Sample(frame_index=k, t_ns=frame.t_ns, pose=pose, pose_frame="mcs",
                                  tracker=labels), frame)  # fmt: skip
    finally:
        sink.close(SessionSummary(f"paper-{labels}"))
    return root


def localize_views(map_dir: Path, test: ImageSet, calib: Any) -> dict[str, Any]:
    """Each test view on its own (no prior, no tracking: a full relocalization) with the
    ``feature-map`` estimator: the share localized confidently and their errors (MCS)."""
    from edge.localization.evaluation import summarise

    host = PluginHost()
    est = host.create("estimator", "feature-map", PluginContext(host=host), {"map": str(map_dir)})
    in_object_frame = calib is not None and est.map.frame == "object"
    pos, rot, ms = [], [], []
    for i, (path, true) in enumerate(zip(test.paths, test.poses)):
        image = imread(path)
        est.reset()
        t0 = time.perf_counter()
        e = est.locate(Frame(image, 0, test.intrinsics, "replay", i))
        ms.append(1000.0 * (time.perf_counter() - t0))
        if not e.confident or e.pose is None:
            continue
        p = calib.to_mcs(e.pose) if in_object_frame else e.pose
        ep, er = pose_errors(p, true)
        pos.append(ep)
        rot.append(er)
    out: dict[str, Any] = {"views": len(test.paths), "confident": len(pos),
                           "confident_share": len(pos) / max(1, len(test.paths)),
                           "position_mm": stats(pos), "rotation_deg": stats(rot),
                           "ms_per_view": stats(ms)}  # fmt: skip
    if pos:
        out["summary"] = summarise(np.asarray(pos), np.asarray(rot)).to_dict()
    return out


def part_map(spec: ObjectSpec, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """The feature map built from each set and the ``feature-map`` estimator on the test
    views (module doc)."""
    from edge.collection.object_calibration import ObjectCalibration
    from edge.localization import build_map

    d = obj_dir(out, spec)
    calib = ObjectCalibration.load(d / "calibration.json")
    trad_folder = d / "traditional"
    n = len(watchpose_set(d, clean=True).paths)
    picks = traditional_pick(len(read_render_truth(trad_folder)), n)
    test = render_set(d / "test", clean=True)
    sets: list[tuple[str, Callable[[], Path]]] = [
        ("watchpose", lambda: d / "watchpose"),
        ("traditional_sfm", lambda: write_dataset(
            d / "dataset-traditional-sfm", render_set(trad_folder, False, picks, sfm_labels(d)),
            spec.scene, spec.scene, "sfm")),
        ("traditional_truth", lambda: write_dataset(
            d / "dataset-traditional-truth", render_set(trad_folder, False, picks), spec.scene,
            spec.scene, "truth")),
    ]  # fmt: skip
    res: dict[str, Any] = {"object": spec.key, "maps": {}}
    only = settings.get("runs")
    for name, make in sets:
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        ds = make()
        write_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        report = build_map(ds, d / f"map-{name}", write_refined=False)
        build_s = time.perf_counter() - t0
        log.info("%s map %s: built in %.0f s", spec.key, name, build_s)
        t0 = time.perf_counter()
        loc = localize_views(d / f"map-{name}", test, calib)
        rep = report.to_dict()
        res["maps"][name] = {"dataset_seconds": write_s, "build_seconds": build_s,
                             "localize_seconds": time.perf_counter() - t0,
                             "map": {k: v for k, v in rep.items()
                                     if isinstance(v, (int, float)) and not isinstance(v, bool)},
                             "test_clean": loc}  # fmt: skip
        log.info("%s map %s: %d of %d test views confident", spec.key, name, loc["confident"],
                 loc["views"])  # fmt: skip
    return res


# -- part: report ----------------------------------------------------------------------


def fmt(v: Any, digits: int = 1) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def report(results: Path = RESULTS) -> list[str]:
    """Markdown tables of every part whose JSON is in bench/results."""
    lines = ["| object | part | seconds | load before → after |", "| --- | --- | --- | --- |"]
    done: dict[str, dict[str, Any]] = {}
    for part in PARTS[:-1]:
        loaded = load_part(part, results)
        if loaded is not None:
            done[part] = j = loaded
            lines.append(f"| {part.rsplit('-', 1)[0]} | {part.rsplit('-', 1)[1]} | "
                         f"{j['seconds']:.0f} | {j['load']['before'][0]:.1f} → "
                         f"{j['load']['after'][0]:.1f} |")  # fmt: skip
    lines += ["", "| object | WatchPose kept (0.5/1/2 m) | frames | marker labels mm / ° "
              "(mean) | traditional video frames → picked | test views (marker visible) |",
              "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for key in OBJECTS:
        sets = done.get(f"{key}-sets")
        if sets is None:
            continue
        r = sets["results"]
        w = r["watchpose"]
        per = w["kept_per_shell"]
        err = w["marker_label_error"]
        lines.append(f"| {key} | {w['kept']} ({'/'.join(str(per.get(f'{x}m', 0)) for x in SHELLS)}) | "
                     f"{w['frames']} | {fmt(err['position_mm'].get('mean'), 2)} / "
                     f"{fmt(err['rotation_deg'].get('mean'), 3)} | "
                     f"{r['traditional']['video_frames']} → {r['traditional']['picked']} | "
                     f"{r['test']['views']} ({r['test']['marker_visible']}) |")  # fmt: skip
    sfm_rows = [(k, done[f"{k}-sfm"]["results"]) for k in OBJECTS if f"{k}-sfm" in done]
    if sfm_rows:
        lines += ["", "| object | registered | alignment residual mm (median) | SfM labels mm / ° "
                  "(mean) | SfM labels mm / ° (median) |", "| --- | --- | --- | --- | --- |"]  # fmt: skip
        for key, r in sfm_rows:
            e = r.get("sfm_label_error", {})
            p, q = e.get("position_mm", {}), e.get("rotation_deg", {})
            a = r.get("alignment", {}).get("residual_mm", {})
            lines.append(f"| {key} | {r['registered']}/{r['frames']} "
                         f"({100 * r['registered_share']:.0f} %) | {fmt(a.get('median'))} | "
                         f"{fmt(p.get('mean'))} / {fmt(q.get('mean'), 2)} | "
                         f"{fmt(p.get('median'))} / {fmt(q.get('median'), 2)} |")  # fmt: skip
    lines += regressor_tables(done)
    lines += map_table(done)
    return lines


# the paper's traditional / WatchPose ratios of the mean errors (location, orientation)
PAPER_RATIOS = {"original": (4.7, 3.9), "augmented": (23.0, 15.0)}
HEAD = ("| n | mean mm | mean ° | median mm | median ° | ≤10 mm/1° | ≤20 mm/2° | ≤50 mm/5° |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |")  # fmt: skip


def summary_cells(sm: dict[str, Any]) -> str:
    w = list(sm["within"].values())
    return (f"{sm['n']} | {sm['position_mm']['mean']:.1f} | {sm['rotation_deg']['mean']:.2f} | "
            f"{sm['position_mm']['median']:.1f} | {sm['rotation_deg']['median']:.2f} | "
            + " | ".join(f"{100 * x:.0f} %" for x in w) + " |")  # fmt: skip


def regressor_tables(done: dict[str, dict[str, Any]]) -> list[str]:
    """Tables 2, 3 and 4 (the paper's layout) of every regressor part done."""
    lines: list[str] = []
    for key in OBJECTS:
        j = done.get(f"{key}-regressor")
        if j is None:
            continue
        runs = j["results"]["runs"]

        def row(
            label: str, run: str, test: str = "test_clean", runs: dict[str, Any] = runs
        ) -> str | None:
            if test not in runs.get(run, {}):
                return None
            return f"| {label} | " + summary_cells(runs[run][test]["model"])

        tables = [
            (f"Table 2 ({key}, original images, trained and tested without the marker)", [
                row("traditional, SfM labels", "traditional_sfm"),
                row("traditional, true labels", "traditional_truth"),
                row("WatchPose", "watchpose")]),
            (f"Table 3 ({key}, WatchPose, train / test with or without the marker)", [
                row("without / without", "watchpose"),
                row("without / with", "watchpose", "test_marker"),
                row("with / without", "watchpose_with_marker"),
                row("with / with", "watchpose_with_marker", "test_marker")]),
            (f"Table 4 ({key}, augmented)", [
                row("traditional, SfM labels", "traditional_sfm_augmented"),
                row("WatchPose", "watchpose_augmented")]),
        ]  # fmt: skip
        for title, rows in tables:
            got = [r for r in rows if r is not None]
            if got:
                lines += ["", title, "", "| set " + HEAD[0], "| --- " + HEAD[1], *got]
        for kind, (a, b) in (("original", ("traditional_sfm", "watchpose")),
                             ("augmented", ("traditional_sfm_augmented", "watchpose_augmented"))):  # fmt: skip
            if a in runs and b in runs:
                ma, mb = runs[a]["test_clean"]["model"], runs[b]["test_clean"]["model"]
                rl = ma["position_mm"]["mean"] / mb["position_mm"]["mean"]
                ro = ma["rotation_deg"]["mean"] / mb["rotation_deg"]["mean"]
                pl, po = PAPER_RATIOS[kind]
                lines.append(f"\n{key}, {kind}: traditional / WatchPose mean error {rl:.2f}× "
                             f"location, {ro:.2f}× orientation (paper {pl}×, {po}×)")  # fmt: skip
    return lines


def map_table(done: dict[str, dict[str, Any]]) -> list[str]:
    """The feature-map estimator built from each set, on the test views."""
    rows = []
    for key in OBJECTS:
        j = done.get(f"{key}-map")
        if j is None:
            continue
        for name, m in j["results"]["maps"].items():
            t = m["test_clean"]
            p, q = t["position_mm"], t["rotation_deg"]
            rows.append(f"| {key} | {name} | {m['map'].get('views')} | {m['map'].get('points')} | "
                        f"{m['build_seconds']:.0f} | {100 * t['confident_share']:.0f} % | "
                        f"{fmt(p.get('mean'))} / {fmt(q.get('mean'), 2)} | "
                        f"{fmt(p.get('median'))} / {fmt(q.get('median'), 2)} |")  # fmt: skip
    if not rows:
        return []
    return ["", "| object | map from | views | points | build s | test views confident | "
            "mm / ° (mean) | mm / ° (median) |", "| --- | --- | --- | --- | --- | --- | --- | --- |",
            *rows]  # fmt: skip


# -- driver ----------------------------------------------------------------------------


def result_path(part: str, results: Path = RESULTS, runs: list[str] | None = None) -> Path:
    """``paper-PART.json``; a regressor or map part run for some of its runs only
    (``--paper-runs``) writes ``paper-PART.RUN+RUN.json``, which the report merges."""
    return results / (f"paper-{part}.{'+'.join(runs)}.json" if runs else f"paper-{part}.json")


def load_part(part: str, results: Path) -> dict[str, Any] | None:
    """A part's JSON, with the runs (regressor) or maps (map) of its ``--paper-runs``
    pieces merged in; None when none exists."""
    main = results / f"paper-{part}.json"
    files = ([main] if main.is_file() else []) + sorted(results.glob(f"paper-{part}.*.json"))
    docs: list[dict[str, Any]] = [json.loads(f.read_text()) for f in files]
    if not docs:
        return None
    first = docs[0]
    for doc in docs[1:]:
        for key in ("runs", "maps"):
            if key in doc["results"]:
                first["results"].setdefault(key, {}).update(doc["results"][key])
        first["seconds"] += doc["seconds"]
    return first


def run_part(
    part: str,
    out: Path,
    *,
    force: bool = False,
    settings: dict[str, Any] | None = None,
    results: Path = RESULTS,
    argv: list[str] | None = None,
    runner: Callable[[str, Path, dict[str, Any]], dict[str, Any]] | None = None,
) -> Path | None:
    """Run ``part`` unless its JSON exists (``force``: again); returns the JSON written, or
    None when skipped. ``runner`` replaces the part's own function (tests)."""
    settings = settings or {}
    pieces = settings.get("runs") if part.endswith(("-regressor", "-map")) else None
    path = result_path(part, results, pieces)
    if part == "report":
        print("\n".join(report(results)))
        return None
    if path.is_file() and not force:
        print(f"{part}: done ({path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}); "
              "--force runs it again")  # fmt: skip
        return None
    key, step = part.rsplit("-", 1)
    spec = OBJECTS[key]
    load_before = os.getloadavg()
    commit = git_commit()  # the code that runs (a commit made meanwhile is not it)
    t0 = time.perf_counter()
    if runner is not None:
        res = runner(part, out, settings)
    elif step == "sets":
        res = part_sets(spec, out, settings)
    elif step == "sfm":
        ensure_sets(spec, out, results)
        res = part_sfm(spec, out, settings, results)
    else:
        ensure_sets(spec, out, results)
        ensure_sfm(spec, out, results)
        run = part_regressor if step == "regressor" else part_map
        res = run(spec, out, settings)
    doc = {
        "part": part,
        "scale": "paper",
        "commit": commit,
        "command": "python -m bench.bench_paper_experiment " + shlex.join(argv or []),
        "settings": settings,
        "seconds": time.perf_counter() - t0,
        "load": {
            "before": list(load_before),
            "after": list(os.getloadavg()),
            "cpus": os.cpu_count(),
        },
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "results": res,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
    tmp.replace(path)
    print(f"{part}: {doc['seconds']:.0f} s → {path}")
    return path


def main(args: argparse.Namespace, argv: list[str]) -> int:
    lambdas = [float(x) for x in args.paper_lambdas.split(",")] if args.paper_lambdas else None
    settings = {k: v for k, v in (("lambdas", lambdas), ("target", args.paper_target),
                ("max_frames", args.paper_max_frames),
                ("test_views", args.paper_test_views), ("epochs", args.paper_epochs),
                ("runs", [r for r in args.paper_runs.split(",") if r])) if v}  # fmt: skip
    run_part(args.part, args.out, force=args.force, settings=settings, argv=argv,
             results=args.results or RESULTS)  # fmt: skip
    return 0
