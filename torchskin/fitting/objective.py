"""Residuals of a batch of curves under a model and a normalization mode (SPEC §5)."""
from __future__ import annotations

import copy

import torch
from torch import Tensor

from .._checks import tiny
from ..models.base import ScatteringModel
from ..models.directions import Directions
from ..measurements import Measurements
from .space import SearchSpace

NORMALIZATIONS = ("max", "scale", "none")


def masked_max(x: Tensor, valid: Tensor) -> Tensor:
    """Max over the last dim among ``valid`` entries (keepdim)."""
    return torch.where(valid, x, torch.full_like(x, -torch.inf)).amax(-1, keepdim=True)


class Objective:
    """Flattened curves ``(C, K)`` and the maps from parameters to residuals.

    Parameter tensors handed in have shape ``(C, S)`` (S starts per curve);
    predictions and residuals ``(C, S, K)``.
    """

    def __init__(self, model: ScatteringModel, data: Measurements, space: SearchSpace, normalization: str,
                 dtype=torch.float64):
        if normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization: expected one of {NORMALIZATIONS}, got {normalization!r}")
        self.model, self.space, self.normalization = model, space, normalization
        device = data.radiance.device
        self.C, self.K = data.num_curves, data.num_angles
        self.shared = data.shared_angles
        rad = data.radiance.to(dtype).reshape(self.C, self.K)
        self.valid = data.valid.reshape(self.C, self.K)
        w = torch.ones_like(rad) if data.weight is None else data.weight.to(dtype).reshape(self.C, self.K)
        self.W = torch.where(self.valid, w, torch.zeros_like(w))
        self.D = torch.where(self.valid, rad, torch.zeros_like(rad))
        if normalization == "max":
            self.D = self.D / masked_max(self.D, self.valid).clamp_min(tiny(self.D))
        self.count = self.valid.sum(-1)
        if self.shared:
            angles = [getattr(data, n).to(dtype).reshape(-1)[-self.K:] if getattr(data, n).numel() > 1
                      else getattr(data, n).to(dtype).reshape(1).expand(self.K) for n in ("theta_i", "theta_s", "phi_s")]
            self.dirs = Directions.from_angles(*angles, check=False)
        else:
            angles = [a.to(dtype).reshape(self.C, 1, self.K) for a in data.angles()]
            self.dirs = Directions.from_angles(*angles, check=False)
        self.fixed = {k: torch.broadcast_to(v.to(device=device, dtype=dtype), data.batch_shape).reshape(self.C, 1)
                      for k, v in space.fixed.items()}
        self.dtype, self.device = dtype, device

    def subset(self, index: Tensor) -> "Objective":
        """The same objective restricted to curves ``index``."""
        sub = copy.copy(self)
        sub.D, sub.W, sub.valid, sub.count = self.D[index], self.W[index], self.valid[index], self.count[index]
        sub.fixed = {k: v[index] for k, v in self.fixed.items()}
        if not self.shared:
            sub.dirs = Directions(*[t[index] for t in self.dirs])
        sub.C = sub.D.shape[0]
        return sub

    def _with_fixed(self, x: dict[str, Tensor]) -> dict[str, Tensor]:
        """Free values ``(C, S)`` joined by the fixed ones, expanded to the same shape."""
        if not x:
            return dict(self.fixed)
        first = next(iter(x.values()))
        return {**{k: v.expand_as(first) for k, v in self.fixed.items()}, **x}

    def params(self, x: dict[str, Tensor]) -> dict[str, Tensor]:
        """Free values ``(C, S)`` + fixed + derived, each ready to broadcast against ``(C, S, K)``."""
        return {k: v.unsqueeze(-1) for k, v in self.model.complete(self._with_fixed(x)).items()}

    def predict(self, x: dict[str, Tensor]) -> Tensor:
        return self.model.evaluate(self.params(x), self.dirs)

    def normalize(self, pred: Tensor, valid: Tensor) -> Tensor:
        """Apply the normalization to predictions ``(..., K)`` against ``self.D``."""
        if self.normalization == "max":
            return pred / masked_max(pred, valid).clamp_min(tiny(pred))
        if self.normalization == "scale":
            W, D = self.W.unsqueeze(-2), self.D.unsqueeze(-2)
            k = (W * D * pred).sum(-1, keepdim=True) / (W * pred * pred).sum(-1, keepdim=True).clamp_min(tiny(pred))
            return k.clamp_min(0.0) * pred
        return pred

    def fitted(self, x: dict[str, Tensor]) -> Tensor:
        """Normalized predictions ``(C, S, K)``."""
        return self.normalize(self.predict(x), self.valid.unsqueeze(-2))

    def residuals(self, x: dict[str, Tensor]) -> Tensor:
        """Weighted residuals ``(C, S, K)``, zero at invalid points."""
        return torch.sqrt(self.W).unsqueeze(-2) * (self.D.unsqueeze(-2) - self.fitted(x))

    def residuals_and_jacobian(self, x: dict[str, Tensor], steps: dict[str, float]) -> tuple[Tensor, Tensor]:
        """Residuals ``(C, S, K)`` at ``x`` and their forward-difference Jacobian ``(C, S, K, P)``
        in physical units (one ``steps`` entry per free parameter, in ``space.names`` order)."""
        params = {k: v.unsqueeze(-1) for k, v in self._with_fixed(x).items()}        # (C, S, 1)
        pred = self.model.evaluate_perturbed(params, self.dirs, steps)                # (C, S, 1 + P, K)
        C, S, m, K = pred.shape
        fitted = self.normalize(pred.reshape(C, S * m, K), self.valid.unsqueeze(-2)).reshape(C, S, m, K)
        r = torch.sqrt(self.W)[:, None, None] * (self.D[:, None, None] - fitted)
        h = torch.tensor([steps[n] for n in self.space.names], dtype=r.dtype, device=r.device)
        J = (r[:, :, 1:] - r[:, :, :1]) / h[:, None]
        return r[:, :, 0], J.transpose(-1, -2)

    def loss(self, x: dict[str, Tensor]) -> Tensor:
        r = self.residuals(x)
        return (r * r).sum(-1)
