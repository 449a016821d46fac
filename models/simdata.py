"""Training and test views rendered by the simulator in memory, with ground truth.

For the model-building script and the benchmarks (``watchpose train`` reads folders
instead: ``watchpose sim render`` writes them). Views come from the simulator's own
trajectories (:mod:`plugins.sim.trajectory`): ``random`` (the paper's test set: static
views 0.5–2 m from the object looking at it, any number of them), ``traditional`` (video
around the object at the shells, 2 Hz) or a recorded list of camera poses (a collected
dataset's). Each view is rendered with the marker and, with ``clean``, without it (the
truth for inpainting: "rendered without the marker").

Labels are the primary rig's camera pose in the MCS, millimetres (the dataset's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from edge import PluginContext
from edge.localization import InputSpec, crop_resize, input_intrinsics
from models.data import TrainData

if TYPE_CHECKING:
    from plugins.sim.trajectory import Kinematics

DEFAULT_SIZE = (640, 360)  # 16:9, rendered then area-resized like a 1280×720 frame


@dataclass
class RenderedViews:
    """Views with the marker (``marker``) and without (``clean``, or None), same labels."""

    marker: TrainData
    clean: TrainData | None
    seconds: float

    def without_marker(self) -> TrainData:
        """The views without the marker (rendered with ``clean=True``)."""
        if self.clean is None:
            raise ValueError("these views were rendered without their clean images")
        return self.clean


class _Poses:
    """A trajectory of fixed static views ``(R_world←cam, position_world)``."""

    static_views = True

    def __init__(self, views: Sequence[tuple[np.ndarray, np.ndarray]], fps: float = 1.0) -> None:
        self.views = list(views)
        self.fps = fps
        self.duration_s = len(self.views) / fps

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        k = int(min(len(self.views) - 1, max(0, np.floor(t_s * self.fps + 1e-9))))
        R, p = self.views[k]
        return R.copy(), p.copy()

    def kinematics(self, t_s: float, lever_arm_cam: np.ndarray | None = None) -> Kinematics:
        from plugins.sim.trajectory import Kinematics

        R, p = self.pose(t_s)
        z = np.zeros(3)
        return Kinematics(float(t_s), R, p, z, z.copy(), z.copy())

    def frame_times(self, n: int | None = None) -> np.ndarray:
        n = len(self.views) if n is None else min(int(n), len(self.views))
        return (np.arange(n, dtype=np.float64) + 0.5) / self.fps


def random_views(scene: Any, n: int, seed: int, **kw: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random static views of the simulator's ``random`` trajectory (0.5–2 m)."""
    from plugins.sim.trajectory import RandomViews

    return list(RandomViews(scene.layout(), seed=seed, n_views=n, **kw).views)


def render(
    host: Any,
    spec: InputSpec,
    *,
    scene: str = "pump-room",
    views: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    trajectory: str = "",
    n: int = 0,
    seed: int = 0,
    clean: bool = True,
    size: tuple[int, int] = DEFAULT_SIZE,
    hfov_deg: float | None = None,
    progress: bool = False,
    **camera_options: Any,
) -> RenderedViews:
    """Render ``views`` (world poses), or ``n`` views of ``trajectory`` (``random`` or a
    simulator trajectory kind, first ``n`` frames), of ``scene`` at ``size``; preprocess
    for ``spec``. Returns the with-marker and (``clean``) marker-free sets."""
    import time

    from tqdm import tqdm

    from plugins.sim.camera import DEFAULT_HFOV_DEG, SimCamera
    from plugins.sim.scene import Scene

    sc = Scene.load(scene)
    ctx = PluginContext(host=host)
    opts = dict(
        width=size[0],
        height=size[1],
        hfov_deg=hfov_deg or DEFAULT_HFOV_DEG,
        seed=seed,
        render_clean=clean,
        **camera_options,
    )
    if views is None and trajectory == "random":
        views = random_views(sc, n, seed)
    if views is not None:
        cam = SimCamera.with_scene(ctx, sc, _Poses(views), **opts)
    else:
        cam = SimCamera.with_scene(ctx, sc, None, trajectory=trajectory, frames=n, **opts)
    t0 = time.monotonic()
    intr = cam.open()
    total = cam.frame_count()
    primary = sc.primary.rig.name
    imgs, cleans, poses = [], [], []
    try:
        with tqdm(total=total, desc=f"render {scene}", unit="view", disable=not progress) as bar:
            while (f := cam.read()) is not None:
                assert f.truth is not None  # the simulator's frames carry their ground truth
                v = np.asarray(f.truth["rigs"][primary]["camera_pose_mcs"], dtype=np.float64)
                poses.append(np.concatenate([v[:3] * 1000.0, v[3:]]))
                imgs.append(crop_resize(f.image, spec))  # small at once: thousands of views
                if clean:
                    cleans.append(crop_resize(f.truth["clean_image"], spec))
                bar.update(1)
    finally:
        cam.close()
    poses_mm = np.stack(poses)
    rigs = [pl.rig.name for pl in sc.rigs]
    source = {"kind": "sim", "scene": scene, "views": len(poses), "seed": seed, "size": list(size)}

    def data(images: list[np.ndarray], kind: str) -> TrainData:
        return TrainData(
            images=np.stack(images),
            poses=poses_mm.copy(),
            object_id=sc.name,
            frame="mcs",
            intrinsics=input_intrinsics(intr, spec),
            rig_names=list(rigs),
            sources=[{**source, "images": kind}],
        )

    marker = data(imgs, "marker")
    clean_set = data(cleans, "clean") if clean else None
    return RenderedViews(marker, clean_set, time.monotonic() - t0)
