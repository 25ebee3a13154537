"""The scattering-model module: named, bounded, batched physical parameters."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Mapping

import torch
from torch import Tensor, nn

from .._checks import as_tensor, check_finite
from .directions import Directions
from .parameters import ParameterSpec, to_free, to_physical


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
    bounds (see :mod:`torchskin.models.parameters`), so optimizers may move it
    freely. Subclasses declare ``specs`` and implement :meth:`evaluate`, a pure
    function of a parameter dict and :class:`Directions`.

    Calling the module: angles broadcastable to ``(*batch_shape, K)`` →
    radiance ``(*batch_shape, K)``.
    """

    specs: ClassVar[tuple[ParameterSpec, ...]] = ()
    # parameters that only scale the radiance: unidentifiable from normalized data
    scale_only: ClassVar[frozenset[str]] = frozenset()
    registry_name: ClassVar[str] = ""
    # parameters that enter only through the coefficients of a basis (see linear_basis)
    linear_parameters: ClassVar[tuple[str, ...]] = ()

    def __init__(self, batch_shape=(), *, dtype: torch.dtype | None = None, device=None, **values):
        super().__init__()
        self.batch_shape = _as_shape(batch_shape)
        dtype = dtype or torch.get_default_dtype()
        self._kernel = None
        for spec in self.free_specs():
            default = torch.full(self.batch_shape, spec.default, dtype=dtype, device=device)
            self.register_parameter(f"raw_{spec.name}", nn.Parameter(to_free(default, spec.lower, spec.upper)))
        if values:
            self.set(**values)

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
        return {s.name: (s.lower, s.upper) for s in cls.specs}

    @classmethod
    def defaults(cls) -> dict[str, float]:
        return {s.name: s.default for s in cls.specs}

    @classmethod
    def units(cls) -> dict[str, str]:
        return {s.name: s.unit for s in cls.specs}

    def derived(self) -> dict[str, str]:
        """Parameters computed from others rather than stored (name → source)."""
        return {}

    def free_specs(self) -> tuple[ParameterSpec, ...]:
        derived = self.derived()
        return tuple(s for s in self.specs if s.name not in derived)

    def free_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.free_specs())

    def identifiability_notes(self, normalization: str) -> list[str]:
        """What a fit with this normalization cannot determine (beyond pure scale factors)."""
        return []

    def summaries(self, params: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Combinations of parameters that the data determine better than the parameters themselves."""
        return {}

    # ---- values -----------------------------------------------------------------
    def _raw(self, name: str) -> Tensor:
        return getattr(self, f"raw_{name}")

    def complete(self, params: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Add derived parameters (e.g. a tied sub_slope) to a dict of free ones."""
        out = dict(params)
        for name, source in self.derived().items():
            out[name] = out[source]
        return out

    def physical(self) -> dict[str, Tensor]:
        """Parameter values in physical units, each of shape ``batch_shape``."""
        free = {s.name: to_physical(self._raw(s.name), s.lower, s.upper) for s in self.free_specs()}
        return self.complete(free)

    @torch.no_grad()
    def set(self, **values) -> "ScatteringModel":
        """Set physical values (floats or tensors broadcastable to ``batch_shape``).

        Values outside a parameter's bounds are refused; derived parameters
        cannot be set (they follow their source).
        """
        derived = self.derived()
        for name, value in values.items():
            if name in derived:
                raise ValueError(f"{name}: follows {derived[name]} (tie_slopes=True) and cannot be set")
            spec = self.spec(name)
            raw = self._raw(name)
            v = check_finite(as_tensor(value, name, like=raw), name)
            try:
                v = torch.broadcast_to(v, self.batch_shape)
            except RuntimeError as exc:
                raise ValueError(f"{name}: shape {tuple(v.shape)} does not broadcast to batch_shape "
                                 f"{tuple(self.batch_shape)}") from exc
            if bool((v < spec.lower).any()) or bool((v > spec.upper).any()):
                raise ValueError(f"{name}: expected values in [{spec.lower}, {spec.upper}] {spec.unit}, "
                                 f"got [{float(v.min()):.6g}, {float(v.max()):.6g}]")
            raw.copy_(to_free(v, spec.lower, spec.upper))
        return self

    # ---- evaluation ---------------------------------------------------------------
    @abstractmethod
    def evaluate(self, params: Mapping[str, Tensor], d: Directions) -> Tensor:
        """Radiance for physical ``params`` (broadcastable against ``d``); no checks."""

    def evaluate_perturbed(self, params: Mapping[str, Tensor], d: Directions, steps: Mapping[str, float]) -> Tensor:
        """Radiance at ``params`` and at ``params`` + each step, stacked on a new dim −2.

        ``params`` holds free and fixed values (derived ones are re-derived at each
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

    def forward(self, theta_i, theta_s, phi_s) -> Tensor:
        ref = next(self.parameters(), None)
        d = Directions.from_angles(theta_i, theta_s, phi_s, like=ref)
        n = len(self.batch_shape)
        try:
            out_shape = torch.broadcast_shapes(self.batch_shape + (1,), d.shape())
        except RuntimeError as exc:
            raise ValueError(f"angles of shape {tuple(d.shape())} do not broadcast to "
                             f"(*batch_shape, K) = ({', '.join(map(str, self.batch_shape))}, K)") from exc
        if out_shape[:n] != self.batch_shape or len(out_shape) != n + 1:
            raise ValueError(f"angles of shape {tuple(d.shape())} would change batch_shape "
                             f"{tuple(self.batch_shape)}; expected (*batch_shape, K)")
        params = {k: v.unsqueeze(-1) for k, v in self.physical().items()}
        return (self._kernel or self.evaluate)(params, d)

    def fuse(self, enabled: bool = True) -> "ScatteringModel":
        """Evaluate through ``torch.compile`` (one fused kernel for forward and backward).

        Roughly 15× faster on CPU for large batches, after a one-off compile of
        tens of seconds per shape; inputs are still checked in eager mode.
        """
        self._kernel = torch.compile(self.evaluate, dynamic=False) if enabled else None
        return self

    def extra_repr(self) -> str:
        return f"batch_shape={tuple(self.batch_shape)}"
