"""Training a pose regressor: seeded, with validation error per epoch, checkpoints and
resume (torch; never imported at run time).

:func:`fit` trains a :class:`models.nets.PoseRegressor` on :class:`models.data.TrainData`:

* translation normalised by the training set's mean and standard deviation per axis
  (stored in the network, so its output is in millimetres again), quaternion labels on
  one hemisphere (w ≥ 0, the dataset's convention);
* where the backbone has a frozen prefix, its features are computed once for every image
  (by onnxruntime, about 10× faster than torch here: :mod:`models.features`) and
  cached (float16); each step then runs only the trainable blocks and the head;
* Adam with a cosine learning-rate decay; after every epoch the validation errors
  (median/mean mm and degrees, :mod:`edge.localization.evaluation`) and a checkpoint
  (``OUT/checkpoint.pt``: model, optimiser, loss weights, epoch, history, RNG states);
  ``resume=True`` continues from it (same data and settings; ``epochs`` may grow).
"""

from __future__ import annotations

import io
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from edge.errors import ConfigError
from edge.files import write_bytes_atomic, writing
from edge.localization import InputSpec, normalise, position_errors_mm, rotation_errors_deg
from models.data import TrainData
from models.losses import LOSSES, make_loss, matrix_term, position_term, quaternion_term
from models.nets import NetConfig, PoseRegressor, input_spec

log = logging.getLogger("watchpose.train")
CHECKPOINT = "checkpoint.pt"


@dataclass
class TrainConfig:
    """Optimisation settings. ``beta`` weighs the rotation term of the ``posenet`` loss
    (labels in mm: the paper's 40 000); ``learned`` learns the weights instead."""

    net: NetConfig = field(default_factory=NetConfig)
    loss: str = "learned"
    beta: float = 40000.0
    epochs: int = 30
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    seed: int = 0
    threads: int = 1

    def check(self) -> None:
        if self.loss not in LOSSES:
            raise ConfigError(f"loss {self.loss!r}; valid: {', '.join(LOSSES)}")
        if self.epochs < 1 or self.batch < 1 or self.lr <= 0:
            raise ConfigError("epochs and batch must be ≥ 1 and lr > 0")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net"] = self.net.to_dict()
        return d


@dataclass
class TrainResult:
    model: PoseRegressor
    history: list[dict[str, Any]]
    seconds: float
    cache_seconds: float
    epoch_seconds: float  # median


def _labels(poses: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Positions (mm), quaternions (w ≥ 0) and rotation matrices as float32 tensors."""
    p = np.asarray(poses, dtype=np.float64)
    q = p[:, 3:] / np.linalg.norm(p[:, 3:], axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )
    f = torch.float32
    return (
        torch.as_tensor(p[:, :3], dtype=f),
        torch.as_tensor(q, dtype=f),
        torch.as_tensor(R, dtype=f),
    )


class Inputs:
    """Network inputs by index: cached prefix features (computed once, by onnxruntime:
    :mod:`models.features`), or images normalised per batch."""

    def __init__(
        self, model: PoseRegressor, images: np.ndarray, spec: InputSpec, progress: bool = False
    ):
        self.images = images
        self.spec = spec
        self.feats: torch.Tensor | None = None
        if model.has_prefix:
            from models.features import prefix_features

            self.feats = prefix_features(
                model.prefix, images, spec, torch.get_num_threads(), progress=progress
            )

    def __call__(self, idx: np.ndarray) -> torch.Tensor:
        if self.feats is not None:
            return self.feats[torch.as_tensor(idx)].float()
        return torch.from_numpy(normalise(self.images[idx], self.spec))


def predict(model: PoseRegressor, inputs: Inputs, n: int, batch: int = 64) -> np.ndarray:
    """N×7 poses (mm, unit quaternion) for the first ``n`` inputs, eval mode."""
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, n, batch):
            idx = np.arange(i, min(n, i + batch))
            out.append(model.to_pose(*model.forward_raw(inputs(idx))).double().numpy())
    return np.concatenate(out) if out else np.zeros((0, 7))


def _save_atomic(obj: Any, path: Path) -> None:
    """``torch.save`` through :func:`edge.files.write_bytes_atomic`: a kill leaves the
    old checkpoint, a full disk is one :class:`edge.files.WriteError` (no temp file
    left, never torch's ``RuntimeError``)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())


def fit(
    cfg: TrainConfig,
    train: TrainData,
    val: TrainData | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> TrainResult:
    """Train (or, with ``resume``, continue training) and return the model in eval mode."""
    from tqdm import tqdm

    cfg.check()
    torch.set_num_threads(max(1, cfg.threads))
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        with writing(out):
            out.mkdir(parents=True, exist_ok=True)
    spec = input_spec(cfg.net)
    t_true, q_true, R_true = _labels(train.poses)
    t_mean = t_true.mean(dim=0)
    t_std = t_true.std(dim=0).clamp(min=1.0)
    model = PoseRegressor(cfg.net, t_mean, t_std)
    loss_fn = make_loss(cfg.loss, cfg.beta)
    params = [p for p in model.parameters() if p.requires_grad] + list(loss_fn.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(1, math.ceil(len(train) / cfg.batch))
    total = steps_per_epoch * cfg.epochs
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(s, total) / total))
    )
    history: list[dict[str, Any]] = []
    start_epoch = 0
    sha = train.sha256
    ckpt_path = out / CHECKPOINT if out is not None else None
    if resume:
        if ckpt_path is None or not ckpt_path.is_file():
            raise ConfigError(f"--resume: no {CHECKPOINT} in {out}")
        ck = torch.load(ckpt_path, weights_only=False)
        same = {k: v for k, v in cfg.to_dict().items() if k != "epochs"}
        if (
            ck["data_sha256"] != sha
            or {k: v for k, v in ck["config"].items() if k != "epochs"} != same
        ):
            raise ConfigError(
                f"--resume: {ckpt_path} was trained on other data or settings "
                "(the data hash or the training config differs; only --epochs may change)"
            )
        model.load_state_dict(ck["model"])
        loss_fn.load_state_dict(ck["loss"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        history = ck["history"]
        start_epoch = ck["epoch"] + 1
        torch.set_rng_state(ck["torch_rng"])
        rng.bit_generator.state = ck["numpy_rng"]
        log.info("resumed from %s after epoch %d", ckpt_path, ck["epoch"] + 1)
    t0 = time.monotonic()
    inputs = Inputs(model, train.images, spec, progress)
    val_inputs = Inputs(model, val.images, spec) if val is not None and len(val) else None
    cache_s = time.monotonic() - t0
    epoch_times = []
    bar = tqdm(range(start_epoch, cfg.epochs), desc="train", unit="epoch", disable=not progress)
    for epoch in bar:
        te = time.monotonic()
        model.train()
        order = rng.permutation(len(train))
        sums = np.zeros(3)
        for s in range(steps_per_epoch):
            idx = order[s * cfg.batch : (s + 1) * cfg.batch]
            if len(idx) == 0:
                continue
            t_norm, r = model.forward_raw(inputs(idx))
            t_mm = model.t_mean + model.t_std * t_norm
            lx = position_term(t_mm, t_true[idx])
            R = model.rotation_matrix(r)
            lq = quaternion_term(r, q_true[idx]) if R is None else matrix_term(R, R_true[idx])
            loss = loss_fn(lx, lq)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            sums += (loss.detach().item(), lx.detach().item(), lq.detach().item())
        rec: dict[str, Any] = {
            "epoch": epoch + 1,
            "loss": float(sums[0] / steps_per_epoch),
            "train_position_mm": float(sums[1] / steps_per_epoch),
            "train_rotation_qdist": float(sums[2] / steps_per_epoch),
            "lr": float(sched.get_last_lr()[0]),
        }
        if val_inputs is not None and val is not None:
            pred = predict(model, val_inputs, len(val))
            pe, re = position_errors_mm(pred, val.poses), rotation_errors_deg(pred, val.poses)
            rec.update(
                val_median_mm=float(np.median(pe)),
                val_mean_mm=float(np.mean(pe)),
                val_median_deg=float(np.median(re)),
                val_mean_deg=float(np.mean(re)),
            )
            bar.set_postfix(mm=f"{rec['val_mean_mm']:.1f}", deg=f"{rec['val_mean_deg']:.2f}")
        else:
            bar.set_postfix(loss=f"{rec['loss']:.3g}")
        epoch_times.append(time.monotonic() - te)
        rec["seconds"] = epoch_times[-1]
        history.append(rec)
        log.info(
            "epoch %d: %s",
            rec["epoch"],
            ", ".join(f"{k} {v:.4g}" for k, v in rec.items() if k != "epoch"),
        )
        if ckpt_path is not None:
            _save_atomic(
                {
                    "model": model.state_dict(),
                    "loss": loss_fn.state_dict(),
                    "optimizer": opt.state_dict(),
                    "scheduler": sched.state_dict(),
                    "epoch": epoch,
                    "history": history,
                    "config": cfg.to_dict(),
                    "data_sha256": sha,
                    "torch_rng": torch.get_rng_state(),
                    "numpy_rng": rng.bit_generator.state,
                },
                ckpt_path,
            )
    model.eval()
    return TrainResult(
        model=model,
        history=history,
        seconds=time.monotonic() - t0,
        cache_seconds=cache_s,
        epoch_seconds=float(np.median(epoch_times)) if epoch_times else 0.0,
    )
