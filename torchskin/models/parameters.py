"""Named physical parameters with bounds, and the bounded ↔ free reparameterization."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class ParameterSpec:
    """One physical parameter of a scattering model.

    ``lower``/``upper`` are the physically meaningful bounds the model accepts;
    a fit may search a narrower range. ``unit`` is "1" for dimensionless.
    """

    name: str
    lower: float
    upper: float
    default: float
    unit: str
    description: str

    def __post_init__(self):
        if not self.lower < self.upper:
            raise ValueError(f"{self.name}: lower bound must be below upper bound")
        if not self.lower <= self.default <= self.upper:
            raise ValueError(f"{self.name}: default must lie within its bounds")


# The MINUIT/lmfit bounded transform x = lo + (hi − lo)(1 + sin u)/2: it maps the
# whole real line onto [lo, hi], reaches both bounds exactly at finite u (so a
# value set at a bound is represented exactly, e.g. absorption = 0 gives R–H bit
# for bit), and any optimizer can move u freely. A logistic map cannot reach its
# bounds, which would make "exactly on a bound" unrepresentable.

def to_physical(u: Tensor, lower, upper) -> Tensor:
    """Unconstrained ``u`` → value in ``[lower, upper]``."""
    return lower + (upper - lower) * 0.5 * (1.0 + torch.sin(u))


def to_free(x: Tensor, lower, upper) -> Tensor:
    """Value in ``[lower, upper]`` → unconstrained ``u`` in ``[−π/2, π/2]``."""
    t = 2.0 * (x - lower) / (upper - lower) - 1.0
    return torch.asin(t.clamp(-1.0, 1.0))
