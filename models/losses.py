"""Pose losses of the PoseNet family (torch).

* :class:`PoseNetLoss` — Kendall et al. 2015: ``L = ‖x − x̂‖ + β‖q − q̂/‖q̂‖‖``, with the
  position in the labels' unit (millimetres: the paper's β = 40 000 assumes mm).
* :class:`LearnedWeightsLoss` — Kendall & Cipolla 2017 ("PoseNet+" in the paper):
  ``L = e^{−sx}·Lx + sx + e^{−sq}·Lq + sq`` with ``sx``, ``sq`` learned (init 0 and −3).

``Lx`` is the mean Euclidean position error (mm) of the batch. ``Lq`` is the mean
quaternion distance ``‖q − q̂/‖q̂‖‖`` for a quaternion head (labels on one hemisphere,
w ≥ 0, as the paper's PoseNet); for the 6-D head it is ``‖R − R̂‖_F / (2√2)``, which equals
the quaternion distance to first order (both ≈ θ/2 for a small angle θ), so β means the
same for both heads. (MapNet's relative-pose term is not implemented.)
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

LOSSES = ("posenet", "learned")


def position_term(t_pred_mm: torch.Tensor, t_true_mm: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean distance (mm)."""
    return cast("torch.Tensor", torch.linalg.vector_norm(t_pred_mm - t_true_mm, dim=1).mean())


def quaternion_term(q_pred: torch.Tensor, q_true: torch.Tensor) -> torch.Tensor:
    """Mean ``‖q − q̂/‖q̂‖‖`` (labels on the w ≥ 0 hemisphere, as in PoseNet)."""
    qn = q_pred / torch.linalg.vector_norm(q_pred, dim=1, keepdim=True).clamp(min=1e-8)
    return cast("torch.Tensor", torch.linalg.vector_norm(q_true - qn, dim=1).mean())


def matrix_term(R_pred: torch.Tensor, R_true: torch.Tensor) -> torch.Tensor:
    """Mean ``‖R − R̂‖_F / (2√2)`` (≈ θ/2 rad, like the quaternion distance)."""
    d = torch.linalg.matrix_norm(R_pred - R_true, ord="fro")
    return cast("torch.Tensor", (d / (2.0 * math.sqrt(2.0))).mean())


class PoseNetLoss(nn.Module):
    """``Lx + β·Lq`` (β in label units per quaternion-distance unit)."""

    def __init__(self, beta: float = 40000.0) -> None:
        super().__init__()
        self.beta = float(beta)

    def forward(self, lx: torch.Tensor, lq: torch.Tensor) -> torch.Tensor:
        return lx + self.beta * lq


class LearnedWeightsLoss(nn.Module):
    """``e^{−sx}·Lx + sx + e^{−sq}·Lq + sq`` with learned ``sx``, ``sq``."""

    def __init__(self, sx: float = 0.0, sq: float = -3.0) -> None:
        super().__init__()
        self.sx = nn.Parameter(torch.tensor(float(sx)))
        self.sq = nn.Parameter(torch.tensor(float(sq)))

    def forward(self, lx: torch.Tensor, lq: torch.Tensor) -> torch.Tensor:
        return torch.exp(-self.sx) * lx + self.sx + torch.exp(-self.sq) * lq + self.sq


def make_loss(kind: str, beta: float) -> nn.Module:
    if kind == "posenet":
        return PoseNetLoss(beta)
    if kind == "learned":
        return LearnedWeightsLoss()
    raise ValueError(f"loss {kind!r}; valid: {', '.join(LOSSES)}")
