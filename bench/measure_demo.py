"""Measure a finished ``scripts/demo.sh`` output folder (issue 10): do the kept images show
the object? Run from the repository root::

    .venv/bin/python -m bench.measure_demo runs/demo-DATE
    .venv/bin/python -m bench.measure_demo runs/demo-DATE --json figures.json \
        --contact-sheet docs/img/collection-kept-per-shell.jpg

It reads ``OUT/dataset`` (the kept samples, their poses in the object frame, the
intrinsics and the object calibration from the manifest) and ``OUT/summary.json`` (the
session's counts), and prints per shell:

* **kept** — the number of kept samples;
* **object centre in the central 60 % box** — the share of kept samples whose object centre
  (the calibrated ball centre, projected with the sample's own pose, K and distortion)
  lies in the central 60 % of the image's width and height (``--box`` changes the share);
  and the share whose centre lies outside the image or behind the camera;
* **coverage** — of the shell's reachable region (the session's figure in
  ``summary.json``);

and the share of frames each gate rejected (the session's counts over the frames
processed). Nothing is recomputed from images except the contact sheet, so the figures
can be checked against any other tool that reads the dataset.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.collection.gates import in_central_box
from edge.collection.object_calibration import ObjectCalibration
from edge.dataset.format import Dataset
from edge.errors import InputError
from edge.types import Intrinsics, Sample


def object_centre_px(
    sample: Sample, centre: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, float]:
    """Pixel position of ``centre`` (the ball centre, in the sample's pose frame, metres)
    seen with the sample's pose, and its depth (m) in the camera frame (≤ 0: behind)."""
    R_wc = sample.pose.rotation_world_cam()
    x_cam = R_wc.T @ (np.asarray(centre, np.float64) - sample.pose.position)
    if x_cam[2] <= 1e-6:
        return np.array([math.nan, math.nan]), float(x_cam[2])
    px, _ = cv2.projectPoints(
        x_cam.reshape(1, 1, 3), np.zeros(3), np.zeros(3), intrinsics.K, intrinsics.dist
    )
    return px.reshape(2), float(x_cam[2])


def ball_centre(dataset: Dataset) -> np.ndarray:
    """The ball centre in the samples' pose frame (object frame once calibrated, else the
    MCS ``ball_centre_m``), metres."""
    cal = dataset.object_calibration
    if cal is not None:
        return ObjectCalibration.from_dict(
            cal, source=f"{dataset.root} manifest"
        ).ball_centre_object
    return np.asarray(dataset.gates.get("ball_centre_m", [0.0, 0.0, 0.0]), np.float64)


def measure(out_dir: str | Path, box: float = 0.6) -> dict[str, Any]:
    """The figures of a demo output folder (see the module docstring) as a dict."""
    out = Path(out_dir)
    ds = Dataset.open(out / "dataset", check_images=False)
    intr = ds.intrinsics
    if intr is None:
        raise InputError(f"{out}/dataset: the manifest has no intrinsics")
    centre = ball_centre(ds)
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    per_shell: dict[str, dict[str, Any]] = {}
    rows = []
    for rec in ds:
        s = rec.sample
        px, _ = object_centre_px(s, centre, intr)
        w, h = intr.size
        inside = (
            bool(np.all(np.isfinite(px))) and -0.5 <= px[0] <= w - 0.5 and -0.5 <= px[1] <= h - 0.5
        )
        central = in_central_box(px if np.all(np.isfinite(px)) else None, intr.size, box)
        key = f"{s.shell_m:.1f}m"
        d = per_shell.setdefault(key, {"kept": 0, "central": 0, "outside": 0, "blur": []})
        d["kept"] += 1
        d["central"] += int(central)
        d["outside"] += int(not inside)
        if s.blur is not None:
            d["blur"].append(float(s.blur))
        rows.append({
            "index": s.index, "shell": key, "central": bool(central),
            "px": [float(v) if np.isfinite(v) else None for v in px],
        })  # fmt: skip
    coverage = summary.get("coverage", {})
    shells = {}
    for key in sorted(per_shell, key=lambda k: float(k[:-1])):
        d = per_shell[key]
        blur = d["blur"]
        shells[key] = {
            "kept": d["kept"],
            "object_centre_central_share": round(d["central"] / d["kept"], 4),
            "object_centre_outside_image_share": round(d["outside"] / d["kept"], 4),
            "coverage": coverage.get(key),
            "blur_min_median_max": (
                [round(min(blur), 3), round(float(np.median(blur)), 3), round(max(blur), 3)]
                if blur
                else None
            ),
        }
    frames = int(summary.get("processed", 0)) or None
    rejected = summary.get("rejected", {})
    shares = {k: round(v / frames, 4) for k, v in sorted(rejected.items(), key=lambda kv: -kv[1])}
    return {
        "folder": str(out),
        "central_box_share": box,
        "frames": frames,
        "kept": len(ds),
        "tracked": summary.get("tracked"),
        "shells": shells,
        "rejected": rejected,
        "rejection_shares": shares if frames else {},
        "samples": rows,
    }


def contact_sheet(
    out_dir: str | Path,
    figures: dict[str, Any],
    path: str | Path,
    per_shell: int = 8,
    thumb_w: int = 192,
    quality: int = 80,
) -> Path:
    """A JPEG with one row per shell of ``per_shell`` kept images spread evenly over the
    session, each with the central box (grey) and the projected object centre (green
    cross, red when outside the box)."""
    ds = Dataset.open(Path(out_dir) / "dataset", check_images=False)
    intr = ds.intrinsics
    assert intr is not None
    w, h = intr.size
    thumb_h = round(thumb_w * h / w)
    box = figures["central_box_share"]
    by_shell: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for i, row in enumerate(figures["samples"]):
        by_shell.setdefault(row["shell"], []).append((i, row))
    label_w = 70
    keys = sorted(by_shell, key=lambda k: float(k[:-1]))
    sheet = np.full((len(keys) * (thumb_h + 4) + 4, label_w + per_shell * (thumb_w + 4), 3), 30,
                    np.uint8)  # fmt: skip
    s = thumb_w / w
    for r, key in enumerate(keys):
        items = by_shell[key]
        pick = np.unique(np.linspace(0, len(items) - 1, min(per_shell, len(items))).round())
        y0 = 4 + r * (thumb_h + 4)
        cv2.putText(sheet, key, (6, y0 + thumb_h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
        for c, j in enumerate(pick.astype(int)):
            i, row = items[j]
            img = ds.load_image(i, verify=False)
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img
            t = cv2.resize(img, (thumb_w, thumb_h), interpolation=cv2.INTER_AREA)
            bx0, by0 = round((0.5 - box / 2) * thumb_w), round((0.5 - box / 2) * thumb_h)
            bx1, by1 = round((0.5 + box / 2) * thumb_w), round((0.5 + box / 2) * thumb_h)
            cv2.rectangle(t, (bx0, by0), (bx1, by1), (170, 170, 170), 1)
            px = np.array([np.nan if v is None else v for v in row["px"]], float)
            if np.all(np.isfinite(px)):
                colour = (0, 220, 0) if row["central"] else (0, 0, 255)
                cv2.drawMarker(t, (round(px[0] * s), round(px[1] * s)), colour,
                               cv2.MARKER_CROSS, 14, 2)  # fmt: skip
            x0 = label_w + c * (thumb_w + 4)
            sheet[y0 : y0 + thumb_h, x0 : x0 + thumb_w] = t
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), sheet, [cv2.IMWRITE_JPEG_QUALITY, quality]):
        raise InputError(f"could not write {path}")
    return path


def print_figures(fig: dict[str, Any]) -> None:
    box = round(100 * fig["central_box_share"])
    print(f"{fig['folder']}: {fig['frames']} frames, tracked {fig['tracked']}, kept {fig['kept']}")
    print(f"| shell | kept | object centre in central {box} % box | outside the image | "
          "coverage | blur min / median / max |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- |")
    for key, d in fig["shells"].items():
        cov = "-" if d["coverage"] is None else f"{100 * d['coverage']:.1f} %"
        blur = d["blur_min_median_max"]
        btxt = "-" if blur is None else " / ".join(f"{b:.3f}" for b in blur)
        print(f"| {key} | {d['kept']} | {100 * d['object_centre_central_share']:.1f} % | "
              f"{100 * d['object_centre_outside_image_share']:.1f} % | {cov} | {btxt} |")  # fmt: skip
    if fig["rejection_shares"]:
        print("rejected (share of frames): " + ", ".join(
            f"{k} {100 * v:.1f} % ({fig['rejected'][k]})" for k, v in fig["rejection_shares"].items()
        ))  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="a finished scripts/demo.sh output folder")
    ap.add_argument("--box", type=float, default=0.6, help="central box share (0-1)")
    ap.add_argument("--json", help="write the figures (with per-sample rows) to this file")
    ap.add_argument("--contact-sheet", help="write a JPEG contact sheet of kept samples")
    ap.add_argument("--per-shell", type=int, default=8, help="thumbnails per shell")
    args = ap.parse_args(argv)
    if not 0 < args.box <= 1:
        print(f"--box must be in (0, 1], got {args.box}", file=sys.stderr)
        return 2
    try:
        fig = measure(args.out, args.box)
        print_figures(fig)
        if args.json:
            Path(args.json).write_text(json.dumps(fig, indent=1) + "\n")
        if args.contact_sheet:
            p = contact_sheet(args.out, fig, args.contact_sheet, per_shell=args.per_shell)
            print(f"contact sheet: {p} ({p.stat().st_size // 1024} KB)")
    except InputError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
