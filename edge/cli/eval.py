"""``watchpose eval MODEL DATASET``: a pose model's errors the way the paper reports them."""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from edge.collection.object_calibration import ObjectCalibration
from edge.errors import ConfigError, WatchPoseError
from edge.files import write_text_atomic, writing
from edge.host.hookspecs import PluginContext, Subcommands
from edge.host.registry import PluginHost
from edge.localization.evaluation import (
    Evaluation,
    cdf_plot,
    load_predictions,
    position_errors_mm,
    rotation_errors_deg,
    save_predictions,
    summarise,
    table_rows,
)
from edge.localization.posedata import IMAGE_KINDS, open_labelled
from edge.types import CameraPose, Frame, ObjectInfo

log = logging.getLogger("watchpose.eval")

# frame indices of the evaluated views: far apart, as unrelated stills are
STILL_STRIDE = 1000


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "eval",
        help="evaluate a pose model on a labelled dataset (paper's Tables 2 and 4)",
        description=(
            "Run MODEL (an .onnx file, a model card, a registry folder or an object id of "
            "the registry) on every image of DATASET (a WatchPose dataset or a "
            "`watchpose sim render` folder) and report the median and mean position error "
            "(mm) and rotation error (degrees, 2·acos|<q1,q2>|), the share of views within "
            "10 mm/1°, 20 mm/2° and 50 mm/5°, beside the trivial baseline that always "
            "predicts the training set's mean pose. With --out: predictions.jsonl (every "
            "figure can be recomputed from it with --predictions), report.json, cdf.png."
        ),
    )
    p.add_argument("model", nargs="?", help="pose model (see above)")
    p.add_argument("dataset", nargs="?", type=Path, help="labelled images")
    p.add_argument(
        "--images",
        choices=IMAGE_KINDS,
        default="frames",
        help="a sim render's views with the marker (frames, the default) or without it (clean)",
    )
    p.add_argument(
        "--predictions", type=Path, metavar="FILE", help="recompute from saved predictions"
    )
    p.add_argument(
        "--out", type=Path, metavar="DIR", help="write predictions, report and plot here"
    )
    p.add_argument("--estimator", default="onnx", help="estimator plugin (default onnx)")
    p.add_argument("--threads", type=int, default=1, help="estimator threads (default 1)")
    p.add_argument(
        "--labels",
        default="marker",
        choices=("marker", "refined"),
        help="a dataset's label set to score against (default marker)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


@runtime_checkable
class HasRegressors(Protocol):
    """An estimator with per-object regressors (the ``onnx`` plugin): their contract's
    training mean pose is the baseline."""

    def model(self, object_id: str) -> Any: ...


def predict(args: argparse.Namespace) -> tuple[Evaluation, dict[str, Any]]:
    """Run the estimator over the dataset; returns the evaluation (of the views it gave a
    pose for) and what describes it (how many it localized, and confidently)."""
    data = open_labelled(args.dataset, args.images, getattr(args, "labels", "marker"))
    host = getattr(args, "host", None) or PluginHost()
    est = host.create(
        "estimator",
        args.estimator,
        PluginContext(host=host),
        {"model": args.model, "threads": args.threads},
    )
    objects = est.objects()
    if data.object_id not in objects:
        if len(objects) != 1:
            raise ConfigError(
                f"no model for object {data.object_id!r} of {args.dataset}; models: {objects}"
            )
        log.warning(
            "model is for object %r, the dataset is of %r: evaluating anyway",
            objects[0],
            data.object_id,
        )
    oid = data.object_id if data.object_id in objects else objects[0]
    to_mcs = _frame_map(est.object_info(oid), data.frame)
    preds, sure = [], []
    for i in range(len(data)):
        # the views are independent stills: no frame follows another (indices 1000 apart),
        # so an estimator that tracks or takes the last pose as a prior relocalizes anew
        frame = Frame(data.load(i), t_ns=i, intrinsics=data.intrinsics, source="eval",
                      index=STILL_STRIDE * i)  # fmt: skip
        e = est.estimate(frame, oid)
        sure.append(bool(e.confident))
        if e.pose is None:
            preds.append(np.full(7, np.nan))
            continue
        preds.append((to_mcs(e.pose) if to_mcs else e.pose).as_vector("mm"))
    est.close()
    pred = np.stack(preds)
    ok = np.isfinite(pred).all(axis=1)
    confident = np.asarray(sure, dtype=bool)
    if not ok.any():
        raise WatchPoseError(f"the estimator localized none of the {len(data)} views")
    model = est.model(oid) if isinstance(est, HasRegressors) else None
    contract = getattr(model, "contract", None)
    base = None if contract is None else contract.mean_pose
    if base is not None and contract is not None and contract.output.position_unit == "m":
        base = np.concatenate([base[:3] * 1000.0, base[3:]])
    if base is not None and to_mcs is not None:  # the baseline in the images' frame too
        base = to_mcs(CameraPose(position=base[:3] / 1000.0, quaternion=base[3:])).as_vector("mm")
    meta = {
        "model": str(getattr(model, "path", args.model)),
        "estimator": args.estimator,
        "object_id": data.object_id,
        "dataset": str(args.dataset),
        "images": data.kind,
        "frame": data.frame,
        "views": len(data),
        "localized": int(ok.sum()),
        "confident": int(confident.sum()),
    }
    if confident.any():  # a confident pose must be right: its errors on their own
        pe = position_errors_mm(pred[confident], data.poses_mm[confident])
        re = rotation_errors_deg(pred[confident], data.poses_mm[confident])
        meta["confident_errors"] = summarise(pe, re).to_dict()
        meta["confident_errors"]["position_mm"]["max"] = float(pe.max())
        meta["confident_errors"]["rotation_deg"]["max"] = float(re.max())
    names = [n for n, k in zip(data.names, ok) if k]
    return Evaluation(truth=data.poses_mm[ok], pred=pred[ok], baseline_pose=base,
                      names=names), meta  # fmt: skip


def _frame_map(info: ObjectInfo, data_frame: str) -> Callable[..., Any] | None:
    """None when the model predicts in the dataset's frame; for an object-frame model on
    MCS-labelled images (a simulator render) the map of its predictions to the MCS through
    the object's calibration (then the error includes the calibration's);
    :class:`ConfigError` otherwise."""
    if info.frame == data_frame:
        return None
    cal = info.object_calibration
    if info.frame == "object" and data_frame == "mcs" and cal:
        return ObjectCalibration.from_dict(cal, source=info.source).to_mcs
    raise ConfigError(
        f"the model predicts in the {info.frame!r} frame, the dataset's poses are in "
        f"{data_frame!r}"
        + (" (and its card has no object calibration)" if data_frame == "mcs" else "")
    )


def run(args: argparse.Namespace) -> int:
    if args.predictions is not None:
        ev, meta = load_predictions(args.predictions)
    else:
        if args.model is None or args.dataset is None:
            raise ConfigError("give MODEL and DATASET, or --predictions FILE")
        ev, meta = predict(args)
    report = ev.report()
    report["source"] = {k: v for k, v in meta.items() if k not in ("format", "units")}
    rows = [("model", ev.summary())]
    base = ev.baseline_summary()
    if base is not None:
        rows.append(("mean-pose baseline", base))
    if args.out is not None:
        with writing(args.out):
            args.out.mkdir(parents=True, exist_ok=True)
        if args.predictions is None:
            save_predictions(args.out / "predictions.jsonl", ev, meta)
        write_text_atomic(args.out / "report.json", json.dumps(report, indent=2) + "\n")
        curves = [("model", *ev.errors())]
        be = ev.baseline_errors()
        if be is not None:
            curves.append(("mean-pose baseline", *be))
        cdf_plot(args.out / "cdf.png", curves)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        if "views" in meta:
            print(f"{meta['estimator']}: a pose for {meta['localized']} of {meta['views']} views, "
                  f"{meta['confident']} confident (the table: every view with a pose)")  # fmt: skip
        ce = meta.get("confident_errors")
        if ce:
            print(f"  confident poses: mean {ce['position_mm']['mean']:.1f} mm "
                  f"{ce['rotation_deg']['mean']:.2f}°, median {ce['position_mm']['median']:.1f} "
                  f"mm, max {ce['position_mm']['max']:.1f} mm {ce['rotation_deg']['max']:.2f}°")  # fmt: skip
        for line in table_rows(rows):
            print(line)
        better = report.get("better_than_baseline")
        if better:
            print(
                f"better than the mean-pose baseline: {better['position_mean']:.1f}× in "
                f"position, {better['rotation_mean']:.1f}× in rotation (means)"
            )
        if args.out is not None:
            print(f"wrote {args.out}/predictions.jsonl, report.json, cdf.png")
    return 0
