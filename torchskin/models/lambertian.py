"""Lambert's law, the baseline every other model must beat (conventions: The comparison models)."""
from __future__ import annotations

import math

from torch import Tensor

from .._checks import as_tensor
from .base import ScatteringModel
from .directions import Directions
from .parameters import ParameterSpec, check_parameter

_ALBEDO = ParameterSpec("albedo", 0.0, 1.0, 0.5, "1", "diffuse albedo ρ")


def lambertian_radiance(theta_i, theta_s, phi_s, albedo, *, check: bool = True) -> Tensor:
    """L = ρ cos θ_i / π (unit irradiance). All arguments broadcast.

    ``albedo`` outside [0, 1], NaN or angles outside [0, π/2] raise a ``ValueError``
    naming the argument; ``check=False`` skips the checks (hot paths).

    Example:
        >>> round(float(lambertian_radiance(0.0, 0.3, 0.0, 1.0)), 6)
        0.31831
    """
    d = Directions.from_angles(theta_i, theta_s, phi_s, check=check)
    albedo = as_tensor(albedo, "albedo", like=d.cos_i)
    if check:
        check_parameter(albedo, _ALBEDO)
    return _lambertian(d, albedo)


def _lambertian(d: Directions, albedo: Tensor) -> Tensor:
    return albedo * (d.cos_i / math.pi)


class Lambertian(ScatteringModel):
    """Lambertian reflector.

    Example:
        >>> m = Lambertian(batch_shape=(2,), albedo=0.5)
        >>> m(torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(2, 3)).shape
        torch.Size([2, 3])
    """

    registry_name = "lambertian"
    specs = (_ALBEDO,)
    scale_only = frozenset({"albedo"})

    def evaluate(self, params, d: Directions) -> Tensor:
        return _lambertian(d, params["albedo"])
