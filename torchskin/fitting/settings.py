"""What a solve to a tolerance fits and how: :class:`FitSettings`, the options of
:func:`~torchskin.fitting.converge.converge` (and of the differentiable layer, :mod:`torchskin.layers`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..measurements import Measurements
from ..models.base import ScatteringModel
from ..models.registry import build_model
from .api import fit
from .arguments import check_settings
from .converge import CurveInfo, converge
from .coverage import no_signal
from .objective import Objective
from .space import COARSE_GRID, SearchSpace


@dataclass(frozen=True)
class FitSettings:
    """The model, normalization, method, bounds, fixed values, starts, iteration cap, tied slopes and seed
    of a fit (as :func:`torchskin.fitting.fit` takes them), and the ``tolerance`` each curve is solved to."""

    model: str = "absorptive-exponential"
    normalization: str = "scale"
    method: str = "gradient"
    bounds: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)
    starts: int = 1
    max_iter: int = 200
    tie_slopes: bool = True
    seed: int = 0
    tolerance: float = 1e-9

    def __post_init__(self):
        check_settings(self)

    def model_kwargs(self) -> dict:
        """Constructor options of the model (``tie_slopes`` for the layered models)."""
        return {"tie_slopes": self.tie_slopes} if hasattr(build_model(self.model), "tie_slopes") else {}

    def probe(self):
        """A model of these settings, of no batch shape."""
        return build_model(self.model, **self.model_kwargs())

    def space(self, like: Tensor | None = None, model: ScatteringModel | None = None) -> SearchSpace:
        """The search space (free names, bounds, fixed values in ``like``'s dtype and device) of ``model``
        (default: :meth:`probe`)."""
        return SearchSpace.build(model or self.probe(), self.normalization, self.bounds or None, self.fixed or None,
                                 like=like)

    def objective(self, data: Measurements) -> Objective:
        """The float64 objective of these settings on ``data``."""
        model = build_model(self.model, batch_shape=data.batch_shape, dtype=torch.float64,
                            device=data.radiance.device, **self.model_kwargs())
        return Objective(model, data, self.space(like=data.radiance, model=model), self.normalization, torch.float64)

    def converge(self, data: Measurements) -> tuple[Tensor, Tensor, CurveInfo]:
        """The free parameters ``(*batch, P)`` of every curve solved to :attr:`tolerance`
        (:func:`~torchskin.fitting.converge.converge`), which rest on a bound ``(*batch, P)``, and their
        :class:`CurveInfo`; curves without signal (:func:`no_signal`) get NaN."""
        obj = self.objective(data)
        names = obj.space.names
        empty = no_signal(obj, len(names))
        z, converged, iterations, step = converge(obj, self._starts(obj, data), empty, self.max_iter, self.tolerance)
        values = obj.space.to_values(z)
        values = torch.where(empty.unsqueeze(-1), torch.full_like(values, torch.nan), values)
        at_bound = obj.space.at_bound(z) & ~empty.unsqueeze(-1)
        batch = tuple(data.batch_shape)
        info = CurveInfo(converged=converged.reshape(batch), no_data=empty.reshape(batch),
                         iterations=iterations.reshape(batch), step=step.reshape(batch))
        return values.reshape(*batch, -1), at_bound.reshape(*batch, -1), info

    def _starts(self, obj: Objective, data: Measurements) -> Tensor:
        """``(C, S, P)`` unit-box starts: the model's defaults and seeded random points (``"gradient"``), or
        the best point of a coarse grid (the grid methods)."""
        names = obj.space.names
        if self.method != "gradient" and names:
            res = fit(self.model, data, normalization=self.normalization, method="grid", bounds=self.bounds or None,
                      fixed=self.fixed or None, tie_slopes=self.tie_slopes,
                      grid={n: COARSE_GRID.get(n, 11) for n in names}, dtype=torch.float64)
            values = torch.stack([res.params[n].reshape(-1) for n in names], -1)
            return obj.space.to_z(torch.nan_to_num(values)).unsqueeze(1)
        z0 = obj.space.seeded_starts(obj.model, obj.C, self.starts, self.seed, defaults_first=True,
                                     dtype=torch.float64)
        return z0.to(obj.device)
