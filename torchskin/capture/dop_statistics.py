"""The thesis's DOP statistics (Tables 4.6/4.7): mean DOP per angle range, and its correlation
with a fitted parameter."""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from .._checks import as_tensor

THESIS_RANGES = ((0, 15), (16, 30), (31, 45), (46, 60), (61, 75))


def average_in_ranges(theta_deg, rho, valid=None, ranges=THESIS_RANGES) -> tuple[Tensor, Tensor]:
    """Mean DOP of ``rho (*batch, K)`` within each of the thesis's angle ranges (degrees).

    The labelled ranges (0–15, 16–30, …) are made contiguous: range j covers
    lo_j ≤ θ < lo_{j+1}, the last lo ≤ θ ≤ hi. Returns ``(means (*batch, R),
    counts (*batch, R))``; an empty range gives NaN with count 0.

    Example:
        >>> means, counts = average_in_ranges(torch.tensor([5.0, 20.0, 25.0]), torch.tensor([0.1, 0.2, 0.4]))
        >>> counts.tolist(), [round(v, 3) for v in means[:2].tolist()]
        ([1, 2, 0, 0, 0], [0.1, 0.3])
    """
    rho = as_tensor(rho, "rho")
    theta = torch.broadcast_to(as_tensor(theta_deg, "theta_deg", like=rho), rho.shape)
    valid = torch.ones_like(rho, dtype=torch.bool) if valid is None else torch.broadcast_to(valid, rho.shape)
    means, counts = [], []
    for j, (lo, hi) in enumerate(ranges):
        upper = theta < ranges[j + 1][0] if j + 1 < len(ranges) else theta <= hi
        m = valid & (theta >= lo) & upper
        c = m.sum(-1)
        s = torch.where(m, rho, torch.zeros_like(rho)).sum(-1)
        means.append(torch.where(c > 0, s / c.clamp_min(1), torch.full_like(s, math.nan)))
        counts.append(c)
    return torch.stack(means, -1), torch.stack(counts, -1)


def correlate(parameter, dop_means) -> tuple[np.ndarray, np.ndarray]:
    """Pearson r and two-tailed p (``scipy.stats.pearsonr``) between a fitted parameter ``(N,)``
    and each DOP range ``(N, R)``, as the thesis's Tables 4.6/4.7.

    Samples with a NaN in a range are left out of that range; a range with fewer
    than 3 samples or a constant column gives NaN.
    """
    from scipy import stats

    x = np.asarray(torch.as_tensor(parameter).detach().cpu(), dtype=float).reshape(-1)
    y = np.asarray(torch.as_tensor(dop_means).detach().cpu(), dtype=float).reshape(x.shape[0], -1)
    r, p = np.full(y.shape[1], np.nan), np.full(y.shape[1], np.nan)
    for j in range(y.shape[1]):
        ok = np.isfinite(x) & np.isfinite(y[:, j])
        if ok.sum() >= 3 and np.ptp(x[ok]) > 0 and np.ptp(y[ok, j]) > 0:
            r[j], p[j] = stats.pearsonr(x[ok], y[ok, j])
    return r, p
