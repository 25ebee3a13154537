"""Angles in the Beckmann tangent-plane frame (conventions: Angles and frames).

The source sits at azimuth π; the viewer at zenith θ_s and azimuth φ_s, with
φ_s = 0 the forward (specular) plane and φ_s = π retro-reflection.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .._checks import as_tensor, broadcast, check_finite, check_shape, tiny

TWO_PI = 2.0 * math.pi


def _safe_norm(v: Tensor) -> Tensor:
    # floored so that gradients stay finite where a projection vanishes (θ = 0)
    return torch.sqrt((v * v).sum(-1).clamp_min(tiny(v)))


def _angle_between(a: Tensor, b: Tensor) -> Tensor:
    """Angle in ``[0, π]`` between vectors, exact at 0 and with finite gradients.

    atan2(|a×b|, a·b) is accurate near 0 and π where acos is not; the double
    ``where`` keeps the gradient of the norm finite when a×b vanishes, and a
    zero vector (a degenerate projection) yields π/2.
    """
    c = torch.linalg.cross(a, b, dim=-1)
    s2 = (c * c).sum(-1)
    dot = (a * b).sum(-1)
    nonzero = s2 > 0
    sin = torch.where(nonzero, torch.sqrt(torch.where(nonzero, s2, torch.ones_like(s2))), torch.zeros_like(s2))
    degenerate = (~nonzero) & (dot == 0)
    dot = torch.where(degenerate, torch.zeros_like(dot), dot)
    sin = torch.where(degenerate, torch.ones_like(sin), sin)
    return torch.atan2(sin, dot)


def beckmann_angles(normal: Tensor, light: Tensor, view: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(θ_i, θ_s, φ_s) from unit normal, light and view vectors (all pointing away).

    Angles use atan2 of cross and dot products rather than acos, so values are
    exact and gradients finite at θ = 0; there φ_s is arbitrary (the models do
    not depend on it) and comes out as π/2.

    Args:
        normal, light, view: ``(..., 3)`` broadcastable; need not be normalized.

    Returns:
        ``theta_i, theta_s, phi_s`` of the broadcast batch shape, φ_s in ``[0, π]``.

    Example:
        >>> n = torch.tensor([0., 0., 1.]); l = torch.tensor([1., 0., 1.]); v = torch.tensor([-1., 0., 1.])
        >>> [round(float(a), 4) for a in beckmann_angles(n, l, v)]  # mirror direction
        [0.7854, 0.7854, 0.0]
    """
    named = []
    for name, t in (("normal", normal), ("light", light), ("view", view)):
        t = check_finite(check_shape(as_tensor(t, name), name, last=(3,)), name)
        named.append((name, t))
    normal, light, view = broadcast(*named)
    normal = normal / _safe_norm(normal).unsqueeze(-1)
    light = light / _safe_norm(light).unsqueeze(-1)
    view = view / _safe_norm(view).unsqueeze(-1)
    theta_i = _angle_between(normal, light)
    theta_s = _angle_between(normal, view)
    nl = (normal * light).sum(-1, keepdim=True)
    nv = (normal * view).sum(-1, keepdim=True)
    proj_l = -light + nl * normal          # projection of −L on the tangent plane
    proj_v = view - nv * normal
    phi_s = _angle_between(proj_l, proj_v)
    return theta_i, theta_s, phi_s


def wrap_azimuth(phi: Tensor) -> Tensor:
    """Wrap an azimuth to ``[0, 2π)``."""
    return torch.remainder(phi, TWO_PI)


def from_sample_frame(theta_v, phi_v, theta_i, phi_i) -> tuple[Tensor, Tensor, Tensor]:
    """CUReT-style sample-frame angles → Beckmann (θ_i, θ_s, φ_s).

    θ_s = θ_v and φ_s = φ_v − φ_i + π, wrapped to ``[0, 2π)``.

    Example:
        >>> ti, ts, ps = from_sample_frame(0.5, math.pi, 0.5, 0.0)   # mirror
        >>> round(float(ps), 6) in (0.0, round(TWO_PI, 6))
        True
    """
    tv = as_tensor(theta_v, "theta_v")
    pv, ti, pi_ = (as_tensor(x, n, like=tv) for x, n in ((phi_v, "phi_v"), (theta_i, "theta_i"), (phi_i, "phi_i")))
    tv, pv, ti, pi_ = broadcast(("theta_v", tv), ("phi_v", pv), ("theta_i", ti), ("phi_i", pi_))
    return ti, tv, wrap_azimuth(pv - pi_ + math.pi)


def from_relative_azimuth(theta_i, theta_v, phi_rel) -> tuple[Tensor, Tensor, Tensor]:
    """UTIA-style relative azimuth (0 = retro, the thesis's |φ_i − φ_v|) → Beckmann angles.

    φ_s = π − φ_rel, wrapped to ``[0, 2π)``.
    """
    ti = as_tensor(theta_i, "theta_i")
    tv, pr = as_tensor(theta_v, "theta_v", like=ti), as_tensor(phi_rel, "phi_rel", like=ti)
    ti, tv, pr = broadcast(("theta_i", ti), ("theta_v", tv), ("phi_rel", pr))
    return ti, tv, wrap_azimuth(math.pi - pr)


def direction(theta, phi) -> Tensor:
    """Unit vector ``(..., 3)`` at zenith θ and azimuth φ (z along the normal)."""
    theta = as_tensor(theta, "theta")
    phi = as_tensor(phi, "phi", like=theta)
    theta, phi = broadcast(("theta", theta), ("phi", phi))
    st = torch.sin(theta)
    return torch.stack((st * torch.cos(phi), st * torch.sin(phi), torch.cos(theta)), -1)


def is_specular(theta_i: Tensor, theta_s: Tensor, phi_s: Tensor, tol: float = 1e-3) -> Tensor:
    """True where the viewer is in the mirror direction of the source (angular tolerance ``tol``).

    Computed from the directions, so it holds at θ = 0 where φ_s is meaningless.
    """
    light = direction(theta_i, torch.full_like(torch.as_tensor(theta_i), math.pi))
    view = direction(theta_s, phi_s)
    mirror = light * torch.tensor([-1.0, -1.0, 1.0], dtype=light.dtype, device=light.device)
    return (view * mirror).sum(-1) >= math.cos(tol)
