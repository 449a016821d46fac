"""Per-sample cost of the dataset sink at 1280×720: image encoding vs the whole write.

The image is a real camera frame (``shared/data/real-markers/pupil_apriltags/
test_image.png``, 640×480, upscaled to 1280×720 with mild Gaussian sensor noise σ = 2 grey
levels, since noise is what makes PNG big and slow); without the shared data a textured
synthetic frame is used and the table says so. Cases: encoding alone (PNG fast = Sub
filter + Huffman-only, PNG zlib level 1 and 3, JPEG quality 95) and
``DatasetSink.on_sample`` end to end (encode + temp file + fsync + rename + folder fsync +
journal line + fsync), with and without fsync. The baseline is the default (PNG fast,
fsync on) measured in the same run.

    .venv/bin/python -m bench.bench_dataset_write [--repeat 30] [--out DIR]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.harness import Bench, imread
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.rig import nestmarker
from edge.types import CameraPose, Frame, Intrinsics, Sample

W, H = 1280, 720
PHOTO = (
    Path(__file__).resolve().parents[1].parent
    / "shared/data/real-markers/pupil_apriltags/test_image.png"
)


def test_frame() -> tuple[np.ndarray, str]:
    rng = np.random.default_rng(0)
    if PHOTO.is_file():
        grey = imread(str(PHOTO), cv2.IMREAD_GRAYSCALE)
        img = cv2.cvtColor(
            cv2.resize(grey, (W, H), interpolation=cv2.INTER_LINEAR), cv2.COLOR_GRAY2BGR
        )
        what = f"real photo {PHOTO.name} upscaled"
    else:
        yy, xx = np.mgrid[0:H, 0:W]
        base = 128 + 60 * np.sin(xx / 17.0) * np.cos(yy / 23.0)
        img = np.dstack([base, np.roll(base, 40, 1), np.roll(base, 80, 0)])
        what = "synthetic texture (shared photo not found)"
    noisy = np.clip(img.astype(np.float32) + rng.normal(0, 2.0, img.shape), 0, 255)
    return noisy.astype(np.uint8), what


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--out", type=Path, default=None, help="folder on the disk to measure")
    args = ap.parse_args()
    image, what = test_frame()
    host = PluginHost(load=["dataset"])
    base_dir = Path(tempfile.mkdtemp(prefix="bench-dataset-", dir=args.out))
    intr = Intrinsics.from_fov(W, H, 65.0)
    rig = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7)
    frame = Frame(image, 0, intr, "bench", 0)
    pose = CameraPose(np.array([0.1, 0.2, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    b = Bench(f"dataset sink per sample, 1280x720 BGR ({what})")
    sizes = {}

    def encode(ext: str, params: list[int]) -> Callable[[], object]:
        def fn() -> None:
            _ok, buf = cv2.imencode(ext, image, params)
            sizes[(ext, tuple(params))] = buf.size

        return fn

    sinks = []

    def sink_case(name: str, **opts: Any) -> Callable[[], object]:
        out = base_dir / name
        sink = host.create(
            "sink", "dataset", PluginContext(host=host, out_dir=out), {"min_free_mb": 0.0, **opts}
        )
        sink.open(SessionInfo(name, time.time(), "bench", "none", ["dataset"], intr, rig, out, {}))
        sinks.append(sink)
        return lambda: sink.on_sample(Sample(frame_index=0, t_ns=0, pose=pose), frame)

    cases: list[tuple[str, str, dict[str, Any]]] = [
        ("on_sample PNG fast (default), fsync", "png", {}),
        ("on_sample PNG fast, no fsync", "png_n", {"fsync": False}),
        ("on_sample PNG zlib level 1, fsync", "png_z", {"png_fast": False}),
        ("on_sample JPEG q95, fsync", "jpg", {"image_format": "jpeg"}),
        ("on_sample JPEG q95, no fsync", "jpg_n", {"image_format": "jpeg", "fsync": False}),
    ]
    encodes = [
        ("encode only PNG fast (Sub + Huffman-only)", ".png", [
            cv2.IMWRITE_PNG_COMPRESSION, 1,
            cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
            cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB,
        ]),
        ("encode only PNG zlib level 1", ".png", [cv2.IMWRITE_PNG_COMPRESSION, 1]),
        ("encode only PNG zlib level 3", ".png", [cv2.IMWRITE_PNG_COMPRESSION, 3]),
        ("encode only JPEG q95", ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]),
    ]  # fmt: skip
    try:
        base = None
        for label, name, opts in cases:
            t = b.time(label, sink_case(name, **opts), args.repeat, baseline=base)
            base = base or t
        for label, ext, params in encodes:
            b.time(label, encode(ext, params), args.repeat, baseline=base)
        b.report()
        for label, ext, params in encodes:
            print(f"  file size, {label[12:]}: {sizes[(ext, tuple(params))] / 1024:.0f} KiB")
    finally:
        for sink in sinks:
            sink.close(SessionSummary("bench"))
        shutil.rmtree(base_dir, ignore_errors=True)


if __name__ == "__main__":
    main()
