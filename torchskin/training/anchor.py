"""What holds the training subjects' physics near their rendering fit in joint training.

The anchor of a fit (:class:`~torchskin.fitting.result.FitResult`) is its values p̂ and standard
errors σ̂ per curve and parameter, and its residual sum of squares. The joint loss adds the Mahalanobis
distance ½ Σ ((p − p̂)/σ̂)² (:func:`mahalanobis`; diagonal: the fit's marginal errors), so that the age
loss moves a parameter only as far as the curves leave it uncertain, and ½ Δχ², the rise of the
curves' χ² over the fit's (:func:`chi2_rise`), which holds the combinations the marginal errors do
not (the slope, β and absorption of one curve trade against each other). The noise variance of
χ² is pooled over the subjects per region × channel (:func:`noise_variance`): a curve of a few angle
bins has too few residual degrees of freedom to estimate its own. :func:`sse_ratio` is what the
rendering pays: the RMS of the normalized residuals over the fit's (1 at the fit).
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from ..fitting.losses import normalize, normalize_data
from ..fitting.result import FitResult


def fit_anchor(result: FitResult, names: Sequence[str]) -> tuple[Tensor, Tensor, Tensor]:
    """``(values, weights, sse)`` of ``result`` for parameters ``names``: p̂ and 1/σ̂, each
    ``(*batch, P)``, and the fit's residual sum of squares ``(*batch)`` (of the normalized curves,
    0 where it fitted none). A parameter the fit left undetermined (σ̂ infinite, 0 or NaN: no data),
    or whose curve has no more points than parameters (a fit through every point: no residual to
    estimate σ̂ from), has weight 0 and value 0 (:func:`undetermined` says where)."""
    values = torch.stack([result.params[n] for n in names], -1).to(torch.float64)
    se = torch.stack([result.stderr[n] for n in names], -1).to(torch.float64)
    residual = (result.num_points > len(names)).unsqueeze(-1)
    determined = torch.isfinite(se) & (se > 0) & torch.isfinite(values) & residual
    weights = torch.where(determined, 1 / torch.where(determined, se, torch.ones_like(se)), torch.zeros_like(se))
    values = torch.where(determined, values, torch.zeros_like(values))
    sse = result.num_points.to(torch.float64) * result.rmse.to(torch.float64) ** 2
    return values, weights, torch.where(torch.isfinite(sse), sse, torch.zeros_like(sse))


def noise_variance(sse: Tensor, points: Tensor, free: int) -> Tensor:
    """``(R, C)``: the noise variance of the normalized curves pooled over the subjects, Σ SSE / Σ (n − P),
    from the fit's ``sse`` and the curves' ``points`` ``(S, R, C)`` (P = ``free``; curves with n ≤ P
    add nothing); 1 where no curve has residual degrees of freedom."""
    dof = (points - free).clamp_min(0).to(sse.dtype)
    dof = torch.where(sse > 0, dof, torch.zeros_like(dof))
    total, count = sse.sum(0), dof.sum(0)
    return torch.where((count > 0) & (total > 0), total / count.clamp_min(1), torch.ones_like(total))


def undetermined(weights: Tensor) -> Tensor:
    """``(*batch, P)`` bool: the parameters an anchor holds no error for (weight 0)."""
    return weights == 0


def error_variance(weights: Tensor, names: Sequence[str], features: Sequence[str]) -> Tensor:
    """``(B, R·C·F)``: the fit's error variance σ̂² of ``features`` from an anchor's weights 1/σ̂
    ``(B, R, C, P)`` of parameters ``names`` (:func:`fit_anchor`), features last: infinite where the fit
    left a parameter undetermined (weight 0), 0 for a feature that is not among ``names`` (held)."""
    inverse = torch.where(weights > 0, 1 / weights.clamp_min(torch.finfo(weights.dtype).tiny),
                          torch.full_like(weights, torch.inf))
    zero = torch.zeros(weights.shape[:-1], dtype=weights.dtype, device=weights.device)
    se = [inverse[..., list(names).index(n)] if n in names else zero for n in features]
    return (torch.stack(se, -1) ** 2).flatten(1)


def mahalanobis(params: dict[str, Tensor], names: Sequence[str], values: Tensor, weights: Tensor) -> Tensor:
    """½ Σ ((p − p̂)/σ̂)² per subject, ``(B,)``, from physical ``params`` ``(B, R, C)`` and an anchor's
    ``values``/``weights`` ``(B, R, C, P)`` of the same subjects."""
    p = torch.stack([params[n] for n in names], -1)
    return 0.5 * (((p - values) * weights) ** 2).flatten(1).sum(-1)


def curve_sse(pred: Tensor, radiance: Tensor, weight: Tensor, mode: str) -> Tensor:
    """``(...)``: the residual sum of squares of ``pred`` against ``radiance`` (``(..., K)``), both
    normalized as the fit normalizes them, over the points with ``weight`` > 0."""
    valid = weight > 0
    r = normalize_data(radiance, valid, mode) - normalize(pred, radiance, valid, weight, mode)
    return torch.where(valid, r * r, torch.zeros_like(r)).sum(-1)


def chi2_rise(sse: Tensor, fit_sse: Tensor, noise: Tensor) -> Tensor:
    """½ Σ Δχ² per subject ``(B,)``, Δχ² = (SSE − SSE of the fit) / noise variance per curve, from
    ``sse``/``fit_sse`` ``(B, R, C)`` and ``noise`` ``(R, C)`` (:func:`noise_variance`); curves the
    fit left out (SSE 0) count 0."""
    rise = torch.where(fit_sse > 0, (sse - fit_sse) / noise, torch.zeros_like(sse))
    return 0.5 * rise.flatten(1).sum(-1)


def sse_ratio(sse: Tensor, fit_sse: Tensor) -> Tensor:
    """The render RMS over the fit's, pooled over the curves the fit fitted: √(Σ SSE / Σ SSE of the fit)."""
    fitted = fit_sse > 0
    return torch.sqrt(sse[fitted].sum() / fit_sse[fitted].sum().clamp_min(torch.finfo(fit_sse.dtype).tiny))
