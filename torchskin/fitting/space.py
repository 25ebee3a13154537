"""The search space of a fit: which parameters are free, their bounds, grids and defaults."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..models.base import ScatteringModel

# Chapter 3's ranges (conventions: Fit metrics) for the layered models; the rest from the models' own bounds.
THESIS_BOUNDS = {
    "slope": (0.12, 4.1), "sub_slope": (0.12, 4.1), "beta": (0.01, 1.0), "n": (1.3, 1.5),
    "absorption": (0.0, 1.0), "sigma_s": (0.01, 1.0), "sigma_a": (0.01, 1.0), "eta": (1.3, 1.5),
}
# the thesis's exhaustive grid (5.05 M combinations for the absorptive model)
THESIS_GRID = {"slope": 50, "sub_slope": 50, "beta": 100, "n": 10, "absorption": 101,
               "sigma_s": 100, "sigma_a": 100, "eta": 10, "roughness": 181, "albedo": 101}
# a value within this fraction of its fit range from a bound rests on the bound (FitResult.at_bound, the
# layer's zero gradient)
AT_BOUND = 1e-6
# a coarse grid that seeds the gradient stage of "grid+gradient"
COARSE_GRID = {"slope": 24, "sub_slope": 12, "beta": 21, "n": 5, "absorption": 11,
               "sigma_s": 12, "sigma_a": 12, "eta": 5, "roughness": 46, "albedo": 21}


@dataclass
class SearchSpace:
    """Free parameter names with their fit bounds, and the values held fixed.

    ``fixed`` maps names to tensors broadcastable to the curve batch; parameters
    the model derives (a tied sub_slope) appear in neither.
    """

    names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    fixed: dict[str, Tensor] = field(default_factory=dict)
    unidentified: tuple[str, ...] = ()

    @classmethod
    def build(cls, model: ScatteringModel, normalization: str, bounds=None, fixed=None, like: Tensor | None = None):
        bounds = dict(bounds or {})
        fixed = dict(fixed or {})
        names = model.free_names()
        for key in list(bounds) + list(fixed):
            if key not in model.parameter_names():
                raise KeyError(f"{type(model).__name__} has no parameter {key!r}; it has {model.parameter_names()}")
            if key not in names:
                raise ValueError(f"{key}: is derived from {model.tied()[key]} and cannot be bounded or fixed")
        # pure scale factors cannot be seen through a normalization: hold them, and say so
        unidentified = tuple(n for n in names if normalization != "none" and n in model.scale_only
                             and n not in fixed)
        fixed_t = {}
        for name in names:
            spec = model.spec(name)
            if name in fixed or name in unidentified:
                v = torch.as_tensor(fixed.get(name, spec.default), dtype=like.dtype if like is not None else None,
                                    device=like.device if like is not None else None)
                if not bool(torch.isfinite(v).all()):
                    raise ValueError(f"fixed[{name!r}]: expected finite values, got {v.tolist()}")
                if bool((v < spec.lower).any()) or bool((v > spec.upper).any()):
                    raise ValueError(f"fixed {name}: expected values in [{spec.lower}, {spec.upper}]")
                fixed_t[name] = v
        free = tuple(n for n in names if n not in fixed_t)
        out = {}
        for name in free:
            spec = model.spec(name)
            lo, hi = bounds.get(name, THESIS_BOUNDS.get(name, (spec.lower, spec.upper)))
            lo, hi = float(lo), float(hi)
            if not (spec.lower <= lo < hi <= spec.upper):
                raise ValueError(f"bounds[{name!r}]: expected lower < upper within the model's "
                                 f"[{spec.lower}, {spec.upper}], got ({lo}, {hi})")
            out[name] = (lo, hi)
        return cls(free, out, fixed_t, unidentified)

    def lower_bounds(self, like: Tensor) -> Tensor:
        """Each free parameter's lower bound ``(P,)`` in ``like``'s dtype and device: the value at z = 0."""
        return torch.tensor([self.bounds[n][0] for n in self.names], dtype=like.dtype, device=like.device)

    def widths(self, like: Tensor) -> Tensor:
        """Each free parameter's fit range ``(P,)``: physical units per unit-box unit."""
        return torch.tensor([hi - lo for lo, hi in (self.bounds[n] for n in self.names)],
                            dtype=like.dtype, device=like.device)

    def to_x(self, z: Tensor, box: tuple[Tensor, Tensor] | None = None) -> dict[str, Tensor]:
        """Unit-box coordinates z = (x − lo)/(hi − lo) ``(..., P)`` → physical values by name, each ``(...)``;
        ``box``: :meth:`lower_bounds` and :meth:`widths`, where a loop has them at hand."""
        if z.shape[-1] != len(self.names):
            raise ValueError(f"z: expected {len(self.names)} unit-box coordinates on the last dim, got "
                             f"shape {tuple(z.shape)}")
        lo, width = box or (self.lower_bounds(z), self.widths(z))
        return dict(zip(self.names, (lo + width * z).unbind(-1)))

    def to_values(self, z: Tensor) -> Tensor:
        """Unit-box coordinates ``(..., P)`` → physical parameter vectors ``(..., P)`` (``names`` order):
        :meth:`to_x` stacked, the inverse of :meth:`to_z`."""
        return self.lower_bounds(z) + self.widths(z) * z

    def to_z(self, values: Tensor) -> Tensor:
        """Physical parameter vectors ``(..., P)`` (``names`` order) → unit-box coordinates, clamped to [0, 1]."""
        return ((values - self.lower_bounds(values)) / self.widths(values)).clamp(0.0, 1.0)

    def at_bound(self, z: Tensor) -> Tensor:
        """Which unit-box coordinates ``(..., P)`` rest on a bound: within :data:`AT_BOUND` of 0 or 1."""
        return (z <= AT_BOUND) | (z >= 1 - AT_BOUND)

    def seeded_starts(self, model: ScatteringModel, curves: int, count: int, seed: int, *, defaults_first: bool,
                      dtype: torch.dtype) -> Tensor:
        """``count`` seeded uniform starts per curve ``(curves, count, P)`` in the unit box, drawn on the CPU
        (a seed gives the same starts on any device); with ``defaults_first`` the first is ``model``'s defaults."""
        g = torch.Generator(device="cpu").manual_seed(seed)
        z0 = torch.rand((curves, count, len(self.names)), generator=g, dtype=dtype)
        if defaults_first and count and self.names:
            z0[:, 0] = self.to_z(torch.tensor([model.spec(n).default for n in self.names], dtype=dtype))
        return z0

    def grid_axes(self, sizes: dict[str, int] | None, default: dict[str, int], dtype, device) -> dict[str, Tensor]:
        sizes = dict(sizes or {})
        for key in sizes:
            if key not in self.names:
                raise KeyError(f"grid: {key!r} is not a free parameter of this fit ({self.names})")
        axes = {}
        for name in self.names:
            k = int(sizes.get(name, default.get(name, 21)))
            if k < 1:
                raise ValueError(f"grid[{name!r}]: expected at least 1 point, got {k}")
            lo, hi = self.bounds[name]
            axes[name] = torch.linspace(lo, hi, k, dtype=dtype, device=device) if k > 1 else \
                torch.tensor([(lo + hi) / 2], dtype=dtype, device=device)
        return axes
