"""Ragheb–Hancock layered rough-surface model and the thesis's absorptive extension (conventions: The layered models).

L_o = β L^sb + (1 − β) L^sf, with Beckmann–Kirchhoff surface scattering (Vernold–
Harvey geometry) from both the surface and the refracted subsurface boundary.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from .._checks import as_tensor, tiny
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec, check_parameter
from .transmission import refracted_cosine, transmission

CORRELATIONS = ("gaussian", "exponential")

_SLOPE = ParameterSpec("slope", 0.01, 4.1, 0.5, "1", "surface RMS slope σ/T")
_SUB_SLOPE = ParameterSpec("sub_slope", 0.01, 4.1, 0.5, "1",
                           "subsurface RMS slope σ'/T' (tied to slope when tie_slopes=True)")
_BETA = ParameterSpec("beta", 0.0, 1.0, 0.5, "1", "subsurface/surface balance β")
_N = ParameterSpec("n", 1.0, 2.5, 1.37, "1", "refractive index of the upper layer")
# the default sits inside the bounds (a = 0, R–H, is a bound), at Figure 3.6's first value
_ABSORPTION = ParameterSpec("absorption", 0.0, 1.0, 0.25, "1", "fractional absorption a (0 = R–H)")


def _check_correlation(correlation: str) -> str:
    if correlation not in CORRELATIONS:
        raise ValueError(f"correlation: expected one of {CORRELATIONS}, got {correlation!r}")
    return correlation


class LayeredTerms(NamedTuple):
    """The pieces of the layered model, for fits that reuse them across β and a.

    radiance = β · subsurface · (1 − a cos2_i)(1 − a cos2_s) + (1 − β) · surface
    """

    surface: Tensor
    subsurface: Tensor
    cos2_i: Tensor
    cos2_s: Tensor


class LobeGeometry(NamedTuple):
    """What a Beckmann–Kirchhoff lobe K(s)/v_z² · F(q/s²) takes from its directions: q = (v_x² + v_y²)/v_z²
    and the factor that multiplies K(s)F (cos θ_i/v_z² at the surface; below it also the Fresnel
    transmissions in and out over n², see :func:`refraction`). The slopes do not change it, so a fit
    computes it once per point and index and varies the slopes at the cost of the lobe's shape alone."""

    q: Tensor
    factor: Tensor


class AngleTerms(NamedTuple):
    """What the layered models take from the directions alone: the surface lobe's geometry, cos²θ_i,
    cos²θ_s (one tensor when θ_s = θ_i) and v_x² + v_y² of the surface (the subsurface's is it over n²)."""

    above: LobeGeometry
    cos2_i: Tensor
    cos2_s: Tensor
    vxy2: Tensor


def _vxy2(d: Directions) -> Tensor:
    """v_x² + v_y² = sin²θ_i + sin²θ_s − 2 sin θ_i sin θ_s cos φ_s (2 sin²θ_i (1 − cos φ_s) when θ_s = θ_i)."""
    if d.same:
        return (2.0 * d.sin_i * d.sin_i * (1.0 - d.cos_phi)).clamp_min(0.0)
    return (d.sin_i * d.sin_i + d.sin_s * d.sin_s - 2.0 * d.sin_i * d.sin_s * d.cos_phi).clamp_min(0.0)


def lobe(geometry: LobeGeometry, slope, correlation: str) -> Tensor:
    """The lobe of slope ``slope`` on ``geometry``: ``geometry.factor`` · K(s) F(q/s²), K(s) = 1/s² and
    F = exp(−q/4s²) (Gaussian) or (1 + q/s²)^(−3/2) (exponential)."""
    inv_s2 = (slope * slope).reciprocal()
    if correlation == "gaussian":
        shape = torch.exp(geometry.q * (-0.25 * inv_s2))
    else:
        # the product is a fresh tensor that its backward does not read: adding 1 in place is safe
        shape = torch.rsqrt((geometry.q * inv_s2).add_(1.0)).pow(3)
    return geometry.factor * (inv_s2 * shape)


def surface_geometry(d: Directions, vxy2: Tensor) -> LobeGeometry:
    """The :class:`LobeGeometry` of the surface term F (angles only; ``vxy2``: :attr:`AngleTerms.vxy2`),
    v_z = −(cos θ_i + cos θ_s) (the sign in the conventions: The layered models, so the lobe is finite at
    the specular direction); a tiny floor on v_z² keeps the doubly grazing corner finite."""
    vz = 2.0 * d.cos_i if d.same else d.cos_i + d.cos_s
    inv_vz2 = (vz * vz + tiny(d.cos_i)).reciprocal()
    return LobeGeometry(vxy2 * inv_vz2, d.cos_i * inv_vz2)


def refraction(d: Directions, n, vxy2: Tensor) -> LobeGeometry:
    """The subsurface lobe's :class:`LobeGeometry` for directions ``d`` refracted into a layer of index ``n``
    (what the subsurface term takes from n; no input checks); ``vxy2``: :attr:`AngleTerms.vxy2`.

    L^sf(θ'_i, θ'_s) · dω' = K cos θ'_i / v_z'² F · cos θ_i / (n² cos θ'_i): cos θ'_i cancels, and the
    factor is cos θ_i T_in T_out / (n² v_z'²), with T = 1 − Fresnel's unpolarized reflectance, f(θ_i, n)
    in and f(θ'_s, 1/n) = f(θ_s, n) out (reciprocity, :func:`~.transmission.transmission`); below the
    surface v_x'² + v_y'² = (v_x² + v_y²)/n².
    """
    eps = tiny(d.cos_i)
    inv_n2 = (n * n).reciprocal()
    cos_ti = refracted_cosine(d.sin_i, inv_n2, eps)
    t_in = transmission(d.cos_i, cos_ti, n)
    if d.same:
        vz, t_io = 2.0 * cos_ti, t_in.square()
    else:
        cos_ts = refracted_cosine(d.sin_s, inv_n2, eps)
        vz, t_io = cos_ti + cos_ts, t_in * transmission(d.cos_s, cos_ts, n)
    inv_vz2 = vz.square().add_(eps).reciprocal_()
    q = vxy2 * inv_n2 * inv_vz2
    return LobeGeometry(q, t_io * inv_vz2 * (d.cos_i * inv_n2))


def angle_terms(d: Directions) -> AngleTerms:
    """:class:`AngleTerms` of ``d``."""
    vxy2 = _vxy2(d)
    cos2_i = d.cos_i * d.cos_i
    return AngleTerms(surface_geometry(d, vxy2), cos2_i, cos2_i if d.same else d.cos_s * d.cos_s, vxy2)


def layered_terms(d: Directions, slope, sub_slope, n, correlation: str, angles=None) -> LayeredTerms:
    """Surface radiance and absorption-free subsurface radiance (no input checks); ``angles``:
    :func:`angle_terms` of ``d``, where they are at hand."""
    a = angles or angle_terms(d)
    return LayeredTerms(lobe(a.above, slope, correlation), lobe(refraction(d, n, a.vxy2), sub_slope, correlation),
                        a.cos2_i, a.cos2_s)


def _absorbed(sub: Tensor, absorption, cos2_i: Tensor, cos2_s: Tensor) -> Tensor:
    """T_in, T_out each lose the absorbed fraction a cos²θ (eq 3.10–3.13, conventions: The layered models)."""
    kept_i = 1.0 - absorption * cos2_i
    return sub * (kept_i.square() if cos2_s is cos2_i else kept_i * (1.0 - absorption * cos2_s))


def _layered(d: Directions, slope, sub_slope, beta, n, absorption, correlation: str, angles=None) -> Tensor:
    t = layered_terms(d, slope, sub_slope, n, correlation, angles)
    sub = t.subsurface if absorption is None else _absorbed(t.subsurface, absorption, t.cos2_i, t.cos2_s)
    return torch.lerp(t.surface, sub, beta)


def ragheb_hancock_radiance(theta_i, theta_s, phi_s, slope, sub_slope, beta, n,
                            correlation: str = "gaussian", *, check: bool = True) -> Tensor:
    """R–H radiance (eq 3.1–3.8). All arguments broadcast; angles in radians.

    Parameters outside :class:`RaghebHancock`'s bounds, NaN and angles outside
    [0, π/2] raise a ``ValueError`` naming the argument; ``check=False`` skips
    the checks (hot paths).

    Example:
        >>> L = ragheb_hancock_radiance(0.3, torch.linspace(0, 1.5, 4), 0.0, 0.15, 0.95, 0.66, 1.37, "exponential")
        >>> L.shape, bool((L > 0).all())
        (torch.Size([4]), True)
    """
    return absorptive_radiance(theta_i, theta_s, phi_s, slope, sub_slope, beta, n, None, correlation, check=check)


def absorptive_radiance(theta_i, theta_s, phi_s, slope, sub_slope, beta, n, absorption,
                        correlation: str = "gaussian", *, check: bool = True) -> Tensor:
    """The thesis's absorptive layered model (eq 3.9–3.14); ``absorption=0`` is R–H exactly.

    Checked like :func:`ragheb_hancock_radiance` (``absorption`` in [0, 1]).

    Example:
        >>> a0 = absorptive_radiance(0.3, 0.2, 0.0, 0.15, 0.95, 0.66, 1.37, 0.0, "exponential")
        >>> rh = ragheb_hancock_radiance(0.3, 0.2, 0.0, 0.15, 0.95, 0.66, 1.37, "exponential")
        >>> bool(a0 == rh)
        True
    """
    _check_correlation(correlation)
    d = Directions.from_angles(theta_i, theta_s, phi_s, check=check)
    named = [(_SLOPE, slope), (_SUB_SLOPE, sub_slope), (_BETA, beta), (_N, n)]
    if absorption is not None:
        named.append((_ABSORPTION, absorption))
    p = [as_tensor(v, spec.name, like=d.cos_i) for spec, v in named]
    if check:
        for (spec, _), t in zip(named, p):
            check_parameter(t, spec)
    return _layered(d, *p[:4], p[4] if absorption is not None else None, correlation)


class RaghebHancock(ScatteringModel):
    """Ragheb–Hancock layered model.

    Args:
        correlation: ``"gaussian"`` or ``"exponential"`` surface correlation.
        batch_shape: shape of the parameter batch, e.g. ``(regions, channels)``.
        tie_slopes: sub_slope follows slope (the thesis's choice in every fit).
        **options: ``bound_map``, ``bounds``, ``frozen``, ``dtype``, ``device`` and
            initial values, as for every :class:`ScatteringModel`.

    Example:
        >>> m = RaghebHancock("exponential", batch_shape=(2,), slope=0.15, beta=0.66, n=1.37)
        >>> m(torch.zeros(2, 5), torch.linspace(0, 1.4, 5).expand(2, 5), torch.zeros(2, 5)).shape
        torch.Size([2, 5])
    """

    specs = (_SLOPE, _SUB_SLOPE, _BETA, _N)

    def __init__(self, correlation: str = "gaussian", batch_shape=(), *, tie_slopes: bool = True,
                 dtype=None, device=None, **options):
        self.correlation = _check_correlation(correlation)
        self.tie_slopes = bool(tie_slopes)
        super().__init__(batch_shape, dtype=dtype, device=device, **options)

    @property
    def registry_name(self) -> str:  # type: ignore[override]
        return f"rh-{self.correlation}"

    def tied(self) -> dict[str, str]:
        return {"sub_slope": "slope"} if self.tie_slopes else {}

    def _config_options(self) -> dict:
        return {"correlation": self.correlation, "tie_slopes": self.tie_slopes}

    def _angle_terms(self, d: Directions) -> AngleTerms:
        """:func:`angle_terms` of ``d``, kept for the last directions seen that no gradient flows to: a fit
        evaluates the model at one set of directions hundreds of times."""
        constant = not any(t.requires_grad for t in d)
        memo = self.__dict__.get("_angle_memo")
        if constant and memo is not None and memo[0] is d:
            return memo[1]
        terms = angle_terms(d)
        if constant and not torch.is_inference_mode_enabled():
            self.__dict__["_angle_memo"] = (d, terms)
        return terms

    def __getstate__(self):
        state = super().__getstate__()
        state.pop("_angle_memo", None)               # a copy is never handed the same directions
        return state

    def evaluate(self, params, d: Directions) -> Tensor:
        return _layered(d, params["slope"], params["sub_slope"], params["beta"], params["n"],
                        params.get("absorption"), self.correlation, self._angle_terms(d))

    linear_parameters = ("beta",)

    def linear_basis(self, params, d: Directions) -> Tensor:
        """[S, F] (R–H) or [S, S·u, S·v, F] (absorptive), u = cos²θ_i + cos²θ_s, v = cos²θ_i cos²θ_s:
        the absorption-free subsurface S and the surface F of :class:`LayeredTerms`, stacked on dim −2.

        Example:
            >>> m = AbsorptiveRaghebHancock("gaussian", slope=0.4, beta=0.7, absorption=0.3)
            >>> p = {k: v.unsqueeze(-1) for k, v in m.physical().items()}
            >>> d = Directions.from_angles(torch.tensor([0.2, 0.5]), torch.tensor([0.4, 0.9]), torch.zeros(2))
            >>> L = (m.linear_coefficients(m.physical()).unsqueeze(-1) * m.linear_basis(p, d)).sum(-2)
            >>> torch.allclose(L, m.evaluate(p, d))
            True
        """
        t = layered_terms(d, params["slope"], params["sub_slope"], params["n"], self.correlation, self._angle_terms(d))
        sub, surface = torch.broadcast_tensors(t.subsurface, t.surface)
        if "absorption" not in self.parameter_names():
            return torch.stack([sub, surface], -2)
        u = t.cos2_i + t.cos2_s
        v = t.cos2_i * t.cos2_s
        return torch.stack([sub, sub * u, sub * v, surface], -2)

    def linear_coefficients(self, params) -> Tensor:
        """(β, 1 − β) (R–H) or (β, −βa, βa², 1 − β) (absorptive), stacked on the last dim."""
        beta = params["beta"]
        if "absorption" not in self.parameter_names():
            return torch.stack(torch.broadcast_tensors(beta, 1.0 - beta), -1)
        a = params["absorption"]
        return torch.stack(torch.broadcast_tensors(beta, -beta * a, beta * a * a, 1.0 - beta), -1)

    def evaluate_perturbed(self, params, d: Directions, steps) -> Tensor:
        # radiance = β S(sub_slope, n) (1 − a c_i²)(1 − a c_s²) + (1 − β) F(slope): a step in β or a reuses
        # both terms, one in n the surface F, one in the slopes the refraction below the surface
        above, cos2_i, cos2_s, vxy2 = self._angle_terms(d)

        def radiance(p, surface, sub):
            if p.get("absorption") is not None:
                sub = _absorbed(sub, p["absorption"], cos2_i, cos2_s)
            return torch.lerp(surface, sub, p["beta"])

        base = self.complete(params)
        surface = lobe(above, base["slope"], self.correlation)
        refracted = refraction(d, base["n"], vxy2)
        sub = lobe(refracted, base["sub_slope"], self.correlation)
        out = [radiance(base, surface, sub)]
        for k, h in steps.items():
            p = self.complete({**params, k: params[k] + h})
            moved = {k} | {t for t, source in self.tied().items() if source == k}
            r = refraction(d, p["n"], vxy2) if "n" in moved else refracted
            out.append(radiance(p, lobe(above, p["slope"], self.correlation) if "slope" in moved else surface,
                                lobe(r, p["sub_slope"], self.correlation) if moved & {"sub_slope", "n"} else sub))
        return torch.stack(torch.broadcast_tensors(*out), -2)

    def extra_repr(self) -> str:
        return f"correlation={self.correlation!r}, tie_slopes={self.tie_slopes}, " + super().extra_repr()


class AbsorptiveRaghebHancock(RaghebHancock):
    """The thesis's new model: R–H with the absorption fraction a ∈ [0, 1] (eq 3.12–3.13)."""

    specs = (_SLOPE, _SUB_SLOPE, _BETA, _N, _ABSORPTION)
    linear_parameters = ("beta", "absorption")

    @property
    def registry_name(self) -> str:  # type: ignore[override]
        return f"absorptive-{self.correlation}"
