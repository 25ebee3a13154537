"""A spatial prior for noisy captures: each map pooled over a disc of neighbouring pixels.

Skin varies slowly across a face compared with the noise of one pixel's fit, so each fitted pixel's
value is replaced by the inverse-variance weighted mean of the fitted values within ``radius``
pixels (weights 1 / stderr², only pixels with status ok and a finite error). The pooled standard
error, (Σ 1/stderr²)^(-1/2), treats the pixels as independent and leaves out the pooling's own bias
where the map changes within the disc: the prior trades resolution for noise.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from .result import ParameterMaps


def disc(radius: int) -> torch.Tensor:
    """``(2r + 1, 2r + 1)`` float64 kernel: 1 within ``radius`` of the center, else 0."""
    r = torch.arange(-radius, radius + 1, dtype=torch.float64)
    return ((r[:, None] ** 2 + r[None, :] ** 2) <= radius ** 2 + 1e-9).to(torch.float64)


def _sum_over(values: np.ndarray, kernel: torch.Tensor) -> np.ndarray:
    k = kernel.shape[-1]
    t = torch.as_tensor(values, dtype=torch.float64)[None, None]
    return torch.nn.functional.conv2d(t, kernel[None, None], padding=k // 2)[0, 0].numpy()


def pool_maps(maps: ParameterMaps, radius: int = 2) -> ParameterMaps:
    """``maps`` with every parameter map and its stderr pooled over discs of ``radius`` pixels
    (the fitted pixels only; Δ_RMS, status, normals and mask as they were).

    Example:
        >>> ok = np.zeros((3, 3), np.int8); x = np.array([[1.0, 2, 3]] * 3); se = np.ones((3, 3))
        >>> m = ParameterMaps("m", {"a": x}, {"a": se}, se, ok, np.zeros((3, 3, 3)), ok == 0, {})
        >>> pool_maps(m, 1).params["a"][1].tolist(), round(float(pool_maps(m, 1).stderr["a"][1, 1]), 4)
        ([1.25, 2.0, 2.75], 0.4472)
    """
    kernel = disc(radius)
    params, stderr = {}, {}
    for name in maps.names:
        x, se = maps.params[name], maps.stderr[name]
        good = (maps.status == 0) & np.isfinite(x) & np.isfinite(se) & (se > 0)
        w = np.where(good, 1.0 / np.where(good, se, 1.0) ** 2, 0.0)
        total = _sum_over(w, kernel)
        mean = _sum_over(np.where(good, w * x, 0.0), kernel) / np.where(total > 0, total, 1.0)
        keep = good & (total > 0)
        params[name] = np.where(keep, mean, x)
        stderr[name] = np.where(keep, 1.0 / np.sqrt(np.where(total > 0, total, 1.0)), se)
    return replace(maps, params=params, stderr=stderr, prior=f"pooled over discs of radius {radius} px, "
                   "weighted by 1/stderr²")
