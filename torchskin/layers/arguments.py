"""The layer's curves checked at the door, each error naming the argument (the inner fit's settings are
checked by :class:`~torchskin.fitting.settings.FitSettings`)."""
from __future__ import annotations

import torch
from torch import Tensor


def check_curves(radiance, valid) -> Tensor | None:
    """Check ``radiance (*batch, K)`` and the optional bool mask ``valid``; the mask as weights
    broadcast to ``radiance`` (None without one)."""
    if not isinstance(radiance, Tensor) or not radiance.is_floating_point():
        raise TypeError("radiance: expected a floating-point tensor of shape (*batch, K)")
    if radiance.dim() < 2:
        raise ValueError(f"radiance: expected shape (*batch, K) with at least one batch dim, got {tuple(radiance.shape)}")
    if valid is None:
        return None
    if not isinstance(valid, Tensor) or valid.dtype != torch.bool:
        raise TypeError("valid: expected a bool tensor broadcastable to radiance")
    try:
        return torch.broadcast_to(valid, radiance.shape).to(radiance.dtype)
    except RuntimeError as exc:
        raise ValueError(f"valid: shape {tuple(valid.shape)} does not broadcast to radiance "
                         f"{tuple(radiance.shape)}") from exc
