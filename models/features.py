"""The frozen backbone prefix's features of every training image, computed once with
onnxruntime.

Training caches the output of the frozen early blocks (:class:`models.train.Inputs`), so
each step runs only the trainable blocks and the head. Computing that cache was the
slowest part of a short training: torch's CPU forward of blocks 0–14 of
efficientnet-lite0 took 204 s for the 3 313 images of a ``new-object`` run. The same
blocks exported to ONNX run in onnxruntime several times faster on this CPU (the ratio
is measured by ``bench/bench_features.py``), and they are the graph the device runs at
inference. The features agree with torch's to float32 rounding and are stored as float16,
as before (``tests/test_features.py``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from edge.localization import InputSpec, normalise

if TYPE_CHECKING:
    import onnxruntime

INPUT, OUTPUT = "x", "features"


def prefix_session(
    prefix: nn.Module, spec: InputSpec, threads: int
) -> onnxruntime.InferenceSession:
    """An onnxruntime session of ``prefix`` (eval mode) for inputs of ``spec``'s size, on
    ``threads`` intra-op threads; the ONNX file is temporary (the session holds the graph)."""
    import onnxruntime as ort

    from models.export import export_module

    prefix.eval()
    with tempfile.TemporaryDirectory(prefix="watchpose-prefix-") as tmp:
        path = Path(tmp) / "prefix.onnx"
        export_module(prefix, torch.zeros(2, 3, spec.height, spec.width), INPUT, OUTPUT, path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, int(threads))
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def prefix_features(
    prefix: nn.Module,
    images: np.ndarray,
    spec: InputSpec,
    threads: int,
    chunk: int = 64,
    progress: bool = False,
) -> torch.Tensor:
    """N×C×h×w float16 features of ``images`` (N×H×W×3 uint8 RGB at ``spec``'s size,
    from :func:`edge.localization.crop_resize`) through ``prefix``, by onnxruntime."""
    from tqdm import tqdm

    sess = prefix_session(prefix, spec, threads)
    out = []
    with tqdm(total=len(images), desc="features", unit="img", disable=not progress) as bar:
        for i in range(0, len(images), chunk):
            f = sess.run(None, {INPUT: normalise(images[i : i + chunk], spec)})[0]
            out.append(torch.from_numpy(f).to(torch.float16))
            bar.update(min(chunk, len(images) - i))
    return torch.cat(out)
