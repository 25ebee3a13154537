"""Jensen et al.'s dipole BSSRDF approximation as a multiple-scattering BRDF (conventions: The comparison models)."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .._checks import as_tensor, tiny
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec, check_parameter
from .transmission import refracted_cosine, transmission

_SIGMA_S = ParameterSpec("sigma_s", 0.01, 1.0, 0.5, "1/mm", "reduced scattering coefficient σ_s'")
_SIGMA_A = ParameterSpec("sigma_a", 0.01, 1.0, 0.1, "1/mm", "absorption coefficient σ_a")
_ETA = ParameterSpec("eta", 1.0, 2.5, 1.3, "1", "relative refractive index η")


def diffuse_reflectance(sigma_s: Tensor, sigma_a: Tensor, eta: Tensor) -> Tensor:
    """Total diffuse reflectance R_d (thesis eq 3.15, without its 1/π)."""
    albedo = sigma_s / (sigma_s + sigma_a)
    f_dr = -1.440 / eta ** 2 + 0.710 / eta + 0.668 + 0.0636 * eta
    a = (1.0 + f_dr) / (1.0 - f_dr)
    root = torch.sqrt((3.0 * (1.0 - albedo)).clamp_min(tiny(albedo)))
    return 0.5 * albedo * (1.0 + torch.exp(-4.0 / 3.0 * a * root)) * torch.exp(-root)


def _jensen(d: Directions, sigma_s, sigma_a, eta) -> Tensor:
    rd = diffuse_reflectance(sigma_s, sigma_a, eta)
    eps = tiny(d.cos_i)
    inv_n2 = (eta * eta).reciprocal()
    t_in = transmission(d.cos_i, refracted_cosine(d.sin_i, inv_n2, eps), eta)
    t_io = t_in.square() if d.same else t_in * transmission(d.cos_s, refracted_cosine(d.sin_s, inv_n2, eps), eta)
    return t_io * (rd * (d.cos_i / math.pi))


def jensen_radiance(theta_i, theta_s, phi_s, sigma_s, sigma_a, eta, *, check: bool = True) -> Tensor:
    """L = F_t(θ_i) R_d F_t(θ_s) cos θ_i / π. All arguments broadcast.

    Only the apparent albedo α' = σ_s/(σ_s + σ_a) enters, and only as a scale.
    Parameters outside :class:`JensenDiffuse`'s bounds, NaN or angles outside
    [0, π/2] raise a ``ValueError`` naming the argument; ``check=False`` skips
    the checks (hot paths).

    Example:
        >>> float(jensen_radiance(0.2, 0.3, 0.0, 1.0, 0.1, 1.3)) > 0
        True
    """
    d = Directions.from_angles(theta_i, theta_s, phi_s, check=check)
    named = ((_SIGMA_S, sigma_s), (_SIGMA_A, sigma_a), (_ETA, eta))
    p = [as_tensor(v, spec.name, like=d.cos_i) for spec, v in named]
    if check:
        for (spec, _), t in zip(named, p):
            check_parameter(t, spec)
    return _jensen(d, *p)


class JensenDiffuse(ScatteringModel):
    """Jensen's diffuse BSSRDF term with Fresnel transmission at both ends.

    σ_s and σ_a are identified only through α' and only from calibrated data.
    """

    registry_name = "jensen"
    specs = (_SIGMA_S, _SIGMA_A, _ETA)
    scale_only = frozenset({"sigma_s", "sigma_a"})

    def identifiability_notes(self, normalization: str) -> list[str]:
        note = "sigma_s and sigma_a enter only through alpha' = sigma_s/(sigma_s + sigma_a)"
        if normalization == "none":
            return [note + ": their individual values are not identified (see alpha_prime)"]
        return [note + f", which only scales the radiance: with {normalization!r} normalization only eta is fitted"]

    def summaries(self, params):
        return {"alpha_prime": params["sigma_s"] / (params["sigma_s"] + params["sigma_a"])}

    def evaluate(self, params, d: Directions) -> Tensor:
        return _jensen(d, params["sigma_s"], params["sigma_a"], params["eta"])
