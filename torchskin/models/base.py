"""The scattering-model module: named, bounded, batched physical parameters."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Mapping

import math

import torch
from torch import Tensor, nn

from .._checks import as_tensor, check_finite
from .directions import Directions
from .parameters import ParameterSpec, check_bound_map, parameter_table, to_free, to_physical


def _as_shape(batch_shape) -> torch.Size:
    if isinstance(batch_shape, int):
        batch_shape = (batch_shape,)
    try:
        shape = torch.Size(batch_shape)
    except TypeError as exc:
        raise TypeError(f"batch_shape: expected a tuple of ints, got {batch_shape!r}") from exc
    if any(s < 0 for s in shape):
        raise ValueError(f"batch_shape: sizes must be non-negative, got {tuple(shape)}")
    return shape


class ScatteringModel(nn.Module, ABC):
    """Base class: holds one set of physical parameters per element of ``batch_shape``.

    Each parameter is stored unconstrained (``raw_<name>``) and mapped into its
    bounds by ``bound_map`` (see :mod:`torchskin.models.parameters`), so
    optimizers may move it freely. Subclasses declare ``specs`` and implement
    :meth:`evaluate`, a pure function of a parameter dict and :class:`Directions`;
    each subclass's docstring gets the table of its ``specs`` appended.

    Args (every model):
        batch_shape: shape of the parameter batch, e.g. ``(subjects, regions, channels)``.
        bound_map: ``"sigmoid"`` (default; live gradient everywhere inside the bounds)
            or ``"sin"`` (bounds reached at finite raw values, zero gradient there).
        bounds: ``{name: (lo, hi)}`` narrower than the class bounds (see :meth:`set_bounds`).
        frozen: names whose every element is frozen (see :meth:`freeze`).
        **values: initial physical values (see :meth:`set`); the others take their
            defaults (the middle of a narrowed range when the default lies outside it).

    Calling the module: angles broadcastable to ``(*batch, K)`` → radiance
    ``(*batch, K)``, where ``batch`` is ``batch_shape`` or, with ``index``, the
    shape of ``torch.empty(batch_shape)[index]``.
    """

    specs: ClassVar[tuple[ParameterSpec, ...]] = ()
    # parameters that only scale the radiance: unidentifiable from normalized data
    scale_only: ClassVar[frozenset[str]] = frozenset()
    registry_name: ClassVar[str] = ""
    # parameters that enter only through the coefficients of a basis (see linear_basis)
    linear_parameters: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.specs:
            doc = (cls.__dict__.get("__doc__") or "").rstrip()
            table = parameter_table(cls.specs).replace("\n", "\n    ")
            cls.__doc__ = (f"{doc}\n\n    Parameters (``specs``); the face study's ranges and held values are "
                           f"its registry entry's (:func:`torchskin.models.study_policy`):\n\n    {table}\n")

    def __init__(self, batch_shape=(), *, dtype: torch.dtype | None = None, device=None,
                 bound_map: str = "sigmoid", bounds: Mapping | None = None, frozen=(), **values):
        super().__init__()
        self.batch_shape = _as_shape(batch_shape)
        self.bound_map = check_bound_map(bound_map)
        self._fit_bounds: dict[str, tuple[float, float]] = {}
        self._kernel = None
        self._fused = False
        dtype = dtype or torch.get_default_dtype()
        for name, b in (bounds or {}).items():
            self._fit_bounds[name] = self._checked_bounds(name, b)
        for spec in self.free_specs():
            lo, hi = self._bounds_of(spec.name)
            start = spec.default if lo < spec.default < hi else 0.5 * (lo + hi)
            default = torch.full(self.batch_shape, start, dtype=dtype, device=device)
            self.register_parameter(f"raw_{spec.name}", nn.Parameter(to_free(default, lo, hi, self.bound_map)))
        if values:
            self.set(**values)
        if isinstance(frozen, str):
            frozen = (frozen,)
        for name in frozen:
            self.freeze(name)

    # ---- parameter metadata -------------------------------------------------
    @classmethod
    def spec(cls, name: str) -> ParameterSpec:
        for s in cls.specs:
            if s.name == name:
                return s
        raise KeyError(f"{cls.__name__} has no parameter {name!r}; it has {[s.name for s in cls.specs]}")

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        return tuple(s.name for s in cls.specs)

    @classmethod
    def bounds(cls) -> dict[str, tuple[float, float]]:
        """The class's (physical) bounds; an instance may narrow them (:meth:`fit_bounds`)."""
        return {s.name: (s.lower, s.upper) for s in cls.specs}

    @classmethod
    def defaults(cls) -> dict[str, float]:
        return {s.name: s.default for s in cls.specs}

    @classmethod
    def units(cls) -> dict[str, str]:
        return {s.name: s.unit for s in cls.specs}

    def tied(self) -> dict[str, str]:
        """Parameters tied to others rather than stored (name → source), e.g. sub_slope → slope."""
        return {}

    def free_specs(self) -> tuple[ParameterSpec, ...]:
        tied = self.tied()
        return tuple(s for s in self.specs if s.name not in tied)

    def free_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.free_specs())

    def identifiability_notes(self, normalization: str) -> list[str]:
        """What a fit with this normalization cannot determine (beyond pure scale factors)."""
        return []

    def summaries(self, params: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Combinations of parameters that the data determine better than the parameters themselves."""
        return {}

    # ---- per-instance bounds -------------------------------------------------------
    def _free_spec(self, name: str) -> ParameterSpec:
        spec = self.spec(name)
        tied = self.tied()
        if name in tied:
            raise ValueError(f"{name}: follows {tied[name]} (tie_slopes=True); use {tied[name]!r} instead")
        return spec

    def _checked_bounds(self, name: str, b) -> tuple[float, float]:
        spec = self._free_spec(name)
        try:
            lo, hi = (float(v) for v in b)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: bounds must be a pair (lo, hi) of numbers, got {b!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"{name}: bounds must be finite with lo < hi, got ({lo}, {hi})")
        if lo < spec.lower or hi > spec.upper:
            raise ValueError(f"{name}: bounds ({lo}, {hi}) must lie within the class bounds "
                             f"[{spec.lower}, {spec.upper}] {spec.unit}")
        return lo, hi

    def _bounds_of(self, name: str) -> tuple[float, float]:
        spec = self.spec(name)
        return self._fit_bounds.get(name, (spec.lower, spec.upper))

    def fit_bounds(self) -> dict[str, tuple[float, float]]:
        """This instance's bounds of each free parameter: the class's unless narrowed."""
        return {s.name: self._bounds_of(s.name) for s in self.free_specs()}

    @torch.no_grad()
    def set_bounds(self, *, clamp: bool = False, **bounds) -> "ScatteringModel":
        """Narrow parameters' bounds: ``set_bounds(beta=(0.2, 0.9))``; ``None`` restores the class's.

        The bounds must lie within the class bounds. Current values outside the
        new range raise a ``ValueError`` unless ``clamp=True``, which moves them
        onto the nearer bound (where their gradient is zero: see ``bound_map``).
        Values are kept; their raw (unconstrained) storage is re-encoded.

        Example:
            >>> from torchskin.models import build_model
            >>> m = build_model("rh-gaussian", batch_shape=(2,)).set_bounds(beta=(0.2, 0.9))
            >>> m.fit_bounds()["beta"]
            (0.2, 0.9)
        """
        current = self.physical()
        new = {}
        for name, b in bounds.items():
            spec = self._free_spec(name)
            new[name] = (spec.lower, spec.upper) if b is None else self._checked_bounds(name, b)
            lo, hi = new[name]
            v = current[name]
            outside = (v < lo) | (v > hi)
            if bool(outside.any()) and not clamp:
                raise ValueError(f"{name}: {int(outside.sum())} current value(s) in "
                                 f"[{float(v.min()):.6g}, {float(v.max()):.6g}] lie outside the new bounds "
                                 f"({lo}, {hi}); set them first or pass clamp=True")
        for name, (lo, hi) in new.items():
            spec = self.spec(name)
            if (lo, hi) == (spec.lower, spec.upper):
                self._fit_bounds.pop(name, None)
            else:
                self._fit_bounds[name] = (lo, hi)
            self._raw(name).copy_(to_free(current[name].clamp(lo, hi), lo, hi, self.bound_map))
        return self

    # ---- freezing -------------------------------------------------------------------
    def _frozen_mask(self, name: str) -> Tensor | None:
        return self._buffers.get(f"frozen_{name}")

    def freeze(self, name: str, mask=None) -> "ScatteringModel":
        """Freeze ``name`` where ``mask`` (bool, broadcastable to ``batch_shape``; None = all) is true.

        Frozen elements get exactly zero gradient (their values still change
        through :meth:`set`). Freezing adds to what is frozen already. Freeze before
        an optimizer has momentum for them: a zero gradient does not stop momentum
        or weight decay. The mask is a buffer (``frozen_<name>``), so it travels
        in the ``state_dict``.

        Example:
            >>> from torchskin.models import build_model
            >>> m = build_model("lambertian", batch_shape=(3,))
            >>> m.freeze("albedo", torch.tensor([True, False, False])).frozen()["albedo"]
            tensor([ True, False, False])
        """
        self._free_spec(name)
        m = self._as_mask(mask, self._raw(name).device)
        old = self._frozen_mask(name)
        self.register_buffer(f"frozen_{name}", m if old is None else old | m)
        return self

    def unfreeze(self, name: str, mask=None) -> "ScatteringModel":
        """Undo :meth:`freeze` where ``mask`` is true (None = every element of ``name``)."""
        self._free_spec(name)
        old = self._frozen_mask(name)
        if old is None:
            return self
        keep = old & ~self._as_mask(mask, old.device)
        if bool(keep.any()):
            self.register_buffer(f"frozen_{name}", keep)
        else:
            delattr(self, f"frozen_{name}")
        return self

    def _as_mask(self, mask, device) -> Tensor:
        if mask is None:
            return torch.ones(self.batch_shape, dtype=torch.bool, device=device)
        m = mask if isinstance(mask, Tensor) else torch.as_tensor(mask)
        if m.dtype != torch.bool:
            raise TypeError(f"mask: expected a bool tensor, got dtype {m.dtype}")
        try:
            return torch.broadcast_to(m.to(device), self.batch_shape).clone()
        except RuntimeError:
            raise ValueError(f"mask: shape {tuple(m.shape)} does not broadcast to batch_shape "
                             f"{tuple(self.batch_shape)}") from None

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, *args, **kwargs):
        # a (strict) state_dict decides what is frozen: masks appear or go with it
        for s in self.free_specs():
            key = f"{prefix}frozen_{s.name}"
            if key in state_dict and self._frozen_mask(s.name) is None:
                self.register_buffer(f"frozen_{s.name}", torch.zeros(self.batch_shape, dtype=torch.bool,
                                                                     device=self._raw(s.name).device))
            elif strict and key not in state_dict and self._frozen_mask(s.name) is not None:
                delattr(self, f"frozen_{s.name}")
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, *args, **kwargs)

    def frozen(self) -> dict[str, Tensor]:
        """``{name: bool tensor of batch_shape}`` for every free parameter (True = frozen)."""
        out = {}
        for s in self.free_specs():
            m = self._frozen_mask(s.name)
            out[s.name] = (m.clone() if m is not None else
                           torch.zeros(self.batch_shape, dtype=torch.bool, device=self._raw(s.name).device))
        return out

    # ---- configuration ----------------------------------------------------------------
    def _config_options(self) -> dict:
        """Constructor options of the subclass, for :meth:`config`."""
        return {}

    def config(self) -> dict:
        """Plain (JSON/YAML-able) constructor options: ``build_model(**m.config())`` rebuilds ``m``.

        Values and per-element frozen masks are in the ``state_dict`` (loading one
        sets what is frozen); ``frozen`` lists the names with any element frozen
        (rebuilt fully frozen). Dtype and device are not part of it.

        Example:
            >>> from torchskin.models import build_model
            >>> cfg = build_model("rh-exponential", batch_shape=(4, 3)).config()
            >>> cfg["name"], cfg["batch_shape"], cfg["bound_map"]
            ('rh-exponential', [4, 3], 'sigmoid')
            >>> build_model(**cfg).config() == cfg
            True
        """
        return {"name": self.registry_name, "batch_shape": list(self.batch_shape), **self._config_options(),
                "bound_map": self.bound_map,
                "bounds": {k: [lo, hi] for k, (lo, hi) in self._fit_bounds.items()},
                "frozen": [s.name for s in self.free_specs() if self._frozen_mask(s.name) is not None]}

    # ---- values -----------------------------------------------------------------
    def _raw(self, name: str) -> Tensor:
        return getattr(self, f"raw_{name}")

    def complete(self, params: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Add tied parameters (e.g. sub_slope = slope) to a dict of free ones."""
        out = dict(params)
        for name, source in self.tied().items():
            out[name] = out[source]
        return out

    def physical(self, index=None) -> dict[str, Tensor]:
        """Parameter values in physical units, each of shape ``batch_shape`` (or ``batch_shape[index]``).

        ``index`` indexes the batch dims as ``tensor[index]`` would (an int, a
        slice, a LongTensor over the first dim, a tuple of index tensors for a
        per-pixel gather, a bool mask); only the indexed elements are mapped, and
        gradients reach only them (never the frozen ones).

        Example:
            >>> from torchskin.models import build_model
            >>> m = build_model("lambertian", batch_shape=(4, 3), albedo=torch.arange(12.).reshape(4, 3) / 12)
            >>> m.physical((torch.tensor([0, 3]), torch.tensor([1, 2])))["albedo"]
            tensor([0.0833, 0.9167], grad_fn=<AddBackward0>)
        """
        free = {}
        for s in self.free_specs():
            raw = self._raw(s.name)
            mask = self._frozen_mask(s.name)
            if index is not None:
                try:
                    raw = raw[index]
                except (IndexError, TypeError, RuntimeError) as exc:
                    raise IndexError(f"index: cannot index batch_shape {tuple(self.batch_shape)}: {exc}") from None
                mask = None if mask is None else mask[index]
            if mask is not None:
                raw = torch.where(mask, raw.detach(), raw)
            lo, hi = self._bounds_of(s.name)
            free[s.name] = to_physical(raw, lo, hi, self.bound_map)
        return self.complete(free)

    @torch.no_grad()
    def set(self, **values) -> "ScatteringModel":
        """Set physical values (floats or tensors broadcastable to ``batch_shape``).

        Values outside the instance's bounds (:meth:`fit_bounds`) are refused; tied
        parameters cannot be set (they follow their source).
        """
        tied = self.tied()
        for name, value in values.items():
            if name in tied:
                raise ValueError(f"{name}: follows {tied[name]} (tie_slopes=True) and cannot be set")
            spec = self.spec(name)
            lo, hi = self._bounds_of(name)
            raw = self._raw(name)
            v = check_finite(as_tensor(value, name, like=raw), name)
            try:
                v = torch.broadcast_to(v, self.batch_shape)
            except RuntimeError as exc:
                raise ValueError(f"{name}: shape {tuple(v.shape)} does not broadcast to batch_shape "
                                 f"{tuple(self.batch_shape)}") from exc
            if bool((v < lo).any()) or bool((v > hi).any()):
                raise ValueError(f"{name}: expected values in [{lo}, {hi}] {spec.unit}, "
                                 f"got [{float(v.min()):.6g}, {float(v.max()):.6g}]")
            raw.copy_(to_free(v, lo, hi, self.bound_map))
        return self

    # ---- evaluation ---------------------------------------------------------------
    @abstractmethod
    def evaluate(self, params: Mapping[str, Tensor], d: Directions) -> Tensor:
        """Radiance for physical ``params`` (broadcastable against ``d``); no checks."""

    def evaluate_perturbed(self, params: Mapping[str, Tensor], d: Directions, steps: Mapping[str, float]) -> Tensor:
        """Radiance at ``params`` and at ``params`` + each step, stacked on a new dim −2.

        ``params`` holds free and fixed values (tied ones are re-derived at each
        point), each broadcastable against ``d``; the result is ``(..., 1 + len(steps), K)``
        — the stencil of a forward-difference Jacobian. Subclasses override it
        when some parameters are cheap to vary (see the layered models).
        """
        points = [self.complete(params)] + [self.complete({**params, k: params[k] + h}) for k, h in steps.items()]
        return torch.stack([self.evaluate(p, d) for p in points], -2)

    def linear_basis(self, params: Mapping[str, Tensor], d: Directions) -> Tensor:
        """Basis ``(..., B, K)`` with radiance = Σ_b c_b · basis_b, c = ``linear_coefficients(params)``.

        The basis depends only on the parameters outside :attr:`linear_parameters`
        (``params`` holds those, complete), so a fit can vary the linear ones at
        the cost of a small matrix product. Without linear parameters the basis
        is the radiance itself (B = 1).
        """
        return self.evaluate(params, d).unsqueeze(-2)

    def linear_coefficients(self, params: Mapping[str, Tensor]) -> Tensor:
        """Coefficients ``(..., B)`` of :meth:`linear_basis` from the :attr:`linear_parameters` in ``params``."""
        like = next(iter(params.values()), None)
        return torch.ones(1, dtype=None if like is None else like.dtype, device=None if like is None else like.device)

    def forward(self, theta_i, theta_s, phi_s, index=None) -> Tensor:
        """Radiance ``(*batch, K)`` for angles broadcastable to it (``batch`` = ``batch_shape[index]``)."""
        physical = self.physical(index)
        batch = next(iter(physical.values())).shape
        ref = next(self.parameters(), None)
        d = Directions.from_angles(theta_i, theta_s, phi_s, like=ref)
        n = len(batch)
        try:
            out_shape = torch.broadcast_shapes(batch + (1,), d.shape())
        except RuntimeError as exc:
            raise ValueError(f"angles of shape {tuple(d.shape())} do not broadcast to "
                             f"(*batch_shape, K) = ({', '.join(map(str, batch))}, K)") from exc
        if out_shape[:n] != batch or len(out_shape) != n + 1:
            raise ValueError(f"angles of shape {tuple(d.shape())} would change batch_shape "
                             f"{tuple(batch)}; expected (*batch_shape, K)")
        params = {k: v.unsqueeze(-1) for k, v in physical.items()}
        return (self._kernel or self.evaluate)(params, d)

    def fuse(self, enabled: bool = True) -> "ScatteringModel":
        """Evaluate through ``torch.compile`` (one fused kernel for forward and backward).

        Faster on CPU for large batches (experiments/bench_models.py; the results page), after a
        one-off compile of tens of seconds per shape; inputs are still checked in eager mode. The
        compiled callable is not pickled: a loaded (or deep-copied) fused model
        compiles again on its first call.
        """
        self._fused = bool(enabled)
        self._kernel = torch.compile(self.evaluate, dynamic=False) if enabled else None
        return self

    @property
    def fused(self) -> bool:
        """Whether the model evaluates through its compiled kernel (:meth:`fuse`)."""
        return self._kernel is not None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_kernel"] = None
        return state

    def __setstate__(self, state):
        super().__setstate__(state)
        if self.__dict__.get("_fused"):
            self.fuse()

    def extra_repr(self) -> str:
        return f"batch_shape={tuple(self.batch_shape)}, bound_map={self.bound_map!r}"
