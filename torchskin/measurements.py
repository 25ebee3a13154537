"""Measured radiance curves and the angles they were taken at."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ._checks import as_tensor, check_angles, check_finite


@dataclass(frozen=True)
class Measurements:
    """Radiance curves ``(*batch, K)`` with angles broadcastable to them.

    Invalid points — NaN/Inf radiance and zero weight — are kept but masked
    (:attr:`valid`), never passed to a fit. Zero and negative radiance are
    valid: noisy measurements of dark directions (conventions: Fit metrics).

    Args:
        theta_i, theta_s, phi_s: Beckmann-frame angles (radians), broadcastable
            to ``radiance``; shape ``(K,)`` shares one set of directions by all curves.
        radiance: ``(*batch, K)``.
        weight: optional non-negative weights broadcastable to ``radiance``.

    Example:
        >>> m = Measurements(torch.zeros(5), torch.linspace(0, 1, 5), torch.zeros(5), torch.rand(3, 5) + 0.1)
        >>> m.batch_shape, m.num_angles, m.shared_angles
        (torch.Size([3]), 5, True)
    """

    theta_i: Tensor
    theta_s: Tensor
    phi_s: Tensor
    radiance: Tensor
    weight: Tensor | None = None

    def __post_init__(self):
        radiance = as_tensor(self.radiance, "radiance")
        if radiance.dim() < 1 or radiance.shape[-1] == 0:
            raise ValueError(f"radiance: expected shape (*batch, K) with K ≥ 1, got {tuple(radiance.shape)}")
        object.__setattr__(self, "radiance", radiance)
        for name in ("theta_i", "theta_s", "phi_s"):
            t = check_finite(as_tensor(getattr(self, name), name, like=radiance), name)
            if name != "phi_s":
                check_angles(t, name)
            try:
                torch.broadcast_shapes(t.shape, radiance.shape)
            except RuntimeError as exc:
                raise ValueError(f"{name}: shape {tuple(t.shape)} does not broadcast to radiance "
                                 f"{tuple(radiance.shape)}") from exc
            if torch.broadcast_shapes(t.shape, radiance.shape) != radiance.shape:
                raise ValueError(f"{name}: shape {tuple(t.shape)} would enlarge radiance {tuple(radiance.shape)}")
            object.__setattr__(self, name, t)
        if self.weight is not None:
            w = check_finite(as_tensor(self.weight, "weight", like=radiance), "weight")
            if bool((w < 0).any()):
                raise ValueError("weight: expected non-negative values")
            try:
                w = torch.broadcast_to(w, radiance.shape)
            except RuntimeError:
                raise ValueError(f"weight: shape {tuple(w.shape)} does not broadcast to radiance "
                                 f"{tuple(radiance.shape)}") from None
            object.__setattr__(self, "weight", w)

    @property
    def batch_shape(self) -> torch.Size:
        return self.radiance.shape[:-1]

    @property
    def num_angles(self) -> int:
        return self.radiance.shape[-1]

    @property
    def num_curves(self) -> int:
        return math.prod(self.batch_shape)

    @property
    def shared_angles(self) -> bool:
        """True when every curve was measured at the same K directions."""
        return all(getattr(self, n).numel() <= self.num_angles for n in ("theta_i", "theta_s", "phi_s"))

    @property
    def valid(self) -> Tensor:
        """``(*batch, K)`` mask of usable points: finite radiance (of any sign) with non-zero weight."""
        ok = torch.isfinite(self.radiance)
        if self.weight is not None:
            ok = ok & (self.weight > 0)
        return ok

    def angles(self, shape=None) -> tuple[Tensor, Tensor, Tensor]:
        """The three angle tensors broadcast to ``shape`` (default: radiance's shape)."""
        shape = self.radiance.shape if shape is None else shape
        return tuple(torch.broadcast_to(getattr(self, n), shape) for n in ("theta_i", "theta_s", "phi_s"))

    def select(self, index) -> "Measurements":
        """Keep measurements ``index`` (a mask or indices along K)."""
        def take(t):
            return t[..., index] if t.shape[-1] == self.num_angles else t
        return Measurements(take(self.theta_i), take(self.theta_s), take(self.phi_s), take(self.radiance),
                            None if self.weight is None else take(self.weight))

    def to(self, *args, **kwargs) -> "Measurements":
        def mv(t):
            return None if t is None else t.to(*args, **kwargs)
        return Measurements(mv(self.theta_i), mv(self.theta_s), mv(self.phi_s), mv(self.radiance), mv(self.weight))
