"""Named physical parameters with bounds, and the bounded ↔ free reparameterizations."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .._checks import check_range


@dataclass(frozen=True)
class ParameterSpec:
    """One physical parameter of a scattering model.

    ``lower``/``upper`` are the physically meaningful bounds the model accepts;
    a fit may search a narrower range. ``default`` lies strictly inside them, so
    that an optimizer started from the defaults sees a gradient in every
    parameter. ``unit`` is "1" for dimensionless; ``smoothness`` says where the
    radiance is not differentiable in this parameter.
    """

    name: str
    lower: float
    upper: float
    default: float
    unit: str
    description: str
    smoothness: str = "smooth"

    def __post_init__(self):
        if not self.lower < self.upper:
            raise ValueError(f"{self.name}: lower bound must be below upper bound")
        if not self.lower < self.default < self.upper:
            raise ValueError(f"{self.name}: default must lie strictly inside its bounds")


def check_parameter(value: Tensor, spec: ParameterSpec) -> Tensor:
    """Refuse NaN/Inf and values outside ``spec``'s bounds, naming the parameter."""
    return check_range(value, spec.name, spec.lower, spec.upper)


# Two maps of the real line onto [lo, hi]:
#
# "sigmoid" (the default)  x = lo + (hi − lo) σ(u). dx/du = (x − lo)(hi − x)/(hi − lo) vanishes
#   only as x reaches a bound, so every interior value (the defaults included) has a live
#   gradient and no value is reached twice. A value exactly on a bound is stored as u = ±1000,
#   where σ is exactly 0 or 1 in every float dtype (so absorption = 0 still gives R–H bit for
#   bit) and the gradient is 0; finite, unlike logit's ±∞, so that weight decay or a line
#   search never meets inf − inf.
# "sin" (MINUIT/lmfit)    x = lo + (hi − lo)(1 + sin u)/2 reaches both bounds at finite u
#   (±π/2), but its derivative cos u is zero there, and it is periodic.
#
# Any smooth map onto the *closed* interval has a zero derivative where it reaches a bound,
# so a value set exactly on a bound stays there under gradient descent with either map.
BOUND_MAPS = ("sigmoid", "sin")
_SATURATED = 1000.0


def check_bound_map(bound_map: str) -> str:
    if bound_map not in BOUND_MAPS:
        raise ValueError(f"bound_map: expected one of {BOUND_MAPS}, got {bound_map!r}")
    return bound_map


def to_physical(u: Tensor, lower, upper, bound_map: str = "sigmoid") -> Tensor:
    """Unconstrained ``u`` → value in ``[lower, upper]``.

    Example:
        >>> to_physical(torch.tensor([-math.inf, 0.0, math.inf]), 0.0, 1.0)
        tensor([0.0000, 0.5000, 1.0000])
    """
    if bound_map == "sigmoid":
        return lower + (upper - lower) * torch.sigmoid(u)
    if bound_map == "sin":
        return lower + (upper - lower) * 0.5 * (1.0 + torch.sin(u))
    raise ValueError(f"bound_map: expected one of {BOUND_MAPS}, got {bound_map!r}")


def to_free(x: Tensor, lower, upper, bound_map: str = "sigmoid") -> Tensor:
    """Value in ``[lower, upper]`` → unconstrained ``u`` (±1000 on the bounds for "sigmoid",
    ``[−π/2, π/2]`` for "sin")."""
    t = ((x - lower) / (upper - lower)).clamp(0.0, 1.0)
    if bound_map == "sigmoid":
        return torch.logit(t).clamp(-_SATURATED, _SATURATED)
    if bound_map == "sin":
        return torch.asin(2.0 * t - 1.0)
    raise ValueError(f"bound_map: expected one of {BOUND_MAPS}, got {bound_map!r}")


def parameter_table(specs) -> str:
    """The specs as a reStructuredText table (name, bounds, default, unit, meaning, smoothness).

    Example:
        >>> print(parameter_table([ParameterSpec("albedo", 0.0, 1.0, 0.5, "1", "diffuse albedo ρ")]))
        ======  ==========  =======  ====  ================  ==========
        name    bounds      default  unit  meaning           smoothness
        ======  ==========  =======  ====  ================  ==========
        albedo  [0.0, 1.0]  0.5      1     diffuse albedo ρ  smooth
        ======  ==========  =======  ====  ================  ==========
    """
    header = ("name", "bounds", "default", "unit", "meaning", "smoothness")
    rows = [(s.name, f"[{s.lower!r}, {s.upper!r}]", repr(s.default), s.unit, s.description, s.smoothness)
            for s in specs]
    widths = [max(len(r[j]) for r in [header, *rows]) for j in range(len(header))]
    rule = "  ".join("=" * w for w in widths)

    def line(r):
        return "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()

    return "\n".join([rule, line(header), rule, *map(line, rows), rule])
