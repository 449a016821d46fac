"""``watchpose train``: train a pose regressor on labelled images, export it to ONNX.

The ``models`` package's command, registered like every plugin's
(``watchpose_register_commands``, entry point ``train``): the host reaches ``models/``
only through it. Needs the ``train`` extra (torch); everything else in ``watchpose`` runs
without it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from edge import ConfigError, Subcommands, check_creatable, hookimpl
from edge.files import staged_files, write_text_atomic
from edge.localization import IMAGE_KINDS, LabelledImages, open_labelled


@hookimpl
def watchpose_register_commands(subparsers: Subcommands) -> None:
    register(subparsers)


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a pose model (PoseNet family) and export it to ONNX (needs the train extra)",
        description=(
            "Train an absolute pose regressor on DATASET(s) (WatchPose datasets or "
            "`watchpose sim render` folders of one object), with the validation error per "
            "epoch, a checkpoint per epoch (OUT/checkpoint.pt; --resume continues it) and a "
            "seed; then export OUT/model.onnx with the contract in its metadata and write "
            "OUT/card.json (a registry entry) and OUT/training.json (history, data summary). "
            "Needs torch: scripts/setup.sh train."
        ),
    )
    p.add_argument("datasets", nargs="+", type=Path, metavar="DATASET")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--images",
        choices=(*IMAGE_KINDS, "both"),
        default="frames",
        help="sim renders: with the marker (frames, the default), without (clean) or both",
    )
    p.add_argument("--val", type=Path, action="append", default=[], metavar="DATASET",
                   help="validation set(s) (default: --val-share of the training data)")  # fmt: skip
    p.add_argument("--val-images", choices=IMAGE_KINDS, default="frames")
    p.add_argument("--val-share", type=float, default=0.1, help="held out when no --val")
    g = p.add_argument_group("network")
    g.add_argument("--backbone", default="efficientnet-lite0", help="efficientnet-lite0 | small")
    g.add_argument("--rotation", default="6d", help="6d (continuous) | quat (PoseNet)")
    g.add_argument("--freeze-blocks", type=int, default=11,
                   help="efficientnet-lite0 blocks kept frozen and cached (-1 = none)")  # fmt: skip
    g.add_argument("--width", type=int, default=224, help="input width (px)")
    g.add_argument("--height", type=int, default=126, help="input height (px)")
    g.add_argument("--no-pretrained", action="store_true", help="random init (no ImageNet)")
    g = p.add_argument_group("optimisation")
    g.add_argument("--loss", default="learned", help="learned (PoseNet+) | posenet (beta)")
    g.add_argument("--beta", type=float, default=40000.0, help="posenet loss weight (mm labels)")
    g.add_argument("--epochs", type=int, default=30)
    g.add_argument("--batch", type=int, default=32)
    g.add_argument("--lr", type=float, default=1e-3)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: on a shared machine 2 threads were 4× slower)")  # fmt: skip
    g.add_argument("--resume", action="store_true", help="continue OUT/checkpoint.pt")
    g.add_argument(
        "--labels",
        default="marker",
        choices=("marker", "refined"),
        help="the datasets' label set to train on (default marker; refined: after watchpose map)",
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def require_torch() -> None:
    """One line (exit 2) when the training extra is missing."""
    try:
        import torch  # noqa: F401
    except ImportError:
        raise ConfigError(
            "watchpose train needs torch, which is not installed: install the training "
            "extra (scripts/setup.sh train, or pip install -e '.[train]')"
        ) from None


def _sets(paths: list[Path], images: str, labels: str = "marker") -> list[LabelledImages]:
    kinds = IMAGE_KINDS if images == "both" else (images,)
    return [open_labelled(p, k, labels) for p in paths for k in kinds]


def check_args(args: argparse.Namespace) -> None:
    """The flags, checked before torch is imported or an image is read (one line each)."""
    if args.epochs < 1 or args.batch < 1 or not args.lr > 0:
        raise ConfigError(
            f"--epochs and --batch must be ≥ 1 and --lr > 0, got {args.epochs}, {args.batch}, "
            f"{args.lr:g}"
        )
    if args.threads < 1:
        raise ConfigError(f"--threads must be ≥ 1, got {args.threads}")
    if min(args.width, args.height) < 32:
        raise ConfigError(f"--width and --height must be ≥ 32 px, got {args.width}×{args.height}")
    if not args.val and not 0.0 <= args.val_share < 0.9:
        raise ConfigError(f"--val-share must be in [0, 0.9), got {args.val_share}")
    check_creatable(args.out, "--out", folder=True)


def run(args: argparse.Namespace) -> int:
    check_args(args)
    require_torch()
    sets = _sets(args.datasets, args.images, args.labels)
    val_sets = _sets(args.val, args.val_images, args.labels) if args.val else None
    import numpy as np

    from edge.localization import CARD_NAME
    from models.data import from_labelled
    from models.export import contract_for, export_onnx, parity, write_card
    from models.nets import NetConfig, input_spec
    from models.train import TrainConfig, fit

    net = NetConfig(
        backbone=args.backbone,
        width=args.width,
        height=args.height,
        rotation=args.rotation,
        freeze_blocks=args.freeze_blocks,
        pretrained=not args.no_pretrained,
    )
    cfg = TrainConfig(
        net=net,
        loss=args.loss,
        beta=args.beta,
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        seed=args.seed,
        threads=args.threads,
    )
    cfg.check()
    spec = input_spec(net)
    progress = not args.no_progress
    data = from_labelled(sets, spec, progress=progress)
    if val_sets is not None:
        train, val = data, from_labelled(val_sets, spec)
    else:
        order = np.random.default_rng(args.seed).permutation(len(data))
        n_val = round(args.val_share * len(data))
        train, val = data.subset(np.sort(order[n_val:])), data.subset(np.sort(order[:n_val]))
    summary = train.summary()
    print(
        f"training on {summary['samples']} images of object {train.object_id!r} "
        f"({train.frame} frame), validating on {len(val)}; data sha256 {summary['sha256'][:16]}…"
    )
    try:
        res = fit(cfg, train, val if len(val) else None, args.out, resume=args.resume,
                  progress=progress)  # fmt: skip
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    argv = getattr(args, "argv", None) or sys.argv[1:]
    command = " ".join(shlex.quote(a) for a in ["watchpose", *argv])
    contract = contract_for(res.model, train, command)
    last = res.history[-1] if res.history else {}
    info = {
        "architecture": net.to_dict(),
        "training": {
            "config": cfg.to_dict(),
            "data": summary,
            "seconds": res.seconds,
            "epoch_seconds_median": res.epoch_seconds,
            "feature_cache_seconds": res.cache_seconds,
            "final_epoch": last,
        },
    }
    # model, card and history as one unit: all three written into a stage, then moved in
    # with the card last (removed first), so a card is only ever beside its own model
    with staged_files(args.out, CARD_NAME) as stage:
        staged = export_onnx(res.model, contract, stage / "model.onnx")
        info["parity_torch_onnxruntime"] = parity(
            res.model, staged, (val if len(val) else train).images[:16]
        )
        write_card(stage, staged, contract, train, info)
        write_text_atomic(
            stage / "training.json",
            json.dumps({"history": res.history, **info}, indent=2, default=float) + "\n",
        )
    onnx_path = args.out / "model.onnx"
    if "val_mean_mm" in last:
        print(
            f"validation after {last['epoch']} epochs: mean {last['val_mean_mm']:.1f} mm, "
            f"{last['val_mean_deg']:.2f}°; median {last['val_median_mm']:.1f} mm, "
            f"{last['val_median_deg']:.2f}°"
        )
    print(f"wrote {onnx_path} ({onnx_path.stat().st_size / 1e6:.1f} MB), card.json, training.json")
    return 0
