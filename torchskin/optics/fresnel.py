"""Fresnel reflection and Snell refraction for a smooth dielectric boundary (conventions: Fresnel and Snell).

Everything is computed from the amplitude form with cosines, so normal incidence
(where the sin/tan form of thesis eq 3.7 is 0/0) and grazing incidence are exact,
and total internal reflection (TIR) returns reflectance 1 with finite gradients.
"""
from __future__ import annotations

import torch
from torch import Tensor

from .._checks import tiny
from ._arguments import angle_and_index


def _cos_transmitted(cos_i: Tensor, n_rel: Tensor) -> tuple[Tensor, Tensor]:
    """cos of the refracted angle (floored to stay differentiable) and the TIR mask."""
    sin2_t = (1.0 - cos_i * cos_i) / (n_rel * n_rel)
    tir = sin2_t >= 1.0
    cos_t = torch.sqrt(torch.clamp(1.0 - sin2_t, min=tiny(cos_i)))
    return cos_t, tir


def amplitudes_from_cos(cos_i: Tensor, n_rel: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(r_s, r_p, tir)`` from the cosine of incidence; no input checks (hot path)."""
    cos_t, tir = _cos_transmitted(cos_i, n_rel)
    eps = tiny(cos_i)
    r_s = (cos_i - n_rel * cos_t) / (cos_i + n_rel * cos_t).clamp_min(eps)
    r_p = (n_rel * cos_i - cos_t) / (n_rel * cos_i + cos_t).clamp_min(eps)
    return r_s, r_p, tir


def reflectances_from_cos(cos_i: Tensor, n_rel: Tensor) -> tuple[Tensor, Tensor]:
    """``(R_s, R_p)`` from the cosine of incidence; no input checks (hot path)."""
    r_s, r_p, tir = amplitudes_from_cos(cos_i, n_rel)
    one = torch.ones_like(r_s)
    return torch.where(tir, one, r_s * r_s), torch.where(tir, one, r_p * r_p)


def unpolarized_from_cos(cos_i: Tensor, n_rel: Tensor) -> Tensor:
    """½(R_s + R_p) from the cosine of incidence; no input checks (hot path)."""
    rs, rp = reflectances_from_cos(cos_i, n_rel)
    return 0.5 * (rs + rp)


def fresnel_amplitudes(theta, n_rel) -> tuple[Tensor, Tensor]:
    """Amplitude reflection coefficients ``(r_s, r_p)`` (thesis eq 4.1–4.2).

    Args:
        theta: incidence angle in radians, ``[0, π/2]``, any shape.
        n_rel: relative index n_t / n_i (> 0), broadcastable to ``theta``.

    Returns:
        ``(r_s, r_p)`` with the broadcast shape. Under TIR the coefficients are
        complex of modulus 1; their modulus 1 is returned.

    Example:
        >>> r_s, r_p = fresnel_amplitudes(torch.tensor(0.0), 1.5)
        >>> round(float(r_s), 4), round(float(r_p), 4)
        (-0.2, 0.2)
    """
    theta, n_rel = angle_and_index(theta, n_rel, "n_rel", min_index=1e-6)
    r_s, r_p, tir = amplitudes_from_cos(torch.cos(theta), n_rel)
    one = torch.ones_like(r_s)
    return torch.where(tir, one, r_s), torch.where(tir, one, r_p)


def fresnel_reflectances(theta, n_rel) -> tuple[Tensor, Tensor]:
    """Power reflectances ``(R_s, R_p)``; both 1 under TIR; ``R_p = 0`` at Brewster's angle.

    Example:
        >>> R_s, R_p = fresnel_reflectances(torch.atan(torch.tensor(1.5)), 1.5)
        >>> float(R_p) < 1e-12
        True
    """
    theta, n_rel = angle_and_index(theta, n_rel, "n_rel", min_index=1e-6)
    return reflectances_from_cos(torch.cos(theta), n_rel)


def fresnel(theta, n_rel) -> Tensor:
    """Unpolarized Fresnel reflectance f(θ, r) = ½(R_s + R_p) (thesis eq 3.7–3.8).

    Normal incidence gives ((r−1)/(r+1))², TIR gives 1.

    Example:
        >>> round(float(fresnel(0.0, 1.5)), 6)
        0.04
    """
    theta, n_rel = angle_and_index(theta, n_rel, "n_rel", min_index=1e-6)
    return unpolarized_from_cos(torch.cos(theta), n_rel)


def snell(theta, n_rel) -> tuple[Tensor, Tensor]:
    """Refraction angle by Snell's law, ``sin θ_t = sin θ / n_rel``, and the TIR mask.

    Under TIR the returned angle is π/2 (grazing) and the mask is True.

    Example:
        >>> t, tir = snell(torch.tensor(0.5), 1.0)
        >>> round(float(t), 6), bool(tir)
        (0.5, False)
    """
    theta, n_rel = angle_and_index(theta, n_rel, "n_rel", min_index=1e-6)
    cos_t, tir = _cos_transmitted(torch.cos(theta), n_rel)
    sin_t = torch.clamp(torch.sin(theta) / n_rel, max=1.0)
    return torch.atan2(sin_t, cos_t), tir
