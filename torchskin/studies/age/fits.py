"""Every model of the comparison fitted to a cohort's curves, one batched ``fit`` per model (conventions: Faces and age).

The thesis's chapter 5 set-up: ``scale`` normalization (its k_model, one free
positive scale per curve), s = s′, and the ranges of §5.2 — new model
s ∈ [0.01, 2], R–H s ∈ [0.01, 4], β ∈ [0.01, 1], a ∈ [0, 1], Oren–Nayar
σ ∈ [0°, 180°] — with n held. Each model declares its own ranges and held values
(:func:`~torchskin.models.study_policy`). The curves are a batch
``(subjects, regions, channels)``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch

from ...config import field_range
from ...fitting import FitResult, fit
from ...fitting.arguments import METHODS
from ...measurements import Measurements
from ...models import build_model, study_policy
from ...protocol import STUDY_MODELS


def study_settings(model: str, bounds: dict | None = None, fixed: dict | None = None) -> tuple[dict, dict]:
    """The fit ranges and held values :func:`fit_cohort` uses for registry model ``model``.

    Args:
        model: registry name.
        bounds: ``{parameter: (lo, hi)}`` replacing entries of the model's study ranges
            (:func:`~torchskin.models.study_policy`).
        fixed: ``{parameter: value}`` held instead of the model's study values (None: those);
            names the model lacks are ignored.

    Returns:
        ``(bounds, fixed)`` over the model's parameters, no parameter in both.

    Example:
        >>> study_settings("absorptive-exponential")
        ({'slope': (0.01, 2.0), 'beta': (0.01, 1.0), 'absorption': (0.0, 1.0)}, {'n': 1.37})
        >>> study_settings("oren-nayar", fixed={"n": 1.4})[1]
        {}
    """
    params = build_model(model).parameter_names()
    policy = study_policy(model)
    held = dict(policy.fixed) if fixed is None else {k: v for k, v in fixed.items() if k in params}
    ranges = {**policy.bounds, **(bounds or {})}
    return {k: v for k, v in ranges.items() if k in params and k not in held}, held


@dataclass(frozen=True)
class CohortFitOptions:
    """How :func:`fit_cohort` fits every model (also the age study's ``fit`` config section).

    Attributes:
        method: the :func:`torchskin.fitting.fit` method.
        fixed: ``{parameter: value}`` held in every model that has the parameter (e.g. ``{"n": 1.4}``);
            None (default): each model's study values (n = 1.37 in the layered models).
        tie_slopes: s = s′ in the layered models (the thesis's set-up).
        bounds: ``{model: {parameter: (lo, hi)}}`` replacing entries of each model's study ranges.
    """

    method: str = field(default="grid+gradient", metadata=field_range(choices=METHODS))
    fixed: Optional[dict] = None
    tie_slopes: bool = True
    bounds: dict = field(default_factory=dict)


@dataclass
class CohortFits:
    """One :class:`FitResult` per model, each with batch shape ``(subjects, regions, channels)``."""

    results: dict[str, FitResult]
    subjects: tuple[str, ...]
    regions: tuple[str, ...]
    channels: tuple[str, ...]
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def models(self) -> tuple[str, ...]:
        return tuple(self.results)

    def fitted_parameters(self, model: str) -> tuple[str, ...]:
        """The parameters the fit of ``model`` determined (held and fixed ones left out)."""
        return tuple(self.results[model].free)

    def values(self, model: str, parameter: str) -> np.ndarray:
        """``(subjects, regions, channels)`` float array; NaN where the fit's status is not ``ok``."""
        res = self.results[model]
        v = res.params[parameter].detach().cpu().double().numpy().copy()
        v[res.status != "ok"] = np.nan
        return v

    def median_delta_rms(self) -> dict[str, float]:
        """Each model's median Δ_RMS over its curves whose status is ``ok`` (NaN where none is)."""
        out = {}
        for model, res in self.results.items():
            d = res.delta_rms.detach().cpu().double().numpy()[res.status == "ok"]
            out[model] = float(np.median(d)) if d.size else float("nan")
        return out

    def records(self) -> list[dict]:
        """The rows of ``fits.csv``: ``subject, region, channel, model, delta_rms, status``, then every
        parameter and its ``<param>_stderr`` (blank for a model without it)."""
        names: list[str] = []
        for res in self.results.values():
            names += [n for n in res.params if n not in names]
        rows = []
        for model, res in self.results.items():
            arrays = {n: res.params[n].detach().cpu().double().numpy() for n in res.params}
            errors = {n: res.stderr[n].detach().cpu().double().numpy() for n in res.params}
            dr = res.delta_rms.detach().cpu().double().numpy()
            for s, r, c in np.ndindex(*res.batch_shape):
                row = {"subject": self.subjects[s], "region": self.regions[r], "channel": self.channels[c],
                       "model": model, "delta_rms": float(dr[s, r, c]), "status": str(res.status[s, r, c])}
                for n in names:
                    row[n] = float(arrays[n][s, r, c]) if n in arrays else ""
                    row[f"{n}_stderr"] = float(errors[n][s, r, c]) if n in errors else ""
                rows.append(row)
        return rows


def no_data_skips(fits: CohortFits, known=()) -> list[str]:
    """One line per (subject, region) with a curve some model's fit gave status ``no_data`` (no
    signal: too few valid points, zero, negative or constant radiance), naming its channels; the
    study leaves these curves out. ``known``: (subject, region) pairs already reported."""
    empty = np.zeros((len(fits.subjects), len(fits.regions), len(fits.channels)), bool)
    for res in fits.results.values():
        empty |= np.asarray(res.status) == "no_data"
    lines = []
    for s, r in zip(*np.nonzero(empty.any(-1))):
        if (fits.subjects[s], fits.regions[r]) in set(known):
            continue
        channels = ", ".join(c for c, e in zip(fits.channels, empty[s, r]) if e)
        lines.append(f"{fits.subjects[s]} ({fits.regions[r]}; {channels}): no signal in the curve "
                     "(fit status no_data), left out")
    return lines


def fit_cohort(measurements: Measurements, subjects, regions, channels, models=STUDY_MODELS,
               options: CohortFitOptions | None = None, *, progress: bool = False, dtype: torch.dtype = torch.float64,
               **fit_options) -> CohortFits:
    """Fit every model of ``models`` to all curves at once, in the thesis's chapter 5 set-up.

    Args:
        measurements: curves with batch shape ``(len(subjects), len(regions), len(channels))``.
        subjects, regions, channels: the names of the three batch axes.
        models: registry names; R–H models are fitted before the absorptive ones, whose fits
            also start from the R–H optimum with a = 0 (the absorptive model contains R–H).
        options: :class:`CohortFitOptions` (default: the thesis's set-up, each model's study ranges
            and held values).
        fit_options: passed to :func:`torchskin.fitting.fit` (``grid``, ``starts``, ``max_iter``…).

    Example:
        >>> import math
        >>> th = torch.deg2rad(torch.arange(1.0, 71.0, 4.0, dtype=torch.float64))
        >>> truth = build_model("rh-exponential", batch_shape=(2, 1, 1), slope=0.3, beta=0.6, dtype=torch.float64)
        >>> data = Measurements(th, th, torch.full_like(th, math.pi), truth(th, th, math.pi).detach() * 5)
        >>> fits = fit_cohort(data, ("a", "b"), ("forehead",), ("R",), models=("rh-exponential",))
        >>> round(float(fits.values("rh-exponential", "slope")[0, 0, 0]), 3)
        0.3
    """
    if not isinstance(measurements, Measurements):
        raise TypeError(f"measurements: expected Measurements, got {type(measurements).__name__}")
    subjects, regions, channels = tuple(subjects), tuple(regions), tuple(channels)
    shape = (len(subjects), len(regions), len(channels))
    if tuple(measurements.batch_shape) != shape:
        raise ValueError(f"measurements: expected batch shape (subjects, regions, channels) = {shape}, "
                         f"got {tuple(measurements.batch_shape)}")
    o = options or CohortFitOptions()
    settings = {name: study_settings(name, (o.bounds or {}).get(name), o.fixed) for name in models}
    results, seconds = {}, {}
    order = sorted(models, key=lambda m: study_policy(m).nested is not None)
    for name in order:
        t = time.perf_counter()
        b, f = settings[name]
        start = dict(fit_options)
        nested = study_policy(name).nested
        if nested in results:
            inner = results[nested].params
            start["init"] = {k: inner[k].clamp(*b[k]) if k in b else inner[k]
                             for k in ("slope", "beta", "n") if k not in f}
            start["init"]["absorption"] = 0.0
        kw = dict(normalization="scale", bounds=b, fixed=f, tie_slopes=o.tie_slopes, progress=progress, dtype=dtype)
        if measurements.shared_angles or o.method == "gradient":
            results[name] = fit(name, measurements, method=o.method, **kw, **start)
        else:
            results[name] = _fit_two_stage(name, measurements, o.method, kw, start)
        seconds[name] = time.perf_counter() - t
    return CohortFits({m: results[m] for m in models}, subjects, regions, channels, seconds)


def _shared(measurements: Measurements) -> Measurements:
    """The same curves with every curve's angles replaced by their median over the batch."""
    K = measurements.num_angles

    def median(t):
        if t.numel() <= K:                        # already one set of angles for every curve
            return t.reshape(-1)
        # a real copy: the median of a stride-0 (broadcast) view read uninitialized memory here
        return torch.broadcast_to(t, measurements.radiance.shape).reshape(-1, K).clone().median(0).values

    return Measurements(median(measurements.theta_i), median(measurements.theta_s), median(measurements.phi_s),
                        measurements.radiance, measurements.weight)


def _fit_two_stage(name: str, measurements: Measurements, method: str, kw: dict, options: dict) -> FitResult:
    """Curves with their own angles (a face's bin-mean θ differs per region): the grid stage runs on
    shared median angles, where the layered models' linear fast path applies (30× faster for the
    absorptive model), then Levenberg–Marquardt refines every curve at its own angles from there."""
    approx = fit(name, _shared(measurements), method=method, **kw, **options)
    init = {k: approx.params[k] for k in approx.free}
    refine = {k: v for k, v in options.items() if k in ("max_iter", "seed", "max_memory")}
    # four seeded starts beside it: β and a have shallow valleys, and one start alone often lands in a
    # worse one (on the default cohort four match the full grid)
    return fit(name, measurements, method="gradient", starts=4, init=init, **kw, **refine)
