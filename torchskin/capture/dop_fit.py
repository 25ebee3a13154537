"""Fitting the mixed DOP model (thesis eq 4.5, conventions: Polarization) to measured DOP curves, all curves at once."""
from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from .._checks import as_tensor, check_angles, check_finite
from ..fitting.metrics import delta_rms
from ..optics.dop import mixed_dop_from_angle


class DopFit(NamedTuple):
    """Per curve: the diffuse fraction L_d, the index n and Δ_RMSρ (eq 4.6, the 100/K form of eq 3.16)."""

    diffuse_fraction: Tensor
    n: Tensor
    delta_rms: Tensor


def _check_bounds(bounds, name: str, lo: float, hi: float) -> tuple[float, float]:
    a, b = (float(v) for v in bounds)
    if not lo <= a < b <= hi:
        raise ValueError(f"{name}: expected lo < hi within [{lo}, {hi}], got ({a}, {b})")
    return a, b


def fit_dop(theta, rho, ld_bounds=(0.0, 1.0), n_bounds=(1.0, 2.5), grid=(101, 151), refinements: int = 4) -> DopFit:
    """Fit (L_d, n) of :func:`torchskin.optics.mixed_dop` to DOP curves ``rho (*batch, K)``.

    An exhaustive grid over both parameters, then ``refinements`` zooms of the
    grid around each curve's best point (each ×10 finer), minimizing Δ_RMSρ
    (:func:`torchskin.fitting.metrics.delta_rms`, eq 4.6 having eq 3.16's form).
    ``theta`` (radians, broadcastable to ``rho``) should stay within 0–75° as in the thesis.

    Example:
        >>> from torchskin.optics import mixed_dop
        >>> theta = torch.linspace(0, 1.3, 12, dtype=torch.float64)
        >>> res = fit_dop(theta, mixed_dop(theta, 1.45, 0.7), refinements=2)
        >>> round(float(res.diffuse_fraction), 3), round(float(res.n), 3)
        (0.7, 1.45)
    """
    rho = check_finite(as_tensor(rho, "rho"), "rho")
    theta = check_angles(as_tensor(theta, "theta", like=rho), "theta")
    ld_bounds = _check_bounds(ld_bounds, "ld_bounds", 0.0, 1.0)
    n_bounds = _check_bounds(n_bounds, "n_bounds", 1.0, float("inf"))
    theta = torch.broadcast_to(theta, rho.shape)
    batch = rho.shape[:-1]
    r = rho.reshape(-1, 1, rho.shape[-1])
    ct, st = torch.cos(theta).reshape(r.shape), torch.sin(theta).reshape(r.shape)
    like = dict(dtype=rho.dtype, device=rho.device)
    glo = torch.tensor([ld_bounds[0], n_bounds[0]], **like)
    ghi = torch.tensor([ld_bounds[1], n_bounds[1]], **like)
    steps = torch.tensor([grid[0] - 1, grid[1] - 1], **like)
    lo, hi = glo.expand(r.shape[0], 2), ghi.expand(r.shape[0], 2)
    rows = torch.arange(r.shape[0], device=rho.device)
    for _ in range(refinements + 1):
        a = lo[:, :1] + (hi[:, :1] - lo[:, :1]) * torch.linspace(0, 1, grid[0], **like)
        b = lo[:, 1:] + (hi[:, 1:] - lo[:, 1:]) * torch.linspace(0, 1, grid[1], **like)
        ld = a[:, :, None].expand(-1, -1, grid[1]).reshape(r.shape[0], -1, 1)
        nn = b[:, None, :].expand(-1, grid[0], -1).reshape(r.shape[0], -1, 1)
        err = ((r - mixed_dop_from_angle(ct, st, nn, ld)) ** 2).sum(-1)
        idx = err.argmin(1)
        best = torch.stack([ld[rows, idx, 0], nn[rows, idx, 0]], -1)
        span = (hi - lo) / steps
        lo, hi = torch.maximum(best - span, glo), torch.minimum(best + span, ghi)
    pred = mixed_dop_from_angle(ct, st, best[:, 1:2, None], best[:, 0:1, None])
    dr = delta_rms(r, pred)[:, 0]
    return DopFit(best[:, 0].reshape(batch), best[:, 1].reshape(batch), dr.reshape(batch))
