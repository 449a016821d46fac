"""Simulated *collected* datasets for the post-processing tests and benchmark.

:func:`make_dataset` renders static views of a simulator scene that look at the marker
(random azimuth, elevation 30–75°, aim jitter, roll jitter, at the given distances from
the marker), tracks each view with a real tracker plugin as collection would, and writes
the tracked samples through the real ``dataset`` sink (PNG, poses in mm, shell and
viewpoint from the virtual balls). With ``truth_dir`` it also writes the marker-free
twin of every view (``clean/NNNNNN.png``, the simulator's ``render_clean``) and the true
``T_cam←MCS`` (``truth.jsonl``): the ground truth of inpainting. Views the tracker does
not track are skipped (as the collection gates would).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge import geometry
from edge.collection.processor import CollectConfig
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.types import Sample


class MarkerViews:
    """Static views (the ``Trajectory`` protocol of ``plugins.sim``): view ``k`` is shown
    during ``[k/fps, (k+1)/fps)``."""

    static_views = True

    def __init__(self, views: list[tuple[np.ndarray, np.ndarray]], fps: float = 1.0) -> None:
        self.views = views
        self.fps = fps
        self.duration_s = len(views) / fps

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        k = int(min(len(self.views) - 1, max(0, math.floor(t_s * self.fps + 1e-9))))
        R, p = self.views[k]
        return R.copy(), p.copy()

    def frame_times(self, n: int | None = None) -> np.ndarray:
        n = len(self.views) if n is None else min(int(n), len(self.views))
        return (np.arange(n, dtype=np.float64) + 0.5) / self.fps

    def kinematics(self, t_s: float, lever_arm_cam: np.ndarray | None = None) -> Any:
        from plugins.sim.trajectory import Kinematics

        R, p = self.pose(t_s)
        z = np.zeros(3)
        return Kinematics(float(t_s), R, p, z, z.copy(), z.copy())


def marker_views(
    layout: Any, distances_m: list[float], per_distance: int, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``(R_world←cam, position, distance)`` looking near the marker from each distance."""
    rng = np.random.default_rng([seed, 11])
    m = layout.T_world_mcs[:3, 3]
    out = []
    for d in distances_m:
        k = 0
        while k < per_distance:
            az = rng.uniform(0, 2 * math.pi)
            el = math.radians(rng.uniform(30, 75))
            p = m + d * np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            if not layout.is_free(p, 0.05):
                continue
            target = m + np.append(rng.normal(size=2) * 0.12 * d, 0.0)
            R = geometry.look_at(p, target) @ geometry.rodrigues([0, 0, rng.uniform(-0.3, 0.3)])
            out.append((R, p, d))
            k += 1
    return out


def make_dataset(
    out: Path,
    distances_m: list[float],
    per_distance: int,
    *,
    scene: str = "pump-room",
    rig: str = "aruco",
    tracker: str = "aruco",
    width: int = 640,
    height: int = 480,
    seed: int = 0,
    truth_dir: Path | None = None,
    host: PluginHost | None = None,
    object_id: str = "pump-room",
    noise: bool = True,
) -> int:
    """Render, track and write a dataset to ``out``; returns the number of samples."""
    from plugins.sim.camera import SimCamera
    from plugins.sim.scene import Scene, load_rig

    host = host or PluginHost()
    sc = Scene.load(scene).with_primary_rig(load_rig(rig))
    layout = sc.layout()
    views = marker_views(layout, distances_m, per_distance, seed)
    ctx = PluginContext(host=host)
    cam = SimCamera.with_scene(
        ctx,
        sc,
        MarkerViews([(R, p) for R, p, _ in views]),
        width=width,
        height=height,
        render_clean=truth_dir is not None,
        auto_exposure=False,
        noise=noise,
        seed=seed,
    )
    intr = cam.open()
    rig_obj = sc.primary.rig
    tctx = PluginContext(host=host, rig=rig_obj, intrinsics=intr)
    trk = host.create("tracker", tracker, tctx, {})
    cfg = CollectConfig(
        shells=sorted(set(distances_m)) if len(set(distances_m)) > 1 else [0.5, 1.0, 2.0]
    )
    balls = cfg.build_balls(np.zeros(3))
    sink = host.create(
        "sink",
        "dataset",
        PluginContext(host=host, out_dir=out),
        {"min_free_mb": 0.0, "warn_free_mb": 0.0, "fsync": False},
    )
    config = {"collect": {"shells": cfg.shells, "lambdas": [0.0], "object_id": object_id}}
    sink.open(
        SessionInfo(
            session_id="sim",
            started_unix_s=time.time(),
            camera="sim",
            tracker=tracker,
            sinks=["dataset"],
            intrinsics=intr,
            rig=rig_obj,
            out_dir=out,
            config=config,
        )
    )
    if truth_dir is not None:
        (truth_dir / "clean").mkdir(parents=True, exist_ok=True)
    truth_lines: list[str] = []
    n = 0
    try:
        while True:
            frame = cam.read()
            if frame is None:
                break
            if hasattr(trk, "rig_tracker"):
                trk.rig_tracker.reset()
            tk = trk.track(frame)
            if tk.rig_pose is None:
                continue
            pose = tk.rig_pose.camera_pose()
            shell, vp, _ = balls.locate(pose.position)
            sample = Sample(
                frame_index=frame.index,
                t_ns=frame.t_ns,
                pose=pose,
                pose_frame="mcs",
                shell_m=None if shell is None else float(balls.balls[shell].radius_m),
                viewpoint=vp if shell is not None else None,
                tracker=tracker,
                elements=tk.rig_pose.elements,
                reprojection_error=tk.rig_pose.reprojection_error,
                reliability=tk.rig_pose.reliability,
            )
            sink.on_sample(sample, frame)
            if truth_dir is not None:
                assert frame.truth is not None  # the simulator's frames carry their truth
                cv2.imwrite(
                    str(truth_dir / "clean" / f"{sample.index:06d}.png"), frame.truth["clean_image"]
                )
                rp = next(iter(frame.truth["rigs"].values()))
                truth_lines.append(
                    json.dumps(
                        {
                            "index": sample.index,
                            "distance_m": views[frame.index][2],
                            "R": np.asarray(rp["R"]).tolist(),
                            "t": np.asarray(rp["t"]).tolist(),
                        }
                    )
                    + "\n"
                )
            n += 1
    finally:
        sink.close(SessionSummary("sim"))
        trk.close()
        cam.close()
        if truth_dir is not None:
            (truth_dir / "truth.jsonl").write_text("".join(truth_lines))
    return n
