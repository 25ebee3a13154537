"""Lambert's law, the baseline every other model must beat (SPEC §4)."""
from __future__ import annotations

import math

from torch import Tensor

from .._checks import as_tensor
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec


def lambertian_radiance(theta_i, theta_s, phi_s, albedo) -> Tensor:
    """L = ρ cos θ_i / π (unit irradiance). All arguments broadcast.

    Example:
        >>> round(float(lambertian_radiance(0.0, 0.3, 0.0, 1.0)), 6)
        0.31831
    """
    d = Directions.from_angles(theta_i, theta_s, phi_s)
    return _lambertian(d, as_tensor(albedo, "albedo", like=d.cos_i))


def _lambertian(d: Directions, albedo: Tensor) -> Tensor:
    return albedo * d.cos_i / math.pi


class Lambertian(ScatteringModel):
    """Lambertian reflector.

    Example:
        >>> m = Lambertian(batch_shape=(2,), albedo=0.5)
        >>> m(torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(2, 3)).shape
        torch.Size([2, 3])
    """

    registry_name = "lambertian"
    specs = (ParameterSpec("albedo", 0.0, 1.0, 0.5, "1", "diffuse albedo ρ"),)
    scale_only = frozenset({"albedo"})

    def evaluate(self, params, d: Directions) -> Tensor:
        return _lambertian(d, params["albedo"])
