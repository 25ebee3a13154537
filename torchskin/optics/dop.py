"""Degree of polarization of specular, diffuse and mixed reflection against angle (conventions: Polarization)."""
from __future__ import annotations

import torch
from torch import Tensor

from .._checks import as_tensor, check_range, tiny
from ._arguments import angle_and_index
from .fresnel import reflectances_from_cos


def specular_dop_from_cos(cos_i: Tensor, n: Tensor) -> Tensor:
    rs, rp = reflectances_from_cos(cos_i, n)
    return (rs - rp) / (rs + rp).clamp_min(tiny(cos_i))


def diffuse_dop_from_angle(cos_e: Tensor, sin_e: Tensor, n: Tensor) -> Tensor:
    # (R_s − R_p)/(2 − R_s − R_p) = (T_p − T_s)/(T_p + T_s); by reciprocity the
    # transmissions are those of air → medium at the emission angle, and their
    # common factor 4 n cos θ cos θ_t cancels, which keeps grazing exit (0/0 in
    # the reflectance form) exact.
    cos_e = cos_e.clamp_min(0.0)
    sin_t = sin_e / n
    cos_t = torch.sqrt((1.0 - sin_t * sin_t).clamp_min(tiny(sin_e)))
    a = (cos_e + n * cos_t) ** 2
    b = (n * cos_e + cos_t) ** 2
    return (a - b) / (a + b)


def specular_dop(theta, n) -> Tensor:
    """ρ_s = (R_s − R_p)/(R_s + R_p) of light reflected at incidence θ from index n.

    Args:
        theta: incidence angle, radians in ``[0, π/2]``.
        n: refractive index (≥ 1), broadcastable to ``theta``.

    Example:
        >>> float(specular_dop(torch.atan(torch.tensor(1.5)), 1.5))  # Brewster: fully polarized
        1.0
    """
    theta, n = angle_and_index(theta, n)
    return specular_dop_from_cos(torch.cos(theta), n)


def diffuse_dop(theta, n) -> Tensor:
    """ρ_d of light leaving a medium of index n at emission angle θ (Fresnel transmission).

    Evaluated at the internal angle θ' = asin(sin θ / n) with relative index 1/n:
    ρ_d = (R_s − R_p)/(2 − R_s − R_p).

    Example:
        >>> float(diffuse_dop(0.0, 1.5))
        0.0
    """
    theta, n = angle_and_index(theta, n)
    return diffuse_dop_from_angle(torch.cos(theta), torch.sin(theta), n)


def diffuse_dop_closed_form(theta, n) -> Tensor:
    """The closed form of :func:`diffuse_dop` (Atkinson & Hancock), for checking it.

    (n − 1/n)² sin²θ / (2 + 2n² − (n + 1/n)² sin²θ + 4 cos θ √(n² − sin²θ))
    """
    theta, n = angle_and_index(theta, n)
    s2 = torch.sin(theta) ** 2
    num = (n - 1.0 / n) ** 2 * s2
    den = 2 + 2 * n * n - (n + 1.0 / n) ** 2 * s2 + 4 * torch.cos(theta) * torch.sqrt(n * n - s2)
    return num / den


def mixed_dop_from_angle(cos_t: Tensor, sin_t: Tensor, n: Tensor, diffuse_fraction: Tensor) -> Tensor:
    """:func:`mixed_dop` from the cosine and sine of the angle; no input checks (hot path)."""
    rs = specular_dop_from_cos(cos_t, n)
    rd = diffuse_dop_from_angle(cos_t, sin_t, n)
    return ((1 - diffuse_fraction) * rs - diffuse_fraction * rd).abs()


def mixed_dop(theta, n, diffuse_fraction) -> Tensor:
    """Zhang–Hancock mixture (eq 4.5 as restated in the conventions: Polarization): ρ = |L_s ρ_s − L_d ρ_d|, L_s = 1 − L_d.

    The specular part is polarized perpendicular to the plane of incidence and the
    diffuse part parallel to it, so their Stokes vectors subtract. ρ_s at L_d = 0,
    ρ_d at L_d = 1.

    Args:
        theta: angle in radians, ``[0, π/2]``.
        n: refractive index (≥ 1), broadcastable to ``theta``.
        diffuse_fraction: L_d in ``[0, 1]``, broadcastable to ``theta``.

    Example:
        >>> t = torch.tensor(0.6, dtype=torch.float64)
        >>> bool(torch.isclose(mixed_dop(t, 1.4, 0.0), specular_dop(t, 1.4)))
        True
    """
    theta, n = angle_and_index(theta, n)
    ld = check_range(as_tensor(diffuse_fraction, "diffuse_fraction", like=theta), "diffuse_fraction", 0.0, 1.0)
    return mixed_dop_from_angle(torch.cos(theta), torch.sin(theta), n, ld)
