"""The training's feature cache: the frozen prefix of efficientnet-lite0 through
onnxruntime (what ``models.train`` uses, :mod:`models.features`) against torch's own
forward of the same blocks (what it used before), per image.

Both on the same random 224×126 images in batches of 64, with the same thread count, the
two variants interleaved round by round; medians of the rounds and the ratio to torch in
the same run. The one-off ONNX export of the prefix is timed separately (it is paid once
per training). Prefixes: blocks 0–14 (``new-object``'s training, ``--freeze-blocks 15``),
0–13 (the shipped model before) and 0–12.

Run::

    .venv/bin/python -m bench.bench_features [--rounds 7] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import numpy as np
import torch

from bench.harness import Bench, Timing
from edge.localization import InputSpec, normalise
from models.features import INPUT, prefix_session
from models.nets import NetConfig, PoseRegressor

BATCH = 64


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", help="write the figures here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    spec = InputSpec(width=224, height=126)
    images = np.random.default_rng(0).integers(0, 256, (BATCH, 126, 224, 3), dtype=np.uint8)
    x = normalise(images, spec)
    bench = Bench(f"prefix features per image, {args.threads} thread(s), batches of {BATCH}")
    out = {}
    for freeze in (15, 14, 13):
        prefix = PoseRegressor(NetConfig(freeze_blocks=freeze)).prefix.eval()
        t0 = time.perf_counter()
        sess = prefix_session(prefix, spec, args.threads)
        export_s = time.perf_counter() - t0

        def run_torch(prefix: Any = prefix) -> None:
            with torch.no_grad():
                prefix(torch.from_numpy(x))

        def run_ort(sess: Any = sess) -> None:
            sess.run(None, {INPUT: x})

        run_torch()  # warm-up
        run_ort()
        samples: dict[str, list[float]] = {"torch": [], "onnxruntime": []}
        for _ in range(args.rounds):
            for name, fn in (("torch", run_torch), ("onnxruntime", run_ort)):
                t = time.perf_counter()
                fn()
                samples[name].append(time.perf_counter() - t)
        label = f"blocks 0–{freeze - 1}"
        base = Timing(f"{label}: torch", samples["torch"], per=BATCH)
        ort = Timing(f"{label}: onnxruntime", samples["onnxruntime"], base, per=BATCH)
        bench.results += [base, ort]
        out[label] = {
            "torch_ms_per_image": base.median_ms,
            "onnxruntime_ms_per_image": ort.median_ms,
            "ratio": ort.ratio,
            "export_and_session_s": export_s,
            "rounds": args.rounds,
        }
        print(f"{label}: export + session {export_s:.1f} s; torch rounds "
              f"{statistics.median(samples['torch']):.2f} s")  # fmt: skip
    bench.report()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
