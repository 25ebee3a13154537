"""The layer's inputs checked at the door, each error naming the argument: the inner fit's settings
(:class:`~torchskin.layers.scattering_features.FitSettings`) and the curves."""
from __future__ import annotations

from numbers import Real

import torch
from torch import Tensor

from ..fitting.arguments import METHODS, check_bounds, check_choice, check_count, check_seed
from ..fitting.objective import NORMALIZATIONS


def check_settings(settings) -> None:
    """Refuse settings the inner fit cannot use: an unknown method or normalization, a count below 1,
    a seed out of range, bounds that are not pairs, a tolerance outside (0, 1)."""
    check_choice("method", settings.method, METHODS)
    check_choice("normalization", settings.normalization, tuple(NORMALIZATIONS))
    check_count("starts", settings.starts, 1)
    check_count("max_iter", settings.max_iter, 1)
    check_seed(settings.seed)
    check_bounds(settings.bounds)
    if not isinstance(settings.tie_slopes, bool):
        raise TypeError(f"tie_slopes: expected True or False, got {settings.tie_slopes!r}")
    tolerance = settings.tolerance
    if isinstance(tolerance, bool) or not isinstance(tolerance, Real) or not 0 < tolerance < 1:
        raise ValueError(f"tolerance: expected a number in (0, 1), got {tolerance!r}")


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
