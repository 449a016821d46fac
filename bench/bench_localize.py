"""Latency of the shipped pose model and the frame rate of the whole ``localize`` loop.

* **Inference per frame** (a 1280×720 BGR frame → pose, preprocessing included):
  onnxruntime with 1 and 2 threads against the same network in torch (1 and 2 threads),
  and the one-thread figure split into the graph and the preprocessing (against the
  one-step ``INTER_AREA`` resize it replaced),
  measured in one run with the variants interleaved round by round, medians of the rounds
  and ratios to onnxruntime on one thread (target ≤ 10 ms on one core). torch needs the
  ``train`` extra; the network is rebuilt from the model card's architecture (latency does
  not depend on the weights' values).
* **The localize loop** on the simulator at 1280×720 (random views, aruco tracker, no sink):
  frames per second with the pose model, against the same session without it (camera +
  tracker only), same run.
* The model's size and its training time per epoch (from the card).

Run::

    .venv/bin/python -m bench.bench_localize [--rounds 7] [--frames 60]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from edge.cli.startup import register_config_sections
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.localization import crop_box, crop_resize, normalise, shipped_registry
from edge.localization.processor import processor_factory

MODEL = shipped_registry() / "pump-room"


def frame_1280(host: PluginHost) -> np.ndarray:
    from plugins.sim.camera import SimCamera

    cam = SimCamera(PluginContext(host=host), trajectory="random", frames=1, width=1280, height=720)
    cam.open()
    frame = cam.read()
    cam.close()
    assert frame is not None  # one random view
    return frame.image


def inference(host: PluginHost, rounds: int, per_round: int) -> dict[str, Any]:
    from plugins.onnx_pose.model import OnnxPoseModel

    img = frame_1280(host)
    cv2_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # one core: OpenCV's resize must not borrow the second
    variants = {
        f"onnxruntime {n} thread(s)": OnnxPoseModel(MODEL / "model.onnx", n) for n in (1, 2)
    }
    fns: dict[str, Callable[[], object]] = {
        k: functools.partial(m.estimate, img) for k, m in variants.items()
    }
    ort1 = variants["onnxruntime 1 thread(s)"]
    spec = ort1.contract.input
    x = normalise(crop_resize(img, spec), spec)
    fns["  of which the graph (1 thread)"] = lambda: ort1.run(x)
    fns["  of which preprocessing"] = lambda: normalise(crop_resize(img, spec), spec)
    box = crop_box(img.shape[1], img.shape[0], spec)

    def one_step() -> None:  # before: one non-integer INTER_AREA step (5x slower)
        x0, y0, w, h = box
        small = cv2.resize(img[y0 : y0 + h, x0 : x0 + w], (spec.width, spec.height),
                           interpolation=cv2.INTER_AREA)  # fmt: skip
        normalise(cv2.cvtColor(small, cv2.COLOR_BGR2RGB), spec)

    fns["  preprocessing, one INTER_AREA step"] = one_step
    try:
        import torch

        from models.nets import NetConfig, PoseRegressor

        card = json.loads((MODEL / "card.json").read_text())
        arch = {**card["architecture"], "pretrained": False}
        net = PoseRegressor(NetConfig(**arch)).eval()

        def torch_run(n: int) -> None:
            torch.set_num_threads(n)
            with torch.no_grad():
                net(torch.from_numpy(normalise(crop_resize(img, spec), spec)))

        for n in (1, 2):
            fns[f"torch {n} thread(s)"] = functools.partial(torch_run, n)
    except ImportError:
        print("torch not installed: onnxruntime only")
    for f in fns.values():  # warm up
        for _ in range(3):
            f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            t0 = time.perf_counter()
            for _ in range(per_round):
                f()
            times[k].append((time.perf_counter() - t0) / per_round * 1000.0)
    cv2.setNumThreads(cv2_threads)
    med = {k: float(np.median(v)) for k, v in times.items()}
    ref = med["onnxruntime 1 thread(s)"]
    return {k: {"median_ms": v, "ratio_to_ort_1": v / ref} for k, v in med.items()}


def loop_fps(frames: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for with_model in (False, True, False, True):
        cfg = config_mod.load(
            None,
            ["camera.sim.trajectory=random", "camera.sim.width=1280", "camera.sim.height=720"],
            **{"session.camera": "sim", "session.tracker": "aruco", "session.max_frames": frames},
        )
        host = PluginHost()
        parts = build_parts(host, cfg)
        factory = None
        if with_model:
            est = host.create("estimator", "onnx", parts.ctx, {})
            factory = processor_factory(cfg, est)
        s = Session(host, cfg, parts, processor_factory=factory).run()
        key = "camera + tracker + pose model" if with_model else "camera + tracker only"
        out.setdefault(key, []).append(s.fps)
    res = {k: float(np.median(v)) for k, v in out.items()}
    res["ratio"] = res["camera + tracker + pose model"] / res["camera + tracker only"]
    return res


def main() -> int:
    register_config_sections()  # the wings' config tables, as `watchpose` starts
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--per-round", type=int, default=20)
    p.add_argument("--frames", type=int, default=60)
    args = p.parse_args()
    host = PluginHost()
    card = json.loads((MODEL / "card.json").read_text())
    print(f"model {MODEL / 'model.onnx'}: {card['model_bytes'] / 1e6:.1f} MB, input "
          f"{card['input']['width']}×{card['input']['height']}; training "
          f"{card['training']['epoch_seconds_median']:.0f} s per epoch "
          f"({card['training']['data']['samples']} images)")  # fmt: skip
    for k, v in inference(host, args.rounds, args.per_round).items():
        print(f"  {k:24s} {v['median_ms']:7.2f} ms  ×{v['ratio_to_ort_1']:.2f}")
    fps = loop_fps(args.frames)
    for k, v in fps.items():
        print(f"  loop {k}: {v:.2f}" + ("" if k == "ratio" else " frames/s"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
