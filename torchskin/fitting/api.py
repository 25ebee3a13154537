"""``fit``: inverse rendering of a batch of radiance curves (SPEC §5)."""
from __future__ import annotations


import numpy as np
import torch

from ..models.base import ScatteringModel
from ..models.registry import build_model
from ..models.ragheb_hancock import RaghebHancock
from .gradient import levenberg_marquardt, to_x, to_z
from .grid import grid_search
from ..measurements import Measurements
from .metrics import chi2_per_dof, delta_rms, rmse
from .objective import Objective
from .result import FitResult
from .space import COARSE_GRID, THESIS_GRID, SearchSpace
from .uncertainty import standard_errors

METHODS = ("grid", "gradient", "grid+gradient")


def _build(model, batch_shape, tie_slopes: bool, dtype, device) -> ScatteringModel:
    if isinstance(model, ScatteringModel):
        name = model.registry_name
        tie_slopes = getattr(model, "tie_slopes", tie_slopes)
    elif isinstance(model, str):
        name = model
    else:
        raise TypeError(f"model: expected a registry name or a ScatteringModel, got {type(model).__name__}")
    probe = build_model(name)
    kwargs = {"tie_slopes": tie_slopes} if isinstance(probe, RaghebHancock) else {}
    return build_model(name, batch_shape=batch_shape, dtype=dtype, device=device, **kwargs)


def fit(model, data: Measurements, normalization: str = "max", method: str = "grid+gradient", *,
        bounds: dict | None = None, fixed: dict | None = None, grid: dict | None = None, starts: int = 4, random_starts: int = 2, init: dict | None = None,
        max_iter: int = 30, max_memory: float = 256e6, seed: int = 0, tie_slopes: bool = True,
        progress: bool = False, dtype: torch.dtype = torch.float64) -> FitResult:
    """Fit ``model`` to every curve of ``data`` at once.

    Args:
        model: registry name (``"absorptive-exponential"``…) or a model instance
            (its configuration is used; a new model of the data's batch shape is fitted).
        data: :class:`Measurements`, radiance ``(*batch, K)``.
        normalization: ``"max"`` (each curve and prediction over its own max, thesis ch. 3),
            ``"scale"`` (a free positive scale per curve in closed form, ch. 5) or ``"none"``.
        method: ``"grid"`` (exhaustive, default the thesis's grid), ``"gradient"``
            (multi-start Levenberg–Marquardt from seeded random starts) or
            ``"grid+gradient"`` (LM from the best points of a grid, default coarse; the
            LM only accepts improving steps, so it is never worse than the grid).
        bounds: fit ranges per parameter (default: the thesis's ch. 3 ranges).
        fixed: values held fixed (floats or tensors broadcastable to the batch).
        grid: points per parameter axis.
        starts: starts per curve for the gradient stage (the best grid points, or random for "gradient").
        random_starts: extra seeded random starts per curve for "grid+gradient".
        init: one more start per curve for the gradient stages, as physical values
            (floats or tensors broadcastable to the batch; missing free parameters take
            their defaults) — e.g. an R–H fit with absorption 0 to seed the absorptive model.
        max_memory: bytes per grid chunk.

    Returns:
        :class:`FitResult` with parameters, standard errors, bound flags, Δ_RMS, RMSE, χ²/ν.

    Example:
        >>> ti = torch.linspace(0.1, 1.2, 30); ts = torch.linspace(1.2, 0.1, 30); ps = torch.zeros(30)
        >>> truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
        >>> data = Measurements(ti, ts, ps, truth(ti, ts, ps).detach())
        >>> res = fit("oren-nayar", data, normalization="none")
        >>> round(float(res.params["roughness"]), 4), round(float(res.params["albedo"]), 4)
        (0.4, 0.6)
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if not isinstance(data, Measurements):
        raise TypeError(f"data: expected Measurements, got {type(data).__name__}")
    if starts < 1:
        raise ValueError(f"starts: expected at least 1, got {starts}")
    device = data.radiance.device
    batch = data.batch_shape
    fitted_model = _build(model, batch, tie_slopes, dtype, device)
    space = SearchSpace.build(fitted_model, normalization, bounds, fixed, like=data.radiance.to(dtype))
    obj = Objective(fitted_model, data, space, normalization, dtype)
    names, P = space.names, len(space.names)
    interrupted = False

    if P == 0:
        values = torch.zeros((obj.C, 0), dtype=dtype, device=device)
    elif method == "gradient":
        g = torch.Generator(device="cpu").manual_seed(seed)
        z0 = torch.rand((obj.C, starts, P), generator=g, dtype=dtype)
        defaults = torch.tensor([fitted_model.spec(n).default for n in names], dtype=dtype)
        z0[:, 0] = to_z(obj, defaults)
        if init is not None:
            z0 = torch.cat([z0, _init_start(obj, fitted_model, init).cpu()], 1)
        z, sse, interrupted = levenberg_marquardt(obj, z0.to(device), max_iter=max_iter, progress=progress)
        values = _best(obj, z, sse)
    else:
        axes = space.grid_axes(grid, THESIS_GRID if method == "grid" else COARSE_GRID, dtype, device)
        keep = 1 if method == "grid" else starts
        top, interrupted = grid_search(obj, axes, keep=keep, max_memory=max_memory, progress=progress)
        if method == "grid":
            values = top.values[:, 0]
        else:
            z0 = to_z(obj, top.values)
            if random_starts:
                # seeded random starts beside the grid's best: the max-normalized loss has
                # kinks (where the prediction's argmax moves) that can fence off a basin
                g = torch.Generator(device="cpu").manual_seed(seed)
                extra = torch.rand((obj.C, random_starts, P), generator=g, dtype=dtype).to(device)
                z0 = torch.cat([z0, extra], 1)
            if init is not None:
                z0 = torch.cat([z0, _init_start(obj, fitted_model, init)], 1)
            z, sse, stopped = levenberg_marquardt(obj, z0, max_iter=max_iter, progress=progress)
            interrupted |= stopped
            values = _best(obj, z, sse)
    return _result(fitted_model, obj, values, method, interrupted)


def _init_start(obj: Objective, model: ScatteringModel, init: dict) -> torch.Tensor:
    unknown = set(init) - set(obj.space.names) - set(obj.space.fixed) - set(model.tied())
    if unknown:
        raise KeyError(f"init: {sorted(unknown)} are not parameters of {model.registry_name}")
    batch = model.batch_shape
    cols = []
    for n in obj.space.names:
        v = torch.as_tensor(init.get(n, model.spec(n).default), dtype=obj.dtype, device=obj.device)
        try:
            cols.append(torch.broadcast_to(v, batch).reshape(obj.C))
        except RuntimeError as exc:
            raise ValueError(f"init[{n!r}]: shape {tuple(v.shape)} does not broadcast to {tuple(batch)}") from exc
    return to_z(obj, torch.stack(cols, -1)).unsqueeze(1)


def _best(obj: Objective, z: torch.Tensor, sse: torch.Tensor) -> torch.Tensor:
    idx = torch.nan_to_num(sse, nan=torch.inf).argmin(1)
    best = z[torch.arange(z.shape[0], device=z.device), idx]
    x = to_x(obj, best)
    return torch.stack([x[n] for n in obj.space.names], -1)


def _result(model: ScatteringModel, obj: Objective, values: torch.Tensor, method: str,
            interrupted: bool) -> FitResult:
    space, names, batch = obj.space, obj.space.names, model.batch_shape
    x = {n: values[:, j:j + 1] for j, n in enumerate(names)}
    with torch.no_grad():
        pred = obj.fitted(x)[:, 0]
    P = len(names)
    too_few = obj.count < P + 1
    status = np.where(too_few.cpu().numpy(), "too_few_points", "interrupted" if interrupted else "ok")
    dr = delta_rms(obj.D, pred, obj.valid)
    rm = rmse(obj.D, pred, obj.valid)
    chi = chi2_per_dof(obj.D, pred, P, obj.valid)
    r = torch.sqrt(obj.W) * (obj.D - pred)
    sse = (r * r).sum(-1)
    if P:
        se, cond = standard_errors(obj, values)
    else:
        se, cond = values, torch.ones(obj.C, dtype=values.dtype, device=values.device)
    inf = torch.full_like(dr, torch.inf)
    dr, rm, chi, sse = (torch.where(too_few, inf, t) for t in (dr, rm, chi, sse))

    def shaped(t):
        return t.reshape(batch)

    free_vals = {n: values[:, j] for j, n in enumerate(names)}
    for n in names:
        free_vals[n] = torch.where(too_few, torch.full_like(free_vals[n], model.spec(n).default), free_vals[n])
    fixed_vals = {k: v[:, 0] for k, v in obj.fixed.items()}
    params = model.complete({**fixed_vals, **free_vals})
    stderr, at_bound = {}, {}
    for k in params:
        source = model.tied().get(k, k)
        if source in names:
            j = names.index(source)
            lo, hi = space.bounds[source]
            tol = 1e-6 * (hi - lo)
            stderr[k] = shaped(torch.where(too_few, inf, se[:, j]))
            v = params[k]
            at_bound[k] = shaped((v <= lo + tol) | (v >= hi - tol))
        else:
            unidentified = source in space.unidentified
            stderr[k] = shaped(torch.full_like(dr, torch.inf if unidentified else 0.0))
            at_bound[k] = shaped(torch.zeros_like(dr, dtype=torch.bool))
    params = {k: shaped(v) for k, v in params.items()}
    with torch.no_grad():
        model.set(**{n: params[n] for n in model.free_names()})
    notes = [f"{n} only scales the radiance and cannot be fitted with {obj.normalization!r} normalization: "
             f"held at {model.spec(n).default}" for n in space.unidentified]
    notes += model.identifiability_notes(obj.normalization)
    scale = None
    if obj.normalization == "scale" and P:
        raw = obj.predict(x)[:, 0]
        scale = shaped((pred.sum(-1) / raw.sum(-1).clamp_min(1e-300)))
    return FitResult(model_name=model.registry_name, method=method, normalization=obj.normalization,
                     params=params, stderr=stderr, at_bound=at_bound, delta_rms=shaped(dr), rmse=shaped(rm),
                     chi2_dof=shaped(chi), sse=shaped(sse), num_points=shaped(obj.count),
                     status=status.reshape(tuple(batch)), model=model,
                     prediction=pred.reshape(*batch, obj.K), data=obj.D.reshape(*batch, obj.K),
                     valid=obj.valid.reshape(*batch, obj.K), free=names, condition=shaped(cond),
                     scale=scale, derived={k: shaped(v) for k, v in model.summaries(params).items()},
                     notes=notes, interrupted=interrupted)
