"""Trigonometry of a set of measurement directions, computed once and shared by models."""
from __future__ import annotations

from typing import NamedTuple

import math

import torch
from torch import Tensor

from .._checks import as_tensor, check_angles, check_finite


class Directions(NamedTuple):
    """Beckmann-frame angles with their sines and cosines (all broadcastable).

    Zenith cosines are floored at 0 so that θ = π/2 in float32 (whose cosine
    rounds to −4e-8) stays a grazing, not a below-horizon, direction.
    """

    theta_i: Tensor
    theta_s: Tensor
    cos_i: Tensor
    sin_i: Tensor
    cos_s: Tensor
    sin_s: Tensor
    cos_phi: Tensor

    @classmethod
    def from_angles(cls, theta_i, theta_s, phi_s, like: Tensor | None = None, check: bool = True) -> "Directions":
        ti = as_tensor(theta_i, "theta_i", like=like)
        ts = as_tensor(theta_s, "theta_s", like=ti)
        ps = as_tensor(phi_s, "phi_s", like=ti)
        if check:
            check_angles(ti, "theta_i")
            check_angles(ts, "theta_s")
            check_finite(ps, "phi_s")
        half_pi = math.pi / 2
        ti = ti.clamp(0.0, half_pi)
        ts = ts.clamp(0.0, half_pi)
        return cls(ti, ts, torch.cos(ti).clamp_min(0.0), torch.sin(ti),
                   torch.cos(ts).clamp_min(0.0), torch.sin(ts), torch.cos(ps))

    def shape(self) -> torch.Size:
        return torch.broadcast_shapes(self.cos_i.shape, self.cos_s.shape, self.cos_phi.shape)
