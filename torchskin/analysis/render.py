"""Rendering fitted models on a sphere, for figures like the thesis's 3.14."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from ..models.base import ScatteringModel


def sphere_normals(size: int = 128, dtype=torch.float64) -> tuple[Tensor, Tensor]:
    """Unit normals ``(3, size, size)`` of a sphere seen along its axis, and its mask."""
    c = (torch.arange(size, dtype=dtype) + 0.5) / size * 2 - 1
    y, x = torch.meshgrid(-c, c, indexing="ij")
    r2 = x * x + y * y
    mask = r2 < 1
    z = torch.sqrt((1 - r2).clamp_min(0))
    return torch.stack((x, y, z)) * mask, mask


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
