"""Residuals of a batch of curves under a model and a normalization mode (conventions: Fit metrics)."""
from __future__ import annotations

import copy

import torch
from torch import Tensor
from torch.autograd import forward_ad

from ..models.base import ScatteringModel
from ..models.directions import Directions
from ..measurements import Measurements
from . import losses
from .space import SearchSpace

NORMALIZATIONS = losses.MODES


class NoTangentsError(RuntimeError):
    """Forward-mode AD carried no tangent through a model's evaluation (:meth:`Objective.residuals_and_exact_jacobian`)."""


class Objective:
    """Flattened curves ``(C, K)`` and the maps from parameters to residuals.

    Parameter tensors handed in have shape ``(C, S)`` (S starts per curve);
    predictions and residuals ``(C, S, K)``. The loss is :mod:`.losses`'s, with
    the data normalized once here (``D``); ``valid`` marks every finite point
    with non-zero weight.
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
        self.D = losses.normalize_data(rad, self.valid, normalization)
        self.count = self.valid.sum(-1)
        # √w and √w·d: the "scale" residuals √w (d − k p) = √w d − k √w p in a third of the operations
        self.root_w = torch.sqrt(self.W)
        self.root_wd = self.root_w * self.D
        self.all_valid = bool(self.valid.all())
        if self.shared:
            angles = [getattr(data, n).to(dtype).reshape(-1)[-self.K:] if getattr(data, n).numel() > 1
                      else getattr(data, n).to(dtype).reshape(1).expand(self.K) for n in ("theta_i", "theta_s", "phi_s")]
            self.dirs = Directions.from_angles(*angles, check=False)
        else:
            angles = [a.to(dtype).reshape(self.C, 1, self.K) for a in data.angles()]
            self.dirs = Directions.from_angles(*angles, check=False)
        self.fixed = {k: torch.broadcast_to(v.to(device=device, dtype=dtype), data.batch_shape).reshape(self.C, 1)
                      for k, v in space.fixed.items()}
        # a fixed value that every curve shares enters the model as one number, so that what the model
        # computes from it and the angles alone (the layered models' refraction for a held n) is computed
        # once, not once per curve
        self.shared_fixed = {k: v[:1] for k, v in self.fixed.items() if bool((v == v[:1]).all())}
        self.dtype, self.device = dtype, device
        # (C, P): free parameters held at their start for some curves (a model's frozen elements)
        self.held = torch.zeros((self.C, len(space.names)), dtype=torch.bool, device=device)

    def subset(self, index) -> "Objective":
        """The same objective restricted to curves ``index`` (indices, a mask or a slice)."""
        sub = copy.copy(self)
        sub.D, sub.W, sub.valid, sub.count = self.D[index], self.W[index], self.valid[index], self.count[index]
        sub.root_w, sub.root_wd = self.root_w[index], self.root_wd[index]
        sub.fixed = {k: v[index] for k, v in self.fixed.items()}
        sub.held = self.held[index]
        if not self.shared:
            sub.dirs = self.dirs.map(lambda t: t[index])
        sub.C = sub.D.shape[0]
        return sub

    def _with_fixed(self, x: dict[str, Tensor]) -> dict[str, Tensor]:
        """Free values ``(C, S)`` joined by the fixed ones, expanded to the same shape (``(1, 1)`` for a
        value every curve shares)."""
        if not x:
            return dict(self.fixed)
        first = next(iter(x.values()))
        return {**{k: self.shared_fixed[k] if k in self.shared_fixed else v.expand_as(first)
                   for k, v in self.fixed.items()}, **x}

    def params(self, x: dict[str, Tensor]) -> dict[str, Tensor]:
        """Free values ``(C, S)`` + fixed + tied, each ready to broadcast against ``(C, S, K)``."""
        return {k: v.unsqueeze(-1) for k, v in self.model.complete(self._with_fixed(x)).items()}

    def predict(self, x: dict[str, Tensor]) -> Tensor:
        return self.model.evaluate(self.params(x), self.dirs)

    def _against_data(self, op, pred: Tensor, extra: int) -> Tensor:
        """``op`` (``losses.normalize`` or ``losses.residuals``) of ``pred`` with ``extra`` dims after the curves."""
        shape = (self.C,) + (1,) * extra + (self.K,)
        return op(pred, self.D.reshape(shape), self.valid.reshape(shape), self.W.reshape(shape), self.normalization)

    def fitted(self, x: dict[str, Tensor]) -> Tensor:
        """Normalized predictions ``(C, S, K)``."""
        return self._against_data(losses.normalize, self.predict(x), 1)

    def residuals_of(self, pred: Tensor, extra: int) -> Tensor:
        """Weighted residuals of predictions ``pred`` ``(C, S, K)`` (``extra`` = 1) or ``(C, S, M, K)`` (``extra`` = 2),
        zero at invalid points."""
        shape = (self.C,) + (1,) * extra + (self.K,)
        if self.normalization == "max":
            # losses.residuals(mode="max") with the data normalized once (D: its own normalization leaves it
            # as it is, to the bit) and √w prepared: a third of the operations, the same residuals
            valid = self.valid.reshape(shape)
            peak = pred.amax(-1, keepdim=True) if self.all_valid else losses.masked_max(pred, valid)
            r = self.root_w.reshape(shape) * (self.D.reshape(shape) - pred / losses.positive_or_one(peak))
            return r if self.all_valid else torch.where(valid, r, torch.zeros_like(r))
        if self.normalization != "scale":
            return self._against_data(losses.residuals, pred, extra)
        # losses.residuals(mode="scale") with the data's √w and √w·d prepared once (the fits' hot path)
        q = self.root_w.reshape(shape) * pred
        wd = self.root_wd.reshape(shape)
        r = wd - losses.least_squares_scale((wd * q).sum(-1, keepdim=True), (q * q).sum(-1, keepdim=True)) * q
        return r if self.all_valid else torch.where(self.valid.reshape(shape), r, torch.zeros_like(r))

    def residuals(self, x: dict[str, Tensor]) -> Tensor:
        """Weighted residuals ``(C, S, K)``, zero at invalid points."""
        return self.residuals_of(self.predict(x), 1)

    def residuals_and_jacobian(self, x: dict[str, Tensor], steps: dict[str, float], *, central: bool = False
                               ) -> tuple[Tensor, Tensor]:
        """Residuals ``(C, S, K)`` at ``x`` and their finite-difference Jacobian ``(C, S, K, P)``
        in physical units (one step ``h`` per free parameter in ``steps``, ``space.names`` order).

        Forward differences (1 + P points) err by ~h + ε/h, ~√ε at h = √ε of the range; central
        differences (twice the points) by ~h² + ε/h, ~ε^(2/3) at h = ε^(1/3) (see
        :func:`~torchskin.fitting.levenberg_marquardt.jacobian_step`). The Levenberg–Marquardt
        takes forward steps: it judges each step on the exact loss, so the Jacobian only steers
        it, and forward steps fit faster than central ones or the exact Jacobian
        (:meth:`residuals_and_exact_jacobian`, which the standard errors take) to the same Δ_RMS
        (experiments/bench_jacobian.py); central differences remain the standard errors'
        alternative to the exact one. The model
        evaluates each side as one stencil (``evaluate_perturbed``), reusing what a step does
        not change; points a step outside the bounds are fine, the formulas extend smoothly.
        """
        params = {k: v.unsqueeze(-1) for k, v in self._with_fixed(x).items()}        # (C, S, 1)
        plus = self.residuals_of(self.model.evaluate_perturbed(params, self.dirs, steps), 2)       # (C, S, 1 + P, K)
        h = torch.tensor([steps[n] for n in self.space.names], dtype=plus.dtype, device=plus.device)
        if central:
            minus = self.residuals_of(self.model.evaluate_perturbed(params, self.dirs,
                                                                  {k: -v for k, v in steps.items()}), 2)
            J = (plus[:, :, 1:] - minus[:, :, 1:]) / (2 * h[:, None])
        else:
            J = (plus[:, :, 1:] - plus[:, :, :1]) / h[:, None]
        return plus[:, :, 0], J.transpose(-1, -2)

    def residuals_and_exact_jacobian(self, x: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Residuals ``(C, S, K)`` at ``x`` and their exact Jacobian ``(C, S, K, P)`` in physical units
        (``space.names`` order), by forward-mode automatic differentiation.

        One batched pass with P slots per start, like the stencil's 1 + P points: slot j carries
        the parameters as dual numbers with tangent 1 on the j-th free one, so the tangents of
        the residuals (the "scale" normalization's closed-form k included) are the columns of J.
        Tied parameters follow their sources through the model's ``complete``.

        Raises:
            NoTangentsError: no tangent reached the residuals (a model that detaches its parameters).
        """
        names = self.space.names
        if not names:
            r = self.residuals(x)
            return r, r.new_zeros(r.shape + (0,))
        P = len(names)
        C, S = x[names[0]].shape
        eye = torch.eye(P, dtype=x[names[0]].dtype, device=x[names[0]].device)
        # inference mode (as under ``Trainer.predict``) turns forward-mode AD off: the tangents would be lost
        with torch.inference_mode(False), forward_ad.dual_level():
            # the slots ride on the starts' dim, (C, S·P), so per-curve angles (C, 1, K) broadcast as they do
            dual = {n: forward_ad.make_dual(x[n].repeat_interleave(P, -1), eye[j].repeat(C, S))
                    for j, n in enumerate(names)}
            pred = self.predict(dual).reshape(C, S, P, self.K)
            value, tangent = forward_ad.unpack_dual(self.residuals_of(pred, 2))
        if tangent is None:
            raise NoTangentsError(f"{type(self.model).__name__}: forward-mode AD carried no tangent from the "
                                  f"free parameters {list(names)} to the residuals (the model detaches them, or "
                                  f"computes outside torch)")
        return value[:, :, 0], tangent.transpose(-1, -2)

    def loss(self, x: dict[str, Tensor]) -> Tensor:
        r = self.residuals(x)
        return (r * r).sum(-1)
