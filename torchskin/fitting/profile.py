"""Profile-likelihood confidence intervals of a fit's parameters.

The standard errors of :func:`~torchskin.fitting.fit` come from the curvature of the loss at the
optimum (Gauss–Newton). Where the loss is far from quadratic over the range the noise moves a
parameter — β and the absorption of the layered models, whose valleys are long and curved — those
errors understate the spread of the estimates: on curves drawn from the absorptive model itself
with Gaussian noise, the planted values fall within ±1.96 stderr for only about 70 % of the curves.
The profile interval of a parameter holds it at each trial value, fits the others again, and keeps
the values whose loss rises by less than the noise explains: SSE(p) − SSE ≤ t² s², with s² = SSE/ν
and t Student's quantile at ν degrees of freedom (the points less the free parameters, and less the
scale of ``"scale"`` normalization). It follows the valley wherever it bends.

Each end is found by a secant on √Δχ², which is linear in the distance for a quadratic loss: it
starts at t × stderr, and every iteration is one batched :func:`~torchskin.fitting.fit` of all the
curves with the parameter held, started from the optimum. The profile need not rise monotonically
away from the optimum: for many face curves β has a second valley across the range, as deep as the
first to within the noise, and the other parameters move to their own second valley with it. A
scan of the held fits over each range (``scan`` values from the lower bound up, each started where
the one before ended) finds those. Every held fit whose loss is within the threshold is a point of
the confidence region, so each of its parameters widens that parameter's interval to the hull
(the profile of a parameter at that point's value is at most the point's loss).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..measurements import Measurements
from .api import fit
from .result import FitResult



@dataclass(frozen=True)
class Interval:
    """One parameter's confidence interval per curve: ``lower`` and ``upper`` shaped like the batch."""

    lower: Tensor
    upper: Tensor
    level: float

    def contains(self, value) -> Tensor:
        """Whether ``value`` (broadcastable to the batch) lies in the interval."""
        value = torch.as_tensor(value, dtype=self.lower.dtype, device=self.lower.device)
        return (value >= self.lower) & (value <= self.upper)


def student_quantile(level: float, dof: Tensor) -> Tensor:
    """Student's t quantile of two-sided ``level`` at ``dof`` degrees of freedom (a tensor like ``dof``)."""
    from scipy import stats

    q = stats.t.ppf(0.5 + level / 2, np.maximum(dof.detach().cpu().double().numpy(), 1.0))
    return torch.as_tensor(q, dtype=torch.float64).to(device=dof.device)


def profile_intervals(model: str, data: Measurements, result: FitResult, *, fixed: dict | None = None,
                      parameters=None, level: float = 0.95, iterations: int = 3, scan: int = 11,
                      tie_slopes: bool = True, max_iter: int = 30) -> dict[str, Interval]:
    """Profile-likelihood intervals ``{parameter: Interval}`` of ``result``, a fit of registry ``model`` to ``data``.

    Args:
        model: the registry name ``result`` was fitted with.
        data: the curves ``result`` was fitted to (batch shape ``result.batch_shape``).
        result: the fit; its normalization, parameters, standard errors, SSE and fit ranges are read.
        fixed, tie_slopes: the fit's held values and slope tie.
        parameters: the free parameters to profile (default: all of ``result.free``); the others
            are still refitted in every held fit, and only these are returned.
        level: the intervals' confidence level, in (0, 1).
        iterations: secant steps per end (each one batched fit of every curve).
        scan: values across each profiled parameter's range at which the profile is also
            evaluated (one batched fit each); 0 leaves the scan out.
        max_iter: Levenberg–Marquardt iterations of each held fit.

    An end stops at a bound where the loss at the bound rises by less than the level's
    threshold; curves whose fit status is not ``"ok"`` get NaN ends.

    Example:
        >>> from torchskin.fitting import fit
        >>> from torchskin.measurements import Measurements
        >>> from torchskin.models import build_model
        >>> th = torch.deg2rad(torch.arange(1.0, 71.0, 2.0, dtype=torch.float64))
        >>> truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
        >>> y = truth(th, th, torch.zeros_like(th)).detach()
        >>> y = y * (1 + 0.01 * torch.randn(th.shape, generator=torch.Generator().manual_seed(0), dtype=y.dtype))
        >>> data = Measurements(th, th, torch.zeros_like(th), y)
        >>> res = fit("oren-nayar", data, normalization="scale", bounds={"roughness": (0.0, 1.5)})
        >>> iv = profile_intervals("oren-nayar", data, res)["roughness"]
        >>> bool(iv.lower < res.params["roughness"] < iv.upper)
        True
    """
    parameters = _check(result, data, parameters, level, iterations, scan)
    profile = _Profile(model, data, result, result.bounds, level,
                       dict(normalization=result.normalization, fixed=dict(fixed or {}), tie_slopes=tie_slopes,
                            max_iter=max_iter, dtype=result.sse.dtype))
    for p in parameters:
        for sign in (-1.0, 1.0):
            profile.secant(p, sign, iterations)
        if scan:
            profile.scan(p, scan)
    ok = torch.as_tensor(np.asarray(result.status) == "ok", device=result.sse.device)
    nan = torch.full_like(result.sse, torch.nan)
    return {p: Interval(torch.where(ok, profile.lower[p], nan), torch.where(ok, profile.upper[p], nan), level)
            for p in parameters}


def _check(result: FitResult, data: Measurements, parameters, level, iterations, scan) -> tuple[str, ...]:
    if not 0 < level < 1:
        raise ValueError(f"level: expected a confidence level in (0, 1), got {level!r}")
    if not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations: expected an integer ≥ 1, got {iterations!r}")
    if not isinstance(scan, int) or scan < 0 or scan == 1:
        raise ValueError(f"scan: expected 0 or an integer ≥ 2, got {scan!r}")
    names = tuple(result.free)
    parameters = names if parameters is None else tuple(parameters)
    unknown = [p for p in parameters if p not in names]
    if unknown:
        raise ValueError(f"parameters: {unknown} are not free parameters of the fit (free: {list(names)})")
    if tuple(data.batch_shape) != tuple(result.batch_shape):
        raise ValueError(f"data: batch shape {tuple(data.batch_shape)} is not the fit's {tuple(result.batch_shape)}")
    return parameters


class _Profile:
    """The held fits of one result, and the hull of the confidence region they have found so far."""

    def __init__(self, model, data, result, bounds, level, settings):
        self.model, self.data, self.result, self.bounds, self.settings = model, data, result, bounds, settings
        dof = result.num_points - len(result.free) - (1 if result.normalization == "scale" else 0)
        self.s2 = result.sse.double() / dof.clamp_min(1).double()
        self.q = student_quantile(level, dof)
        self.best = {k: result.params[k].detach() for k in result.free}
        self.lower = {k: v.double().clone() for k, v in self.best.items()}
        self.upper = {k: v.double().clone() for k, v in self.best.items()}

    def held(self, p: str, value: Tensor, init: dict) -> tuple[Tensor, dict]:
        """Δχ² of the fit with ``p`` held at ``value`` (per curve) from ``init``, and its parameters; every
        parameter of a fit within the threshold widens the hull."""
        others = {k: self.bounds[k] for k in self.result.free if k != p}
        fixed = {**self.settings["fixed"], p: value.to(self.result.sse.dtype)}
        res = fit(self.model, self.data, method="gradient", starts=1, bounds=others, init=init,
                  **{**self.settings, "fixed": fixed})
        chi = (res.sse.double() - self.result.sse.double()) / self.s2
        within = chi <= self.q * self.q
        params = {k: (value if k == p else res.params[k]).detach() for k in self.result.free}
        for k, v in params.items():
            v = v.double()
            self.lower[k] = torch.where(within, torch.minimum(self.lower[k], v), self.lower[k])
            self.upper[k] = torch.where(within, torch.maximum(self.upper[k], v), self.upper[k])
        return chi, params

    def secant(self, p: str, sign: float, iterations: int) -> None:
        """One end (``sign`` −1: lower, +1: upper) of ``p``'s interval by the secant on √Δχ²."""
        lo, hi = self.bounds[p]
        hat, se = self.result.params[p].double(), self.result.stderr[p].double()
        others = {k: v for k, v in self.best.items() if k != p}
        # where the curvature says nothing (an infinite or NaN error), the first try is the bound
        delta = torch.where(torch.isfinite(se) & (se > 0), self.q * se, torch.full_like(hat, hi - lo))
        for _ in range(iterations):
            target = torch.nan_to_num(hat + sign * delta, nan=(lo + hi) / 2).clamp(lo, hi)
            chi, _ = self.held(p, target, others)
            distance = (target - hat).abs()
            end = (hat + sign * distance * self.q / chi.clamp_min(1e-12).sqrt()).clamp(lo, hi)
            # the secant's estimate of the end, where the last try was outside the threshold
            outside = chi > self.q * self.q
            edge = self.lower if sign < 0 else self.upper
            pick = torch.minimum if sign < 0 else torch.maximum
            edge[p] = torch.where(outside, pick(edge[p], end), edge[p])
            delta = distance * self.q / chi.clamp_min(1e-12).sqrt()

    def scan(self, p: str, points: int) -> None:
        """The held fits at ``points`` values across ``p``'s range, from its lower bound up, each started
        where the one before ended (a second valley of the profile is reached by continuation)."""
        lo, hi = self.bounds[p]
        previous = {k: v for k, v in self.best.items() if k != p}
        for value in torch.linspace(lo, hi, points, dtype=torch.float64).tolist():
            _, reached = self.held(p, torch.full_like(self.result.params[p], value), previous)
            previous = {k: v for k, v in reached.items() if k != p}
