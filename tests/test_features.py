"""The frozen prefix's feature cache (``models.features``): onnxruntime's features equal
torch's forward of the same blocks, and training on them runs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edge.localization import InputSpec, normalise  # noqa: E402
from models.features import prefix_features  # noqa: E402
from models.nets import NetConfig, PoseRegressor  # noqa: E402


def _images(n: int, spec: InputSpec, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, spec.height, spec.width, 3), dtype=np.uint8)


def test_onnxruntime_features_equal_torch_s_prefix() -> None:
    cfg = NetConfig(width=96, height=54, freeze_blocks=5)  # ImageNet weights, blocks 0–4
    model = PoseRegressor(cfg).eval()
    spec = InputSpec(width=96, height=54)
    images = _images(70, spec)  # more than one chunk of 64
    got = prefix_features(model.prefix, images, spec, threads=2)
    with torch.no_grad():
        want = model.prefix(torch.from_numpy(normalise(images, spec)))
    assert got.dtype == torch.float16 and got.shape == want.shape == (70, 40, 7, 12)
    scale = float(want.abs().max())
    assert scale > 0.1  # the features are not all zero
    # float16 storage: within its rounding of the largest value (2^-11 relative)
    assert float((got.float() - want).abs().max()) <= scale * 2.0**-10


def test_training_on_the_cached_features_predicts_like_the_whole_network() -> None:
    """A training with a frozen prefix (blocks 0–13 cached) runs, and its validation —
    through the cached float16 features — predicts what the whole network predicts from
    the images (what is exported and run on the device)."""
    from models.data import TrainData
    from models.train import Inputs, TrainConfig, fit, predict

    spec = InputSpec(width=64, height=36)
    rng = np.random.default_rng(1)
    n = 24
    t = rng.normal(0, 200, (n, 3)) + [0, 0, 1000]
    q = rng.normal(0, 1, (n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    data = TrainData(images=_images(n, spec, 2), poses=np.concatenate([t, q], 1),
                     object_id="x", frame="mcs", intrinsics=None)  # fmt: skip
    cfg = TrainConfig(
        net=NetConfig(width=64, height=36, freeze_blocks=14), epochs=2, batch=8, threads=1
    )
    res = fit(cfg, data, data, progress=False)
    assert res.model.has_prefix and [h["epoch"] for h in res.history] == [1, 2]
    cached = predict(res.model, Inputs(res.model, data.images, spec), n)
    with torch.no_grad():
        whole = res.model(torch.from_numpy(normalise(data.images, spec))).double().numpy()
    assert np.abs(cached[:, :3] - whole[:, :3]).max() < 1.0  # mm
    assert np.abs(cached[:, 3:] - whole[:, 3:]).max() < 1e-3
