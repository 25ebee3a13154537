"""What one trial of a sweep does, by kind: ``fit-recovery`` (the fitting engine on planted curves)
and ``joint`` (joint physics + age training, :mod:`torchskin.training`)."""
from __future__ import annotations

import math
import warnings
from typing import Callable

import torch

from ..config import check_fixed, check_keys, check_model_bounds, check_value, field_range
from ..fitting import SearchSpace, fit
from ..fitting.arguments import METHODS
from ..fitting.losses import MODES
from ..measurements import Measurements
from ..models.registry import available_models, build_model
from ..protocol import bin_centers
from .joint_config import check_joint


def fit_recovery(config: dict) -> dict:
    """Plant parameters in ``curves`` retro-reflection curves, add noise, fit, report the errors.

    Config keys: ``model``, ``normalization`` (``"scale"``), ``method`` (``"gradient"``),
    ``curves`` (64), ``bins`` (35 over 0–70°), ``noise`` (relative σ, 0.01), ``seed`` (0),
    ``bounds``/``fixed`` (as for :func:`torchskin.fitting.fit`).
    Metrics: median absolute error of every fitted parameter, mean Δ_RMS, fraction at a bound.
    """
    model, options, n, bins, noise = check_fit_recovery(config)
    g = torch.Generator().manual_seed(_count(config, "seed", 0, 0))
    space = _space(model, options)
    truth = build_model(model, batch_shape=(n,), dtype=torch.float64)
    planted = {}
    for name in space.names:
        lo, hi = space.bounds[name]
        planted[name] = lo + (0.2 + 0.6 * torch.rand(n, generator=g, dtype=torch.float64)) * (hi - lo)
    truth.set(**planted, **{k: v for k, v in space.fixed.items()})
    theta = bin_centers(bins)
    phi = torch.full_like(theta, math.pi)
    with torch.no_grad():
        y = truth(theta, theta, phi)
    y = y * (1 + noise * torch.randn(y.shape, generator=g, dtype=torch.float64))
    res = fit(model, Measurements(theta, theta, phi, y), **options)
    metrics = {f"{k}_abs_error": float((res.params[k] - v).abs().median()) for k, v in planted.items()}
    metrics["delta_rms"] = float(res.delta_rms.mean())
    metrics["at_bound"] = float(torch.stack([res.at_bound[k] for k in planted]).float().mean()) if planted else 0.0
    return metrics


def check_fit_recovery(config: dict) -> tuple[str, dict, int, int, float]:
    """The checked settings of a ``fit-recovery`` config: ``(model, options of`` :func:`~torchskin.fitting.fit`
    ``, curves, bins, noise)``; a one-line error for an unknown key or a bad value (run on every trial
    before the first)."""
    check_keys("fit-recovery", config, ("model", "normalization", "method", "curves", "bins", "noise", "seed",
                                        "bounds", "fixed", "max_iter"))
    model = config.get("model", "absorptive-exponential")
    for key, value, choices in (("model", model, available_models()), ("method", config.get("method", "gradient"),
                                METHODS), ("normalization", config.get("normalization", "scale"), MODES)):
        check_value(f"fit-recovery: {key}", value, str, field_range(choices=choices))
    check_model_bounds(model, dict(config.get("bounds") or {}), "fit-recovery: bounds")
    check_fixed(config.get("fixed"), [model], "fit-recovery: fixed")
    # one seeded start per curve: the model's defaults with "gradient"
    options = dict(normalization=config.get("normalization", "scale"), method=config.get("method", "gradient"),
                   bounds=dict(config.get("bounds") or {}) or None, fixed=dict(config.get("fixed") or {}) or None,
                   max_iter=_count(config, "max_iter", 50, 1), starts=1, random_starts=0, seed=0,
                   dtype=torch.float64)
    n, bins = _count(config, "curves", 64, 1), _count(config, "bins", 35, 2)
    noise = config.get("noise", 0.01)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not math.isfinite(noise) or noise < 0:
        raise ValueError(f"fit-recovery: noise: expected a finite relative σ ≥ 0, got {noise!r}")
    _count(config, "seed", 0, 0)
    _space(model, options)
    return model, options, n, bins, noise


def _space(model: str, options: dict) -> SearchSpace:
    """The fit's search space (refusing parameter names the model lacks and bounds outside its ranges)."""
    return SearchSpace.build(build_model(model), options["normalization"], options["bounds"], options["fixed"])


def _count(config: dict, key: str, default: int, minimum: int) -> int:
    value = config.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"fit-recovery: {key}: expected an integer ≥ {minimum}, got {value!r}")
    return value


def joint(config: dict) -> dict:
    """Train :class:`~torchskin.training.JointAgeModule` from a joint config (as the packaged joint.yaml)."""
    from ..training.run import fit_and_test

    return fit_and_test(config)


TRIALS: dict[str, Callable[[dict], dict]] = {"fit-recovery": fit_recovery, "joint": joint}
# each kind's check of a trial config, run on every trial before the first one runs
CHECKS: dict[str, Callable[[dict], object]] = {"fit-recovery": check_fit_recovery, "joint": check_joint}


def run_trial(kind: str, config: dict) -> dict:
    """The metrics (a flat dict of numbers) of one trial of ``kind``."""
    try:
        fn = TRIALS[kind]
    except KeyError:
        raise ValueError(f"trial: expected one of {sorted(TRIALS)}, got {kind!r}") from None
    # a Ctrl-C/SIGTERM stops the sweep: the fit's own "interrupted" warning is dropped then
    # (the command says so in one line), and passed on when the trial finishes
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        metrics = fn(config)
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return metrics
