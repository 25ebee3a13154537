"""Oren–Nayar rough diffuse reflection with inter-reflection (1994), conventions: The comparison models."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .._checks import as_tensor, tiny
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec, check_parameter

_KINK = "kinks where the radiance is floored at 0 (grazing, large σ)"
_ROUGHNESS = ParameterSpec("roughness", 0.0, math.pi, 0.3, "rad", "std. dev. of facet slope angle σ", _KINK)
_ALBEDO = ParameterSpec("albedo", 0.0, 1.0, 0.5, "1", "facet albedo ρ", _KINK)


def _tan(x: Tensor) -> Tensor:
    # tan of an angle in [0, π/2]; floored cosine keeps grazing finite
    return torch.sin(x) / torch.cos(x).clamp_min(tiny(x))


def _oren_nayar(d: Directions, roughness: Tensor, albedo: Tensor) -> Tensor:
    # L = ρ cos θ_i/π (C1 + C2 c tan β + C3 (1 − |c|) tan((α + β)/2) + L2/ρ): each σ-term is a function of σ
    # times one of the angles alone, so L is a sum of four angle terms with coefficients from σ and ρ
    s2 = roughness * roughness
    alpha = torch.maximum(d.theta_i, d.theta_s)
    beta = torch.minimum(d.theta_i, d.theta_s)
    c = -d.cos_phi                       # cos(φ_r − φ_i), 0 = retro side (conventions: Angles and frames)
    lam = d.cos_i / math.pi
    b2 = 2.0 * beta / math.pi
    sin_alpha = torch.sin(alpha)
    c2 = torch.where(c >= 0, sin_alpha, sin_alpha - b2 ** 3)
    c3 = (4.0 * alpha * beta / math.pi ** 2) ** 2
    angles = (lam, lam * (c * c2 * _tan(beta)), lam * ((1.0 - c.abs()) * c3 * _tan(0.5 * (alpha + beta))),
              lam * (1.0 - c * b2 * b2))
    k = s2 / (s2 + 0.09)
    coefficients = (albedo * (1.0 - 0.5 * s2 / (s2 + 0.33)), albedo * (0.45 * k), albedo * (0.125 * k),
                    0.17 * albedo * albedo * s2 / (s2 + 0.13))
    L = coefficients[0] * angles[0]
    for w, a in zip(coefficients[1:], angles[1:]):
        L = torch.addcmul(L, w, a)
    # The qualitative model's forward-scattering term (c < 0) can push L1 below zero
    # at grazing angles for large σ; radiance is floored at zero there.
    return L.clamp_min(0.0)


def oren_nayar_radiance(theta_i, theta_s, phi_s, roughness, albedo, *, check: bool = True) -> Tensor:
    """Oren–Nayar radiance for unit irradiance; σ (``roughness``) in radians.

    σ = 0 gives Lambert exactly. All arguments broadcast. Where the model's
    forward-scattering correction would make the radiance negative (grazing
    angles, large σ) it is floored at 0. ``roughness`` outside [0, π], ``albedo``
    outside [0, 1], NaN or angles outside [0, π/2] raise a ``ValueError`` naming
    the argument; ``check=False`` skips the checks (hot paths).

    Example:
        >>> round(float(oren_nayar_radiance(0.3, 0.5, 0.0, 0.0, 1.0)), 6)  # = cos(0.3)/π
        0.304093
    """
    d = Directions.from_angles(theta_i, theta_s, phi_s, check=check)
    roughness = as_tensor(roughness, "roughness", like=d.cos_i)
    albedo = as_tensor(albedo, "albedo", like=d.cos_i)
    if check:
        check_parameter(roughness, _ROUGHNESS)
        check_parameter(albedo, _ALBEDO)
    return _oren_nayar(d, roughness, albedo)


class OrenNayar(ScatteringModel):
    """Oren–Nayar model: roughness σ (radians, the thesis quotes 0–180°) and albedo."""

    registry_name = "oren-nayar"
    specs = (_ROUGHNESS, _ALBEDO)

    def evaluate(self, params, d: Directions) -> Tensor:
        return _oren_nayar(d, params["roughness"], params["albedo"])
