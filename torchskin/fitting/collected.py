"""The per-curve outputs of :func:`~torchskin.fitting.fit`, collected chunk by chunk into a :class:`FitResult`."""
from __future__ import annotations

import numpy as np
import torch

from ..models.base import ScatteringModel
from .coverage import no_signal
from .metrics import chi2_per_dof, delta_rms, rmse
from .objective import Objective
from .result import FitResult
from .uncertainty import standard_errors


class Collected:
    """Per-curve outputs of the chunks, NaN until a chunk fills them."""

    def __init__(self, obj: Objective, P: int, model: ScatteringModel):
        self.obj, self.model = obj, model
        nan = dict(dtype=obj.dtype, device=obj.device)
        C, K = obj.C, obj.K
        self.values = torch.full((C, P), torch.nan, **nan)
        self.se = torch.full((C, P), torch.nan, **nan)
        self.cond = torch.full((C,), torch.nan, **nan)
        self.pred = torch.full((C, K), torch.nan, **nan)
        self.scale = torch.full((C,), torch.nan, **nan)
        self.fitted = torch.zeros(C, dtype=torch.bool, device=obj.device)
        self.stopped = torch.ones(C, dtype=torch.bool, device=obj.device)

    def store(self, part: slice, sub: Objective, values, found, stopped: bool) -> None:
        names = sub.space.names
        values = torch.where(found.unsqueeze(-1), values, torch.full_like(values, torch.nan))
        x = {n: values[:, j:j + 1] for j, n in enumerate(names)}
        with torch.no_grad():
            safe = {n: torch.nan_to_num(v, nan=(sub.space.bounds[n][0] + sub.space.bounds[n][1]) / 2)
                    for n, v in x.items()}
            pred = sub.fitted(safe)[:, 0]
            if sub.normalization == "scale" and names:
                raw = sub.predict(safe)[:, 0]
                self.scale[part] = pred.sum(-1) / raw.sum(-1).clamp_min(1e-300)
            if names:
                se, cond = standard_errors(sub, torch.where(found.unsqueeze(-1), values, torch.stack(
                    [safe[n][:, 0] for n in names], -1)))
            else:
                se, cond = values, torch.ones(sub.C, dtype=values.dtype, device=values.device)
        se = torch.where(found.unsqueeze(-1), se, torch.full_like(se, torch.nan))
        self.values[part], self.se[part], self.cond[part] = values, se, cond
        self.pred[part] = torch.where(found.unsqueeze(-1), pred, torch.full_like(pred, torch.nan))
        self.fitted[part] = found
        self.stopped[part] = stopped

    def _per_parameter(self, params: dict, free_vals: dict, empty, reached, nan) -> tuple[dict, dict]:
        """Each parameter's standard error and whether it rests on a bound (:meth:`SearchSpace.at_bound`),
        ``(*batch)``: a derived one follows its source; a fixed one has 0 (∞ when the normalization hides it)."""
        space, names, batch = self.obj.space, self.obj.space.names, self.model.batch_shape
        flags = space.at_bound(space.to_z(torch.stack([free_vals[n] for n in names], -1))) if names else None
        stderr, at_bound = {}, {}
        for k in params:
            source = self.model.tied().get(k, k)
            if source in names:
                j = names.index(source)
                stderr[k] = torch.where(empty, nan, self.se[:, j]).reshape(batch)
                at_bound[k] = flags[:, j].reshape(batch)
            else:
                held = torch.inf if source in space.unidentified else 0.0
                stderr[k] = torch.where(reached, torch.full_like(nan, held), nan).reshape(batch)
                at_bound[k] = torch.zeros_like(nan, dtype=torch.bool).reshape(batch)
        return stderr, at_bound

    def result(self, method: str, interrupted: bool) -> FitResult:
        obj, model = self.obj, self.model
        space, names, batch = obj.space, obj.space.names, model.batch_shape
        P = len(names)
        empty = no_signal(obj, P)
        fitted = self.fitted
        pred = torch.where(empty.unsqueeze(-1), torch.full_like(self.pred, torch.nan), self.pred)
        reached = fitted & ~self.stopped
        status = np.where(empty.cpu().numpy(), "no_data",
                          np.where(reached.cpu().numpy(), "ok", "interrupted"))
        positive = obj.valid & (obj.D > 0)
        dr = delta_rms(obj.D, pred, obj.valid)
        rm = rmse(obj.D, pred, obj.valid)
        chi = chi2_per_dof(obj.D, pred, P, obj.valid)
        r = torch.sqrt(obj.W) * (obj.D - pred)
        sse = torch.where(obj.valid, r * r, torch.zeros_like(r)).sum(-1)
        nan = torch.full_like(dr, torch.nan)
        dr, rm, chi, sse = (torch.where(fitted & ~empty, t, nan) for t in (dr, rm, chi, sse))

        def shaped(t):
            return t.reshape(batch)

        free_vals = {n: self.values[:, j] for j, n in enumerate(names)}
        for n in names:
            free_vals[n] = torch.where(empty, torch.full_like(free_vals[n], torch.nan), free_vals[n])
        fixed_vals = {k: v[:, 0] for k, v in obj.fixed.items()}
        params = model.complete({**fixed_vals, **free_vals})
        stderr, at_bound = self._per_parameter(params, free_vals, empty, fitted & ~empty, nan)
        params = {k: shaped(v) for k, v in params.items()}
        with torch.no_grad():
            # the model holds the fitted values, and its defaults for curves not reached
            model.set(**{n: torch.where(torch.isfinite(params[n]), params[n],
                                        torch.full_like(params[n], model.spec(n).default))
                         for n in model.free_names()})
        notes = [f"{n} only scales the radiance and cannot be fitted with {obj.normalization!r} normalization: "
                 f"held at {model.spec(n).default}" for n in space.unidentified]
        notes += model.identifiability_notes(obj.normalization)
        chi_points = positive.sum(-1)
        if bool((chi_points < obj.count).any()):
            notes.append("χ²/ν (eq 3.17) divides by the data: it uses only the points with data > 0 "
                         "(chi2_points); Δ_RMS, RMSE and the fit use every valid point (num_points)")
        scale = shaped(self.scale) if obj.normalization == "scale" and P else None
        return FitResult(model_name=model.registry_name, method=method, normalization=obj.normalization,
                         params=params, stderr=stderr, at_bound=at_bound, delta_rms=shaped(dr), rmse=shaped(rm),
                         chi2_dof=shaped(chi), sse=shaped(sse), num_points=shaped(obj.count),
                         chi2_points=shaped(chi_points), status=status.reshape(tuple(batch)), model=model,
                         prediction=pred.reshape(*batch, obj.K), data=obj.D.reshape(*batch, obj.K),
                         valid=obj.valid.reshape(*batch, obj.K), free=names, condition=shaped(self.cond),
                         scale=scale, bounds={n: tuple(space.bounds[n]) for n in names},
                         summaries={k: shaped(v) for k, v in model.summaries(params).items()},
                         notes=notes, interrupted=interrupted)
