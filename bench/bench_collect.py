"""Benchmarks of the collection path (issue 5). Run from the repository root::

    .venv/bin/python -m bench.bench_collect                # every section
    .venv/bin/python -m bench.bench_collect --only blur nn  # some sections
    .venv/bin/python -m bench.bench_collect --json out.json
    .venv/bin/python -m bench.bench_collect --study 300 --json study.json  # sim + loop
    .venv/bin/python -m bench.bench_collect --pictures docs/img            # docs picture

Sections (each a function ``bench_<name>(args) -> Bench``; add one to ``SECTIONS`` to
extend):

* ``blur`` — :func:`edge.collection.blur.blur_effect` against ``skimage.measure.blur_effect`` on the
  same 1024×768 grey frame (ratio = ours / skimage), plus the 1280×720 → 1024 working-width
  measurement the gate does and the colour path;
* ``nn`` — the λ gate's neighbour query (:class:`edge.collection.balls.SphereGrid`) against a
  numpy brute-force nearest search, per query, with 500 / 5 000 / 50 000 kept viewpoints;
* ``processor`` — :meth:`edge.collection.processor.CollectionProcessor.process` per frame at 1280×720
  with 5 000 kept viewpoints on the current ball (tracking excluded): the typical reject
  path (λ), untracked frames, the accept path (all gates incl. blur) and the overlay;
* ``gates`` — each gate alone on one candidate (the cost that orders the chain).

``--study FRAMES`` runs :func:`coverage_study` instead: coverage reached against frames
seen for the guided and the traditional simulator trajectory with λ ∈ {0, 0.2, 0.4},
through the real frame loop (sim camera → aruco tracker → processor; the guided operator
follows the published hints).

Times are medians of repeated calls on a shared machine: read the ratios, and run twice.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import Any, cast

import cv2
import numpy as np

from bench.harness import Bench
from edge import geometry
from edge.cli.startup import register_config_sections
from edge.collection.balls import SphereGrid, nearest_brute_force
from edge.collection.blur import BlurMeter, blur_effect
from edge.collection.gates import Candidate
from edge.collection.processor import CollectConfig, CollectionProcessor
from edge.host.interfaces import MotionSink
from edge.host.loop import TrackingOnly
from edge.host.session_info import FrameResult, SessionInfo
from edge.rig import nestmarker
from edge.types import Frame, Intrinsics, RigPose, Tracking

W, H = 1280, 720
INTR = Intrinsics.from_fov(W, H, 65.0)
RIG = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7)


def textured(h: int, w: int, seed: int = 0, sigma: float = 0.8) -> np.ndarray:
    """A sharp-ish grey test frame (blur metric well under 0.5)."""
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), sigma)


def random_unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return cast("np.ndarray", v / np.linalg.norm(v, axis=1, keepdims=True))


def tracking_at(eye: np.ndarray) -> Tracking:
    R_wc = geometry.look_at(eye, np.zeros(3), up=(0.0, 1.0, 0.0))
    rp = RigPose("nest", R_wc.T, -R_wc.T @ eye, 0.3, 0.95, ("big",), "bench")
    return Tracking(observations=[], rig_pose=rp)


# -- sections ------------------------------------------------------------------------------


def bench_blur(args: argparse.Namespace) -> Bench:
    from skimage.measure import blur_effect as sk_blur_effect

    b = Bench("blur metric rho (Crete et al.), 1024x768 grey unless stated")
    gray = textured(768, 1024, 1)
    diff = abs(blur_effect(gray) - sk_blur_effect(gray))
    print(f"|ours - skimage| on the benchmark frame: {diff:.2e}")
    base = b.time(
        "skimage.measure.blur_effect", lambda: sk_blur_effect(gray), repeat=args.repeat_slow
    )
    b.time("edge.collection.blur.blur_effect (uint8 integer path)", lambda: blur_effect(gray),
           repeat=args.repeat, baseline=base)  # fmt: skip
    frame = textured(H, W, 2)
    meter = BlurMeter(1024)
    b.time("BlurMeter(1024).measure on 1280x720 (resize+metric)", lambda: meter.measure(frame),
           repeat=args.repeat, baseline=base)  # fmt: skip
    colour = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    colour[:, :, 0] = textured(768, 1024, 3)
    b.time("edge.collection.blur.blur_effect (BGR float64 path)", lambda: blur_effect(colour),
           repeat=args.repeat_slow, baseline=base)  # fmt: skip
    return b


def bench_nn(args: argparse.Namespace) -> Bench:
    b = Bench("lambda gate: nearest kept viewpoint within lambda, per query")
    rng = np.random.default_rng(4)
    queries = random_unit(rng, 200)
    for n in (500, 5000, 50000):
        lam = max(0.01, 1.2 * math.sqrt(4.0 / n))  # about as dense as a λ-gated ball of n
        pts = random_unit(rng, n)
        grid = SphereGrid(lam)
        for p in pts:
            grid.add(p)

        def brute(pts: np.ndarray = pts) -> None:
            for q in queries:
                nearest_brute_force(pts, q)

        def hashed(grid: SphereGrid = grid, lam: float = lam) -> None:
            for q in queries:
                grid.nearest_within(q, lam)

        base = b.time(f"brute force numpy, n={n}", brute, repeat=args.repeat_nn, per=len(queries))
        b.time(f"SphereGrid (cell=lambda={lam:.3f}), n={n}", hashed, repeat=args.repeat_nn,
               baseline=base, per=len(queries))  # fmt: skip
    return b


def _prefilled_processor(n_kept: int, lam: float) -> CollectionProcessor:
    """A processor whose 1 m ball already holds ``n_kept`` viewpoints in the x < 0 half of
    the upper hemisphere (the x > 0 half stays free for the accept path)."""
    cfg = CollectConfig(lambdas=[lam], blur_width=1024)
    cfg.validate()
    proc = CollectionProcessor(cfg, RIG, INTR)
    ball = proc.balls.balls[1]
    rng = np.random.default_rng(7)
    while ball.n_kept < n_kept:
        v = random_unit(rng, 1)[0]
        if v[2] < 0.05 or v[0] > -0.02:
            continue
        if ball.passes_lambda(v):
            ball.add(v)
    return proc


def bench_processor(args: argparse.Namespace) -> Bench:
    n_kept = args.kept
    lam = 0.01  # 5 000 viewpoints fill ~30 % of a quarter sphere at this λ
    b = Bench(f"collection path per frame at {W}x{H}, {n_kept} kept viewpoints (tracking excluded)")
    proc = _prefilled_processor(n_kept, lam)
    ball = proc.balls.balls[1]
    print(f"prefilled: {ball.n_kept} kept on the 1 m ball, coverage {ball.coverage:.1%}")
    image = cv2.cvtColor(textured(H, W, 5), cv2.COLOR_GRAY2BGR)
    kept = ball.kept()
    t = [0]

    def frame() -> Frame:
        t[0] += 33_000_000
        return Frame(image, t[0], INTR, "bench", t[0] // 33_000_000, exposure_s=0.004)

    # λ rejects: a viewpoint right next to a kept one (the common case once a region is done)
    near = [tracking_at(1.0 * (v + 0.002 * random_unit(np.random.default_rng(i), 1)[0]))
            for i, v in enumerate(kept[:200])]  # fmt: skip
    i = [0]

    def reject_lambda() -> FrameResult:
        i[0] = (i[0] + 1) % len(near)
        r = proc.process(frame(), near[i[0]])
        assert r.rejected == "lambda", r.rejected
        return r

    untracked = Tracking()
    b.time("untracked frame (rejected: not_tracked)", lambda: proc.process(frame(), untracked),
           repeat=args.repeat)  # fmt: skip
    base = b.time("typical reject path (rejected: lambda)", reject_lambda, repeat=args.repeat)
    # accept path: fresh viewpoints in the free half, λ apart, slow motion
    rng = np.random.default_rng(9)
    free: list[np.ndarray] = []
    grid = SphereGrid(lam)
    while len(free) < args.repeat + 10:
        v = random_unit(rng, 1)[0]
        if v[2] < 0.05 or v[0] < 0.05 or grid.nearest_within(v, lam) is not None:
            continue
        grid.add(v)
        free.append(v)
    free_tr = [tracking_at(1.0 * v) for v in free]
    j = [0]

    def accept() -> FrameResult:
        r = proc.process(frame(), free_tr[j[0]])
        j[0] += 1
        assert r.sample is not None, r.rejected
        return r

    proc.config.max_pose_gap_s = 1e-9  # consecutive accept frames jump: no pose speed
    proc.gates.pose_motion.max_gap_ns = 0
    b.time("accept path (all gates, blur at 1024 wide)", accept, repeat=args.repeat, warmup=3,
           baseline=base)  # fmt: skip
    fr = frame()
    res = proc.process(fr, near[0])
    b.time("draw_overlay (AR view, 1280x720)", lambda: proc.draw_overlay(fr, res),
           repeat=args.repeat, baseline=base)  # fmt: skip
    return b


def bench_gates(args: argparse.Namespace) -> Bench:
    """Each gate alone on one candidate (1280×720, 5 000 kept viewpoints on the ball), the
    cost that orders the chain (cheapest first)."""
    b = Bench(f"one gate alone, per call, {W}x{H}, {args.kept} kept viewpoints")
    proc = _prefilled_processor(args.kept, 0.01)
    g = proc.gates
    image = cv2.cvtColor(textured(H, W, 5), cv2.COLOR_GRAY2BGR)
    tr = tracking_at(1.0 * proc.balls.balls[1].kept()[0])
    c = Candidate(frame=Frame(image, 0, INTR, "bench", 0, exposure_s=0.004), tracking=tr)
    g.pose_motion.update(-30_000_000, np.eye(3), np.zeros(3))  # a previous pose: pose speeds
    g.shell_gate(c)
    pose = c.pose
    assert pose is not None  # the shell gate found the rig
    g.pose_motion.update(0, pose.rotation_world_cam(), pose.position)
    base = b.time("tracking", lambda: g.tracking_gate(c), repeat=args.repeat * 10)
    b.time("shell (pose to the ball frame, locate)", lambda: g.shell_gate(c),
           repeat=args.repeat * 10, baseline=base)  # fmt: skip
    b.time("object in view (project the object's centre)", lambda: g.object_view_gate(c),
           repeat=args.repeat * 10, baseline=base)  # fmt: skip
    b.time("lambda (nearest kept viewpoint)", lambda: g.lambda_gate(c),
           repeat=args.repeat * 10, baseline=base)  # fmt: skip
    b.time("motion (pose-based speeds and blur)", lambda: g.motion_gate(c),
           repeat=args.repeat * 10, baseline=base)  # fmt: skip
    b.time("blur (Crete metric at 1024 wide)", lambda: g.blur_gate(c), repeat=args.repeat,
           baseline=base)  # fmt: skip
    return b


def make_pictures(out_dir: str, frames: int = 300) -> list[str]:
    """The docs' overlay picture: the AR view of the last tracked simulator frame (sim
    camera + aruco tracker through the real processor, the main job's settings). Not a benchmark; run with
    ``--pictures DIR``. (The coverage picture comes from ``watchpose coverage``.)"""
    import tempfile
    from pathlib import Path

    from edge.collection.object_calibration import ObjectCalibration
    from edge.collection.processor import processor_factory
    from edge.host import config as edge_config
    from edge.host.parts import build_parts
    from edge.host.registry import PluginHost
    from edge.host.session_info import SessionInfo
    from plugins.sim.scene import Scene

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    host = PluginHost()
    # the main job's settings (three-marker rig, object box, region), its object calibration
    # taken from the simulator's truth, a traditional walk at 1280×720
    repo = Path(__file__).resolve().parents[1]
    demo = repo / "configs" / "demo.toml"
    scene = Scene.load(edge_config.load(demo).options("camera", "sim")["scene"])
    T = np.linalg.inv(scene.primary.T_world_mcs) @ scene.T_world_object
    cal = ObjectCalibration(R_mcs_object=T[:3, :3], t_mcs_object=T[:3, 3],
                            ball_centre_mcs=T[:3, 3])  # fmt: skip
    cal_path = Path(tempfile.mkdtemp()) / "object.json"
    cal.save(cal_path)
    cfg = edge_config.load(
        demo,
        [
            "camera.sim.width=1280",
            "camera.sim.height=720",
            f"camera.sim.frames={frames}",
            'camera.sim.trajectory="traditional"',
            "camera.sim.rush_prob=0",
            "collect.lambdas=[0.15]",
            f'collect.object_calibration="{cal_path}"',
            f'session.rig="{repo / "plugins/sim/scenes/pump-plinth-rig.json"}"',
        ],
        **{"session.camera": "sim", "session.tracker": "aruco"},
    )
    parts = build_parts(host, cfg)
    intr = parts.camera.open()
    info = SessionInfo("pictures", 0.0, "sim", "aruco", [], intr, parts.rig, None, cfg.to_dict())
    proc = processor_factory(cfg)(info)
    rig = parts.rig or getattr(parts.tracker, "rig", None)
    proc.rig = rig
    best: tuple[Frame, FrameResult, float] | None = None
    tracker = parts.tracker
    assert tracker is not None  # the sim camera knows its marker (need_tracker)
    try:
        while True:
            fr = parts.camera.read()
            if fr is None:
                break
            res = proc.process(fr, tracker.track(fr))
            d = res.metrics.get("distance_m")
            candidate = res.tracking.tracked and res.hint is not None
            if (
                candidate and d is not None and (best is None or abs(d - 1.0) < best[2])
            ):  # the view nearest 1 m
                best = (fr, res, abs(d - 1.0))
    finally:
        parts.camera.close()
    written = []
    if best is not None:
        path = out / "collection-overlay.jpg"
        cv2.imwrite(str(path), proc.draw_overlay(best[0], best[1]))
        written.append(str(path))
    print("coverage after", frames, "frames:", proc.coverage(), proc.summary_extra())
    return written


class _CoverageRecorder(TrackingOnly):
    """Wraps the collection processor to record mean coverage over the shells per frame."""

    def __init__(self, proc: CollectionProcessor) -> None:
        self.proc = proc
        self.curve: list[tuple[int, float, int]] = []  # (frames seen, mean coverage, kept)

    @property
    def motion_monitor(self) -> MotionSink | None:
        return self.proc.motion_monitor

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        r = self.proc.process(frame, tracking)
        cov = self.proc.coverage()
        self.curve.append((self.proc.frames, sum(cov.values()) / len(cov), self.proc.kept))
        return r

    def status(self) -> str:
        return self.proc.status()

    def summary_extra(self) -> dict[str, Any]:
        return self.proc.summary_extra()


def coverage_study(
    trajectories: tuple[str, ...] = ("guided", "traditional"),
    lambdas: tuple[float, ...] = (0.0, 0.2, 0.4),
    frames: int = 300,
    size: tuple[int, int] = (640, 480),
    scene: str = "pump-room",
    object_calibration: str = "",
    config: str | None = None,
) -> list[dict[str, Any]]:
    """Coverage reached against frames seen, per trajectory and λ (the paper's Table 5
    idea), through the real loop: sim camera → aruco → collection processor (the guided
    operator follows the published hints). ``object_calibration`` (from ``watchpose
    calibrate-object --from-sim SCENE``) centres the balls on the object's reference point,
    which the simulated operator walks around. ``config`` (a session TOML such as
    ``configs/demo.toml``) supplies everything else (region, fps, gates). Returns one record
    per run."""
    from edge.collection.processor import processor_factory
    from edge.host import config as edge_config
    from edge.host.loop import Session
    from edge.host.parts import build_parts
    from edge.host.registry import PluginHost

    runs = []
    for trajectory in trajectories:
        for lam in lambdas:
            host = PluginHost()
            cfg = edge_config.load(
                config,
                [
                    f"camera.sim.scene={scene}",
                    f"camera.sim.trajectory={trajectory}",
                    f"camera.sim.width={size[0]}",
                    f"camera.sim.height={size[1]}",
                    f"collect.lambdas=[{lam}]",
                    f'collect.object_calibration="{object_calibration}"',
                ],
                **{
                    "session.camera": "sim",
                    "session.tracker": "aruco",
                    "session.max_frames": frames,
                    "session.status_interval_s": 1e9,
                    "session.sinks": [],
                },
            )
            parts = build_parts(host, cfg)
            made = processor_factory(cfg)
            holder: list[_CoverageRecorder] = []

            def factory(
                info: SessionInfo,
                made: Callable[[SessionInfo], CollectionProcessor] = made,
                holder: list[_CoverageRecorder] = holder,
            ) -> _CoverageRecorder:
                holder.append(_CoverageRecorder(made(info)))
                return holder[0]

            summary = Session(host, cfg, parts, processor_factory=factory).run()
            rec = holder[0]
            marks = {}
            for n, cov, _ in rec.curve:
                for m in (50, 100, 200, 300, 500, 1000):
                    if n == m:
                        marks[m] = round(cov, 4)
            runs.append(
                {
                    "trajectory": trajectory,
                    "lambda": lam,
                    "frames": summary.processed,
                    "tracked": summary.tracked,
                    "kept": summary.accepted,
                    "coverage": rec.proc.coverage(),
                    "mean_coverage_at_frames": marks,
                    "rejected": dict(summary.rejected),
                }
            )
            print(json.dumps(runs[-1]))
    return runs


SECTIONS: dict[str, Callable[[argparse.Namespace], Bench]] = {
    "blur": bench_blur,
    "nn": bench_nn,
    "processor": bench_processor,
    "gates": bench_gates,
}


def main(argv: list[str] | None = None) -> int:
    register_config_sections()  # the wings' config tables, as `watchpose` starts
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="*", choices=sorted(SECTIONS), help="sections to run")
    p.add_argument("--repeat", type=int, default=200, help="timed calls per fast case")
    p.add_argument("--repeat-slow", type=int, default=15, help="timed calls per slow case")
    p.add_argument("--repeat-nn", type=int, default=20, help="timed batches per NN case")
    p.add_argument("--kept", type=int, default=5000, help="kept viewpoints on the ball")
    p.add_argument("--json", metavar="FILE", help="also write all figures as JSON")
    p.add_argument("--pictures", metavar="DIR", help="only draw the docs' pictures into DIR")
    p.add_argument("--study", type=int, metavar="FRAMES",
                   help="only run the coverage-vs-frames study (sim + loop), FRAMES per run")  # fmt: skip
    p.add_argument("--object-calibration", default="", metavar="JSON",
                   help="--study: centre the balls on the calibrated object (recommended)")  # fmt: skip
    p.add_argument("--config", default=None, metavar="TOML",
                   help="--study: session config to start from, e.g. configs/demo.toml")  # fmt: skip
    args = p.parse_args(argv)
    if args.study:
        runs = coverage_study(
            frames=args.study, object_calibration=args.object_calibration, config=args.config
        )
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(runs, fh, indent=2)
        return 0
    if args.pictures:
        for path in make_pictures(args.pictures):
            print("wrote", path)
        return 0
    out = {}
    for name in args.only or list(SECTIONS):
        bench = SECTIONS[name](args)
        bench.report()
        out[name] = [
            {"label": t.label, "median_ms": t.median_ms, "p90_ms": t.p90_ms, "ratio": t.ratio}
            for t in bench.results
        ]
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
