"""Build the shipped model: ``models/registry/pump-room/`` (model.onnx, map/, card.json).

Renders the built-in ``pump-room`` scene with the simulator (random static views
0.5–2 m from the object, 640×360 like a 1280×720 frame area-resized; each view once, the
marker shown on a random half, or with ``--marker both`` each view with and without it),
trains a regressor, exports it with the contract (the command below
and the training data's hash in its metadata), and evaluates it on 200 random views never
used in training (another seed), rendered without the marker and with it; then builds
the entry's feature map from a marker-labelled collection (:mod:`models.shipped_map`)::

    .venv/bin/python -m models.build_shipped            # the shipped settings (~68 min, 2 cores)
    .venv/bin/python -m models.build_shipped --views 300 --epochs 3 --out /tmp/reg   # quick

The evaluation is written into the card (``evaluation``); ``tests/test_shipped_model.py``
re-renders the same test views and checks the card's figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import pickle
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from edge.host.registry import PluginHost
from edge.localization import Evaluation, InputSpec
from models import simdata
from models.data import TrainData, concat
from models.export import contract_for, export_onnx, parity, write_card
from models.nets import NetConfig, input_spec
from models.shipped_map import COLLECT_FRAMES, attach_map
from models.train import TrainConfig, fit

REGISTRY = Path(__file__).resolve().parent / "registry"
SCENE = "pump-room"
TEST_SEED = 7  # the test views; training seeds start at TRAIN_SEED
TRAIN_SEED = 1001
TEST_VIEWS = 200


MARKER_CHOICES = ("both", "either")


def training_images(views: simdata.RenderedViews, marker: str) -> TrainData:
    """The training images of ``views``: ``both`` twins of every view (with and without
    the marker), or ``either`` one per view, with the marker on a random half (seeded), so
    the same number of images spans twice the viewpoints."""
    assert views.clean is not None
    if marker == "both":
        return concat([views.marker, views.clean])
    shown = np.random.default_rng(TRAIN_SEED).random(len(views.marker)) < 0.5
    out = views.marker.subset(np.arange(len(views.marker)))
    out.images[~shown] = views.clean.images[~shown]
    out.sources = [{**views.marker.sources[0], "images": "marker on a random half"}]
    return out


def test_views(host: PluginHost, spec: InputSpec, n: int = TEST_VIEWS) -> simdata.RenderedViews:
    """The shipped model's test set: ``n`` random views 0.5–2 m of the scene, seed
    :data:`TEST_SEED` (never used in training), with and without the marker."""
    return simdata.render(host, spec, scene=SCENE, trajectory="random", n=n, seed=TEST_SEED)


def evaluate(
    onnx_path: Path, views: simdata.RenderedViews, mean_pose: np.ndarray | None
) -> dict[str, Any]:
    """Errors of the exported model (onnxruntime, the run-time path) on ``views``."""
    from plugins.onnx_pose.model import OnnxPoseModel

    model = OnnxPoseModel(onnx_path, threads=2)
    spec = model.contract.input
    out = {}
    for name, data in (("without_marker", views.without_marker()), ("with_marker", views.marker)):
        # the images are already cropped and resized: run the graph on them directly
        from edge.localization import normalise

        raw = np.concatenate(
            [model.run(normalise(data.images[i : i + 32], spec)) for i in range(0, len(data), 32)]
        )
        q = raw[:, 3:] / np.linalg.norm(raw[:, 3:], axis=1, keepdims=True)
        pred = np.concatenate([raw[:, :3], q], axis=1)
        out[name] = Evaluation(truth=data.poses, pred=pred, baseline_pose=mean_pose).report()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--views", type=int, default=18000, help="training views")
    p.add_argument("--marker", choices=MARKER_CHOICES, default="either",
                   help="both: each view with and without the marker (two images); either: one "
                   "image per view, the marker on a seeded random half")  # fmt: skip
    p.add_argument("--backbone", default="efficientnet-lite0")
    p.add_argument("--width", type=int, default=192, help="network input width (px)")
    p.add_argument("--height", type=int, default=108, help="network input height (px)")
    p.add_argument("--freeze-blocks", type=int, default=13)
    p.add_argument("--rotation", default="6d")
    p.add_argument("--loss", default="learned")
    p.add_argument("--epochs", type=int, default=24)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=REGISTRY / SCENE)
    p.add_argument("--work", type=Path, default=Path("runs/build_shipped"), help="checkpoints")
    p.add_argument("--map-only", action="store_true",
                   help="keep the entry's regressor; (re)build and attach its feature map only")  # fmt: skip
    p.add_argument("--map-frames", type=int, default=COLLECT_FRAMES,
                   help="frames of the marker-labelled collection the map is built from")  # fmt: skip
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.map_only:
        built = attach_map(args.out, args.work / "map", SCENE, args.map_frames)
        print(f"map attached to {args.out}: {json.dumps(built['report'])[:400]}")
        return 0
    command = " ".join(
        shlex.quote(a) for a in ["python", "-m", "models.build_shipped", *sys.argv[1:]]
    )
    host = PluginHost()
    net = NetConfig(backbone=args.backbone, width=args.width, height=args.height,
                    freeze_blocks=args.freeze_blocks, rotation=args.rotation)  # fmt: skip
    spec = input_spec(net)
    t0 = time.monotonic()
    cached = args.work / f"views-{args.views}-{args.marker}-{spec.width}x{spec.height}.pkl"
    if cached.exists():  # a rerun with other training settings reuses the renders
        train, test = pickle.loads(cached.read_bytes())
    else:
        train_views = simdata.render(host, spec, scene=SCENE, trajectory="random", n=args.views,
                                     seed=TRAIN_SEED, progress=True)  # fmt: skip
        train = training_images(train_views, args.marker)
        test = test_views(host, spec)
        args.work.mkdir(parents=True, exist_ok=True)
        cached.write_bytes(pickle.dumps((train, test)))
    render_s = time.monotonic() - t0
    cfg = TrainConfig(net=net, loss=args.loss, epochs=args.epochs, batch=args.batch, lr=args.lr,
                      threads=args.threads)  # fmt: skip
    res = fit(cfg, train, test.without_marker(), out_dir=args.work, progress=True)
    contract = contract_for(res.model, train, command)
    onnx_path = export_onnx(res.model, contract, args.out / "model.onnx")
    check = parity(res.model, onnx_path, test.without_marker().images[:32])
    evaluation = evaluate(onnx_path, test, contract.mean_pose)
    info = {
        "summary": "PoseNet-family regressor for the simulator's pump-room scene "
        f"({args.backbone}, {args.rotation} rotation head, {args.loss} loss)",
        "rig": None,
        "architecture": net.to_dict(),
        "training": {
            "config": cfg.to_dict(),
            "data": train.summary(),
            "render_seconds": render_s,
            "seconds": res.seconds,
            "epoch_seconds_median": res.epoch_seconds,
            "feature_cache_seconds": res.cache_seconds,
            "history": res.history,
        },
        "evaluation": {
            "test_set": {
                "scene": SCENE,
                "trajectory": "random",
                "views": TEST_VIEWS,
                "seed": TEST_SEED,
                "size": list(simdata.DEFAULT_SIZE),
                "distance_m": [0.5, 2.0],
            },
            **evaluation,
        },
        "parity_torch_onnxruntime": check,
    }
    from plugins.sim.scene import Scene

    info["rig"] = Scene.load(SCENE).primary.rig.to_dict()
    card = write_card(args.out, onnx_path, contract, train, info)
    for name, rep in evaluation.items():
        m = rep["model"]
        print(
            f"{name}: mean {m['position_mm']['mean']:.1f} mm {m['rotation_deg']['mean']:.2f}°, "
            f"median {m['position_mm']['median']:.1f} mm {m['rotation_deg']['median']:.2f}°; "
            f"baseline ×{rep['better_than_baseline']['position_mean']:.1f} / "
            f"×{rep['better_than_baseline']['rotation_mean']:.1f}"
        )
    print(f"wrote {onnx_path} ({onnx_path.stat().st_size / 1e6:.1f} MB) and {card}")
    print(json.dumps(check))
    attach_map(args.out, args.work / "map", SCENE, args.map_frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
