"""``fit``: inverse rendering of a batch of radiance curves (conventions: Fit metrics)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import torch
from tqdm.auto import tqdm

from ..measurements import Measurements
from ..models.base import ScatteringModel
from ..models.registry import build_model
from .arguments import DTYPES, METHODS, check_bounds, check_choice, check_count, check_seed
from .grid import grid_search, shared_fixed
from .levenberg_marquardt import levenberg_marquardt, polish
from .collected import Collected
from .objective import Objective
from .result import FitResult
from .space import COARSE_GRID, THESIS_GRID, SearchSpace

ON_INTERRUPT = ("raise", "return")
# bytes held per (curve, start, stencil point, measurement) by the LM and the standard errors:
# the layered model's intermediates, measured on the absorptive model (see experiments/bench_fit.py)
_WORK_PER_VALUE = 40
POOL = 4   # "grid+gradient" picks its starts among the POOL × starts best grid points (see _diverse)


def _build(model, batch_shape, tie_slopes: bool, dtype, device) -> ScatteringModel:
    if isinstance(model, ScatteringModel):
        # the instance's options (correlation, tied slopes, bound map…); its bounds and frozen
        # elements are read by fit itself
        config = {k: v for k, v in model.config().items() if k not in ("batch_shape", "bounds", "frozen")}
        return build_model(batch_shape=batch_shape, dtype=dtype, device=device, **config)
    if isinstance(model, str):
        name = model
    else:
        raise TypeError(f"model: expected a registry name or a ScatteringModel, got {type(model).__name__}")
    # tied slopes are the layered models' default; only untying is an option to pass on
    config = {} if tie_slopes else {"tie_slopes": False}
    try:
        return build_model(name, batch_shape=batch_shape, dtype=dtype, device=device, **config)
    except (KeyError, TypeError) as exc:
        if config and "tie_slopes" in str(exc):
            raise ValueError(f"tie_slopes: {name} has no slopes to untie") from None
        raise


def _check_arguments(method, data, starts, random_starts, max_iter, max_memory, dtype, seed, bounds, on_interrupt):
    check_choice("method", method, METHODS)
    check_choice("on_interrupt", on_interrupt, ON_INTERRUPT)
    if not isinstance(data, Measurements):
        raise TypeError(f"data: expected Measurements, got {type(data).__name__}")
    if dtype not in DTYPES:
        raise TypeError(f"dtype: expected torch.float32 or torch.float64, got {dtype}")
    for name, value, least in (("starts", starts, 1), ("random_starts", random_starts, 0), ("max_iter", max_iter, 1)):
        check_count(name, value, least)
    check_seed(seed)
    check_bounds(bounds)
    if not max_memory > 0:
        raise ValueError(f"max_memory: expected a positive number of bytes, got {max_memory!r}")


def fit(model, data: Measurements, normalization: str = "max", method: str = "grid+gradient", *,
        bounds: dict | None = None, fixed: dict | None = None, grid: dict | None = None, starts: int = 6,
        random_starts: int = 2, init: dict | None = None, max_iter: int = 30, max_memory: float = 256e6,
        seed: int = 0, tie_slopes: bool = True, progress: bool = False,
        dtype: torch.dtype = torch.float64, on_interrupt: str = "raise") -> FitResult:
    """Fit ``model`` to every curve of ``data``, in chunks of curves that fit ``max_memory``.

    Args:
        model: registry name (``"absorptive-exponential"``…) or a model instance: a new
            model of the data's batch shape and the instance's ``config()`` is fitted, within
            the instance's narrowed ``fit_bounds()`` (the default for ``bounds``), holding its
            ``frozen()`` elements at their current values.
        data: :class:`Measurements`, radiance ``(*batch, K)``; every finite point
            with non-zero weight is fitted, zero and negative radiance included.
        normalization: ``"max"`` (each curve and prediction over its own max, thesis ch. 3),
            ``"scale"`` (a free positive scale per curve in closed form, ch. 5) or ``"none"``
            (see :mod:`torchskin.fitting.losses`).
        method: ``"grid"`` (exhaustive, default the thesis's grid), ``"gradient"`` (multi-start
            bounded Levenberg–Marquardt with finite-difference Jacobians, from seeded random starts)
            or ``"grid+gradient"`` (the LM from the best points of a grid, default coarse; the LM
            only accepts improving steps, so it is never worse than the grid).
        bounds: fit ranges per parameter (default: the thesis's ch. 3 ranges).
        fixed: values held fixed (finite floats or tensors broadcastable to the batch).
        grid: points per parameter axis.
        starts: starts per curve for the gradient stage (the best grid points, or random for "gradient").
        random_starts: extra seeded random starts per curve for "grid+gradient".
        init: one more start per curve for the gradient stages, as physical values
            (floats or tensors broadcastable to the batch; missing free parameters take
            their defaults) — e.g. an R–H fit with absorption 0 to seed the absorptive model.
        max_iter: LM iterations at most.
        max_memory: bytes of working memory for the whole fit (grid, LM, standard errors), beyond the
            data and the result; the curves are fitted in chunks that fit it, as they fit in one piece.
        progress: show progress bars (tqdm).
        dtype: ``torch.float32`` or ``torch.float64``.
        on_interrupt: what a Ctrl-C (``KeyboardInterrupt``) does: ``"raise"`` (default) passes
            it on; ``"return"`` returns the partial result, the curves not reached with
            status ``"interrupted"`` and NaN parameters and metrics.

    Returns:
        :class:`FitResult` with parameters, standard errors, bound flags, Δ_RMS, RMSE, χ²/ν.
        Curves without signal (:func:`~torchskin.fitting.coverage.no_signal`: too few valid
        points, no positive value, or a constant curve) get status ``"no_data"`` and NaN
        free parameters, standard errors and metrics (never placeholder values).

    Example:
        >>> ti = torch.linspace(0.1, 1.2, 30); ts = torch.linspace(1.2, 0.1, 30); ps = torch.zeros(30)
        >>> truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
        >>> data = Measurements(ti, ts, ps, truth(ti, ts, ps).detach())
        >>> res = fit("oren-nayar", data, normalization="none")
        >>> round(float(res.params["roughness"]), 4), round(float(res.params["albedo"]), 4)
        (0.4, 0.6)
    """
    _check_arguments(method, data, starts, random_starts, max_iter, max_memory, dtype, seed, bounds, on_interrupt)
    obj, fitted_model, frozen = _objective(model, data, normalization, bounds, fixed, tie_slopes, dtype)
    held_values = _hold_frozen(obj, frozen)
    z0 = _extra_starts(obj, fitted_model, method, starts, random_starts, init, held_values, seed)
    stages = _Stages(method, _grid_axes(obj, method, grid), 1 if method == "grid" else starts, z0, max_iter,
                     max_memory, progress, held_values)
    out = Collected(obj, len(obj.space.names), fitted_model)
    return out.result(method, _fit_in_chunks(obj, out, stages, on_interrupt))


def _objective(model, data: Measurements, normalization: str, bounds, fixed, tie_slopes: bool, dtype):
    """The fit's :class:`Objective`, the model it fits (of the data's batch shape), and the partly frozen
    elements of a model instance (:func:`_instance_settings`)."""
    device, batch = data.radiance.device, data.batch_shape
    fitted_model = _build(model, batch, tie_slopes, dtype, device)
    bounds, fixed, frozen = _instance_settings(model, batch, bounds, fixed, dtype, device)
    space = SearchSpace.build(fitted_model, normalization, bounds, fixed, like=data.radiance.to(dtype))
    _check_fixed_shapes(space, batch)
    return Objective(fitted_model, data, space, normalization, dtype), fitted_model, frozen


def _grid_axes(obj: Objective, method: str, grid) -> dict:
    """The grid's axes (none for ``"gradient"`` or without free parameters)."""
    if method == "gradient" or not obj.space.names:
        return {}
    if obj.shared:
        shared_fixed(obj)                                   # refuse per-curve fixed values up front
    return obj.space.grid_axes(grid, THESIS_GRID if method == "grid" else COARSE_GRID, obj.dtype, obj.device)


@dataclass
class _Stages:
    """How each chunk of curves is fitted: the method, the grid's ``axes``, the grid points kept as starts,
    the other starts ``z0`` ``(C, N, P)``, the LM's cap, the memory, whether to show progress, and the
    unit-box values ``(C, P)`` of the held elements (or None)."""

    method: str
    axes: dict
    keep: int
    z0: torch.Tensor
    max_iter: int
    max_memory: float
    progress: bool
    held_values: torch.Tensor | None

    def chunk(self, obj: Objective) -> int:
        """Curves per chunk that fit :attr:`max_memory`."""
        P = len(obj.space.names)
        n_starts = self.z0.shape[1] + (self.keep if self.axes and self.method != "grid" else 0)
        per_curve = _WORK_PER_VALUE * obj.D.element_size() * obj.K * max(1, n_starts * (1 + P), 2 * P + 1)
        return max(1, int(self.max_memory // per_curve))

    def part(self, part: slice, *, progress: bool) -> "_Stages":
        """These stages for the curves ``part``."""
        held = None if self.held_values is None else self.held_values[part]
        return replace(self, z0=self.z0[part], progress=progress, held_values=held)


def _check_fixed_shapes(space: SearchSpace, batch) -> None:
    for k, v in space.fixed.items():
        if not _broadcasts(v.shape, batch) or torch.broadcast_shapes(v.shape, batch) != batch:
            raise ValueError(f"fixed[{k!r}]: shape {tuple(v.shape)} does not broadcast to the data's batch shape "
                             f"{tuple(batch)}")


def _extra_starts(obj: Objective, model: ScatteringModel, method: str, starts: int, random_starts: int, init,
                  held_values, seed: int) -> torch.Tensor:
    """The starts ``(C, N, P)`` in the unit box that do not come from the grid: seeded random ones
    (the model's defaults first for ``"gradient"``), then ``init``; held elements at their values.

    They are drawn here for all curves at once, so that a chunk's curves get the same starts as in one piece.
    """
    P = len(obj.space.names)
    gradient = method == "gradient" and P > 0
    count = starts if gradient else random_starts if method == "grid+gradient" and P else 0
    z0 = obj.space.seeded_starts(model, obj.C, count, seed, defaults_first=gradient, dtype=obj.dtype).to(obj.device)
    if init is not None and method != "grid":
        z0 = torch.cat([z0, _init_start(obj, model, init)], 1)
    if held_values is not None and z0.shape[1]:
        z0 = torch.where(obj.held.unsqueeze(1), held_values.unsqueeze(1), z0)
    return z0


def _fit_in_chunks(obj: Objective, out: "Collected", stages: _Stages, on_interrupt: str) -> bool:
    """Fit the curves a chunk at a time into ``out``; whether the fit was interrupted (Ctrl-C), which
    is raised again with ``on_interrupt="raise"``."""
    with warnings.catch_warnings():
        if on_interrupt == "raise":
            # the stages' own "interrupted" warnings describe a partial result that is not returned
            warnings.filterwarnings("ignore", message=".*interrupted")
        interrupted = _chunks(obj, out, stages)
    if interrupted and on_interrupt == "raise":
        raise KeyboardInterrupt
    return interrupted


def _chunks(obj: Objective, out: "Collected", stages: _Stages) -> bool:
    """:func:`_fit_in_chunks` without the interrupt policy."""
    chunk = stages.chunk(obj)
    many = obj.C > chunk
    try:
        with tqdm(total=obj.C, disable=not (stages.progress and many), desc="fit", unit="curve",
                  leave=False) as bar:
            for start in range(0, obj.C, chunk):
                part = slice(start, min(obj.C, start + chunk))
                sub = obj.subset(part)
                values, found, stopped = _fit_chunk(sub, stages.part(part, progress=stages.progress and not many))
                out.store(part, sub, values, found, stopped)
                bar.update(sub.C)
                if stopped:
                    return True
    except KeyboardInterrupt:
        warnings.warn("fit interrupted: the curves not reached are marked 'interrupted'", stacklevel=4)
        return True
    return False


def _broadcasts(shape, batch) -> bool:
    try:
        torch.broadcast_shapes(shape, batch)
        return True
    except RuntimeError:
        return False


def _instance_settings(model, batch, bounds, fixed, dtype, device):
    """A model instance's narrowed bounds (defaults for ``bounds``) and frozen elements.

    Parameters frozen in every element become ``fixed`` at their current values
    (unless ``fixed`` names them); the partly frozen are returned as masks, held
    per curve by the fit.
    """
    if not isinstance(model, ScatteringModel):
        return bounds, fixed, {}
    own = {k: b for k, b in model.fit_bounds().items() if b != (model.spec(k).lower, model.spec(k).upper)}
    bounds = {**own, **(bounds or {})}
    fixed = dict(fixed or {})
    values = {k: v.detach().to(dtype=dtype, device=device) for k, v in model.physical().items()}
    partly = {}
    for name, mask in model.frozen().items():
        if not bool(mask.any()) or name in fixed:
            continue
        try:
            mask = torch.broadcast_to(mask.to(device), batch)
            value = torch.broadcast_to(values[name], batch)
        except RuntimeError:
            raise ValueError(f"model: frozen {name!r} has batch shape {tuple(mask.shape)}, which does not "
                             f"broadcast to the data's {tuple(batch)}") from None
        if bool(mask.all()):
            fixed[name] = value
        else:
            partly[name] = (mask, value)
    return bounds, fixed, partly


def _hold_frozen(obj: Objective, frozen: dict):
    """Mark the partly frozen elements held in ``obj``; their values in the unit box ``(C, P)`` (or None)."""
    if not frozen:
        return None
    names = obj.space.names
    z = torch.zeros((obj.C, len(names)), dtype=obj.dtype, device=obj.device)
    for name, (mask, value) in frozen.items():
        if name not in names:
            continue
        j = names.index(name)
        lo, hi = obj.space.bounds[name]
        v = value.reshape(obj.C)
        m = mask.reshape(obj.C)
        if bool(((v < lo) | (v > hi))[m].any()):
            raise ValueError(f"model: frozen {name} values lie outside the fit bounds ({lo}, {hi}); "
                             f"pass wider bounds={{{name!r}: ...}}")
        obj.held[:, j] = m
        z[:, j] = (v - lo) / (hi - lo)
    return z


def _fit_chunk(obj: Objective, stages: _Stages):
    """Fit the curves of ``obj``; returns physical values ``(C, P)``, which curves were reached, interrupted."""
    P = len(obj.space.names)
    if P == 0:
        return torch.zeros((obj.C, 0), dtype=obj.dtype, device=obj.device), \
            torch.ones(obj.C, dtype=torch.bool, device=obj.device), False
    found = torch.ones(obj.C, dtype=torch.bool, device=obj.device)
    interrupted, held_values, keep = False, stages.held_values, stages.keep
    if stages.method == "gradient":
        z0 = stages.z0
    else:
        pool = keep if stages.method == "grid" else keep * POOL
        top, interrupted = grid_search(obj, stages.axes, keep=pool, max_memory=stages.max_memory,
                                       progress=stages.progress)
        found = top.found
        if stages.method == "grid" or interrupted:
            values = top.values[:, 0]
            if held_values is not None:
                values = torch.where(obj.held, obj.space.to_values(held_values), values)
            return values, found, interrupted
        z0 = _diverse(obj.space.to_z(top.values), keep)
        if held_values is not None:
            z0 = torch.where(obj.held.unsqueeze(1), held_values.unsqueeze(1), z0)
        z0 = torch.cat([z0, stages.z0], 1)
    z, sse, stopped = levenberg_marquardt(obj, z0, max_iter=stages.max_iter, progress=stages.progress)
    idx = torch.nan_to_num(sse, nan=torch.inf).argmin(1)
    rows = torch.arange(z.shape[0], device=z.device)
    zb, sb = z[rows, idx], sse[rows, idx]
    if not stopped and obj.normalization == "max":
        # only the max-normalized loss has the kinks the polish steps across ("scale" and "none" are smooth)
        zb, sb, stopped = polish(obj, zb, sb, max_iter=stages.max_iter, progress=stages.progress)
    return obj.space.to_values(zb), found, interrupted or stopped


def _diverse(z: torch.Tensor, keep: int, spacing: float = 0.1) -> torch.Tensor:
    """``keep`` of the ranked grid points ``z`` ``(C, N, P)``, greedily at least ``spacing`` apart (max norm
    in the unit box) where the pool allows: the best points of a grid are often neighbors in one basin."""
    C, N, P = z.shape
    far = (z.unsqueeze(2) - z.unsqueeze(1)).abs().amax(-1) >= spacing           # (C, N, N)
    rank = torch.arange(N, device=z.device).expand(C, N)
    available = torch.ones((C, N), dtype=torch.bool, device=z.device)
    taken = torch.zeros((C, N), dtype=torch.bool, device=z.device)
    rows = torch.arange(C, device=z.device)
    chosen = []
    for _ in range(min(keep, N)):
        # the best available point, else the best not yet taken
        pick = torch.where(available & ~taken, rank, N).amin(1)
        pick = torch.where(pick < N, pick, torch.where(~taken, rank, N).amin(1))
        chosen.append(pick)
        taken[rows, pick] = True
        available &= far[rows, pick]
    return z[rows.unsqueeze(1), torch.stack(chosen, 1)]


def _init_start(obj: Objective, model: ScatteringModel, init: dict):
    unknown = set(init) - set(obj.space.names) - set(obj.space.fixed) - set(model.tied())
    if unknown:
        raise KeyError(f"init: {sorted(unknown)} are not parameters of {model.registry_name}")
    batch = model.batch_shape
    if not obj.space.names:
        return torch.zeros((obj.C, 1, 0), dtype=obj.dtype, device=obj.device)
    cols = []
    for n in obj.space.names:
        v = torch.as_tensor(init.get(n, model.spec(n).default), dtype=obj.dtype, device=obj.device)
        try:
            cols.append(torch.broadcast_to(v, batch).reshape(obj.C))
        except RuntimeError as exc:
            raise ValueError(f"init[{n!r}]: shape {tuple(v.shape)} does not broadcast to {tuple(batch)}") from exc
    return obj.space.to_z(torch.stack(cols, -1)).unsqueeze(1)
