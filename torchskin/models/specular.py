"""A Beckmann microfacet lobe with Fresnel reflectance: the surface reflection that a
co-polarized flash image adds to the diffuse body reflection (the light stage's specular)."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .._checks import as_tensor
from ..optics.fresnel import unpolarized_from_cos
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec

# the lobe divides by cos θ_s and by cos⁴ θ_h: floors keep grazing directions finite
_COS_FLOOR = 1e-6


def _beckmann(d: Directions, albedo: Tensor, roughness: Tensor, n: Tensor) -> Tensor:
    # with the light at azimuth 0 and φ_s measured from the mirror azimuth (φ_s = 0 is the
    # specular plane, forward), the half vector h = l + v has tangential part
    # (sin θ_i − sin θ_s cos φ_s, −sin θ_s sin φ_s) and normal part cos θ_i + cos θ_s
    h_z = (d.cos_i + d.cos_s).clamp_min(_COS_FLOOR)
    h_t2 = (d.sin_i ** 2 + d.sin_s ** 2 - 2 * d.sin_i * d.sin_s * d.cos_phi).clamp_min(0)
    tan2 = h_t2 / h_z ** 2
    cos_h2 = 1 / (1 + tan2)
    m2 = roughness ** 2
    D = torch.exp(-tan2 / m2) * cos_h2 ** -2 / (math.pi * m2)
    # l·v = cos θ_i cos θ_s − sin θ_i sin θ_s cos φ_s; the Fresnel angle is half the angle between l and v
    l_dot_v = d.cos_i * d.cos_s - d.sin_i * d.sin_s * d.cos_phi
    cos_d = torch.sqrt(((1 + l_dot_v) / 2).clamp_min(_COS_FLOOR ** 2))
    F = unpolarized_from_cos(cos_d.clamp(max=1.0), n)
    L = albedo * D * F / (4 * d.cos_s.clamp_min(_COS_FLOOR))
    return torch.where(d.cos_i > 0, L, torch.zeros_like(L))


def beckmann_specular_radiance(theta_i, theta_s, phi_s, albedo, roughness, n) -> Tensor:
    """Radiance of a Beckmann lobe, L = ρ_s D(θ_h) F(θ_d; n) / (4 cos θ_s), zero for θ_i ≥ 90°.

    D(θ_h) = exp(−tan²θ_h / m²) / (π m² cos⁴θ_h) with m the rms microfacet slope; F the
    unpolarized Fresnel reflectance at the angle θ_d between the light and the half vector.
    Beckmann angles (θ_i, θ_s, φ_s) with φ_s = 0 the mirror direction; all arguments broadcast.
    L / cos θ_i is symmetric in θ_i and θ_s (reciprocity).

    Example:
        >>> L = beckmann_specular_radiance(torch.tensor([0.3, 0.3]), torch.tensor([0.3, 0.6]), 0.0, 0.1, 0.3, 1.38)
        >>> bool(L[0] > L[1] > 0)   # brightest in the mirror direction
        True
    """
    d = Directions.from_angles(theta_i, theta_s, phi_s)
    like = d.cos_i
    return _beckmann(d, as_tensor(albedo, "albedo", like=like), as_tensor(roughness, "roughness", like=like),
                     as_tensor(n, "n", like=like))


class BeckmannSpecular(ScatteringModel):
    """Beckmann microfacet specular lobe (module form of :func:`beckmann_specular_radiance`).

    ================  ===========  =======  =====  ==============================================
    parameter         bounds       default  unit   meaning
    ================  ===========  =======  =====  ==============================================
    ``albedo``        [0, 1]       0.08     1      specular albedo ρ_s (a pure scale)
    ``roughness``     [0.02, 1]    0.3      1      rms microfacet slope m (smooth in m)
    ``n``             [1, 2.5]     1.38     1      refractive index in the Fresnel term
    ================  ===========  =======  =====  ==============================================

    All parameters are differentiable; the lobe is continuous in the angles except at
    θ_i = 90° (the light passes below the horizon, the radiance drops to 0).

    Example:
        >>> m = BeckmannSpecular(roughness=0.2)
        >>> bool(m(torch.tensor([0.4]), torch.tensor([0.4]), torch.tensor([0.0])) > 0)
        True
    """

    registry_name = "beckmann-specular"
    specs = (
        ParameterSpec("albedo", 0.0, 1.0, 0.08, "1", "specular albedo ρ_s"),
        ParameterSpec("roughness", 0.02, 1.0, 0.3, "1", "rms microfacet slope m"),
        ParameterSpec("n", 1.0, 2.5, 1.38, "1", "refractive index"),
    )
    scale_only = frozenset({"albedo"})

    def evaluate(self, params, d: Directions) -> Tensor:
        return _beckmann(d, params["albedo"], params["roughness"], params["n"])
