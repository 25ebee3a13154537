"""Trigonometry of a set of measurement directions, computed once and shared by models."""
from __future__ import annotations

from typing import NamedTuple

import math

import torch
from torch import Tensor

from .._checks import as_tensor, check_angles, check_finite


def _equal_constants(a: Tensor, b: Tensor) -> bool:
    """Equal values that no gradient flows to (a gradient must reach θ_s and θ_i apart)."""
    return not (a.requires_grad or b.requires_grad) and a.shape == b.shape and bool(torch.equal(a, b))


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
    def from_angles(cls, theta_i, theta_s, phi_s, like: Tensor | None = None, *, check: bool = True) -> "Directions":
        ti = as_tensor(theta_i, "theta_i", like=like)
        ts = as_tensor(theta_s, "theta_s", like=ti)
        ps = as_tensor(phi_s, "phi_s", like=ti)
        if check:
            check_angles(ti, "theta_i")
            check_angles(ts, "theta_s")
            check_finite(ps, "phi_s")
        half_pi = math.pi / 2
        ti = ti.clamp(0.0, half_pi)
        cos_i, sin_i = torch.cos(ti).clamp_min(0.0), torch.sin(ti)
        if ts is not ti and not _equal_constants(ts := ts.clamp(0.0, half_pi), ti):
            return cls(ti, ts, cos_i, sin_i, torch.cos(ts).clamp_min(0.0), torch.sin(ts), torch.cos(ps))
        # θ_s = θ_i (the flash beside the camera): one set of tensors, which models test for with `same`
        return cls(ti, ti, cos_i, sin_i, cos_i, sin_i, torch.cos(ps))

    @property
    def same(self) -> bool:
        """Whether the exitant angles are the incident ones (the same tensors: θ_s = θ_i), so that what a
        model computes for each of them is computed once."""
        return self.cos_s is self.cos_i and self.sin_s is self.sin_i

    def map(self, fn) -> "Directions":
        """``fn`` applied to every tensor (an index, a reshape), once per distinct tensor, so that θ_s = θ_i
        stays :attr:`same`."""
        done: dict[int, Tensor] = {}
        for t in self:
            if id(t) not in done:
                done[id(t)] = fn(t)
        return Directions(*[done[id(t)] for t in self])

    def shape(self) -> torch.Size:
        return torch.broadcast_shapes(self.cos_i.shape, self.cos_s.shape, self.cos_phi.shape)
