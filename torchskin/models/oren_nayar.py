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
    s2 = roughness * roughness
    alpha = torch.maximum(d.theta_i, d.theta_s)
    beta = torch.minimum(d.theta_i, d.theta_s)
    c = -d.cos_phi                       # cos(φ_r − φ_i), 0 = retro side (conventions: Angles and frames)
    c1 = 1.0 - 0.5 * s2 / (s2 + 0.33)
    k2 = 0.45 * s2 / (s2 + 0.09)
    c2 = torch.where(c >= 0, k2 * torch.sin(alpha), k2 * (torch.sin(alpha) - (2.0 * beta / math.pi) ** 3))
    c3 = 0.125 * s2 / (s2 + 0.09) * (4.0 * alpha * beta / math.pi ** 2) ** 2
    l1 = c1 + c * c2 * _tan(beta) + (1.0 - c.abs()) * c3 * _tan(0.5 * (alpha + beta))
    l2 = 0.17 * albedo * s2 / (s2 + 0.13) * (1.0 - c * (2.0 * beta / math.pi) ** 2)
    # The qualitative model's forward-scattering term (c < 0) can push L1 below zero
    # at grazing angles for large σ; radiance is floored at zero there.
    return (albedo * d.cos_i / math.pi * (l1 + l2)).clamp_min(0.0)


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
