"""Goodness-of-fit metrics of the thesis (conventions: Fit metrics), masked and batched over curves."""
from __future__ import annotations

import torch
from torch import Tensor


def _mask(data: Tensor, pred: Tensor, valid: Tensor | None) -> tuple[Tensor, Tensor]:
    data, pred = torch.broadcast_tensors(data, pred)
    valid = torch.isfinite(data) & torch.isfinite(pred) if valid is None else valid & torch.isfinite(data)
    return valid, torch.where(valid, data - pred, torch.zeros_like(data))


def delta_rms(data: Tensor, pred: Tensor, valid: Tensor | None = None) -> Tensor:
    """Δ_RMS of eq 3.16 **as printed**: 100/K · sqrt(Σ_k (L_D − L_P)²), per curve (last dim).

    Note 100/K sits outside the root; this is not 100·RMSE (see :func:`rmse`).

    Example:
        >>> float(delta_rms(torch.tensor([1.0, 0.5]), torch.tensor([0.9, 0.5])))
        5.0
    """
    valid, r = _mask(data, pred, valid)
    k = valid.sum(-1).clamp_min(1)
    return 100.0 / k * torch.sqrt((r * r).sum(-1))


def rmse(data: Tensor, pred: Tensor, valid: Tensor | None = None) -> Tensor:
    """Ordinary root-mean-square error sqrt(mean (L_D − L_P)²), per curve."""
    valid, r = _mask(data, pred, valid)
    return torch.sqrt((r * r).sum(-1) / valid.sum(-1).clamp_min(1))


def chi2_per_dof(data: Tensor, pred: Tensor, num_params: int, valid: Tensor | None = None) -> Tensor:
    """χ²/ν of eq 3.17: Σ (model − data)²/data over points with data > 0, ν = K − p.

    Example:
        >>> float(chi2_per_dof(torch.tensor([1.0, 2.0, 4.0]), torch.tensor([1.0, 1.0, 2.0]), 1))
        0.75
    """
    data, pred = torch.broadcast_tensors(data, pred)
    valid = (data > 0) if valid is None else valid & (data > 0)
    safe = torch.where(valid, data, torch.ones_like(data))
    terms = torch.where(valid, (pred - data) ** 2 / safe, torch.zeros_like(data))
    dof = (valid.sum(-1) - num_params).clamp_min(1)
    return terms.sum(-1) / dof

