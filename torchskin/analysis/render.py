"""Rendering fitted models on a sphere, for figures like the thesis's 3.14."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from ..data.photometric import sphere_normals
from ..models.base import ScatteringModel


def render_sphere_retro(model: ScatteringModel, size: int = 128) -> Tensor:
    """Radiance image ``(*batch_shape, size, size)``: light and camera along the sphere's axis.

    Every visible point is then seen in retro-reflection: θ_i = θ_s = acos(n_z), φ_s = π.
    """
    normals, mask = sphere_normals(size, dtype=next(model.parameters()).dtype)
    theta = torch.acos(normals[2].clamp(0, 1))[mask]
    with torch.no_grad():
        vals = model(theta, theta, torch.full_like(theta, math.pi))
    img = torch.zeros(*model.batch_shape, size, size, dtype=vals.dtype)
    img[..., mask] = vals
    return img
