"""Polarization imaging (thesis ch. 4, conventions: Polarization): the measured DOP of a co/cross pair, Stokes
parameters, and the polarization sensor's 2×2 mosaic.

The DOP models against angle are in :mod:`torchskin.optics.dop`, their fit in
:mod:`torchskin.capture.dop_fit`, the thesis's range statistics in
:mod:`torchskin.capture.dop_statistics`."""
from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from .._checks import as_tensor, check_finite, check_shape, tiny

# IMX250MZR super-pixel: polarizer angles [[90, 45], [135, 0]] (top-left, top-right / bottom-left, bottom-right)
IMX250MZR = ((90, 45), (135, 0))
ANGLES = (0, 45, 90, 135)


def dop_from_pair(co, cross, min_total: float = 1e-6) -> tuple[Tensor, Tensor]:
    """ρ = (I_max − I_min)/(I_max + I_min) from co- and cross-polarized images (eq 4.4).

    Returns ``(dop, valid)``; pixels with I_max + I_min ≤ ``min_total`` are invalid (DOP 0).
    """
    co = check_finite(as_tensor(co, "co"), "co")
    cross = check_finite(as_tensor(cross, "cross", like=co), "cross")
    if co.shape != cross.shape:
        raise ValueError(f"cross: expected the shape of co {tuple(co.shape)}, got {tuple(cross.shape)}")
    total = co + cross
    valid = total > min_total
    dop = torch.where(valid, (co - cross) / total.clamp_min(tiny(total)), torch.zeros_like(total))
    return dop.clamp(-1, 1), valid


class Stokes(NamedTuple):
    s0: Tensor
    s1: Tensor
    s2: Tensor

    @property
    def dop(self) -> Tensor:
        """Degree of linear polarization sqrt(S1² + S2²)/S0, in [0, 1]."""
        return (torch.sqrt(self.s1 ** 2 + self.s2 ** 2) / self.s0.clamp_min(tiny(self.s0))).clamp(0, 1)

    @property
    def aolp(self) -> Tensor:
        """Angle of linear polarization ½ atan2(S2, S1), radians in (−π/2, π/2]."""
        return 0.5 * torch.atan2(self.s2, self.s1)


def stokes(i0, i45, i90, i135) -> Stokes:
    """Linear Stokes vector from images behind polarizers at 0°, 45°, 90° and 135° (conventions: Polarization)."""
    i0 = check_finite(as_tensor(i0, "i0"), "i0")
    rest = [check_finite(as_tensor(v, n, like=i0), n) for n, v in (("i45", i45), ("i90", i90), ("i135", i135))]
    i45, i90, i135 = rest
    return Stokes((i0 + i45 + i90 + i135) / 2, i0 - i90, i45 - i135)


def _offsets(layout) -> dict[int, tuple[int, int]]:
    return {layout[r][c]: (r, c) for r in range(2) for c in range(2)}


def mosaic(images: Tensor, layout=IMX250MZR) -> Tensor:
    """``(B, 4, H, W)`` images at 0/45/90/135° → raw sensor frame ``(B, 1, 2H, 2W)``."""
    check_shape(images, "images", ndim=4, last=(4, None, None))
    B, _, H, W = images.shape
    raw = images.new_zeros(B, 1, 2 * H, 2 * W)
    for k, angle in enumerate(ANGLES):
        r, c = _offsets(layout)[angle]
        raw[:, 0, r::2, c::2] = images[:, k]
    return raw


def demosaic(raw, layout=IMX250MZR, mode: str = "superpixel") -> Tensor:
    """Raw polarization frame ``(H, W)`` or ``(B, 1, H, W)`` → ``(B, 4, ·, ·)`` at 0/45/90/135°.

    ``superpixel``: one value per 2×2 block, half resolution, no interpolation.
    ``bilinear``: full resolution, each angle's samples interpolated bilinearly
    (a separable [½, 1, ½] kernel over the zero-filled sub-lattice).
    """
    raw = as_tensor(raw, "raw")
    if raw.dim() == 2:
        raw = raw[None, None]
    check_shape(raw, "raw", ndim=4, last=(1, None, None))
    if raw.shape[-1] % 2 or raw.shape[-2] % 2:
        raise ValueError(f"raw: height and width must be even for a 2×2 mosaic, got {tuple(raw.shape[-2:])}")
    offs = _offsets(layout)
    if mode == "superpixel":
        return torch.stack([raw[:, 0, offs[a][0]::2, offs[a][1]::2] for a in ANGLES], 1)
    if mode != "bilinear":
        raise ValueError(f"mode: expected 'superpixel' or 'bilinear', got {mode!r}")
    k1 = torch.tensor([0.5, 1.0, 0.5], dtype=raw.dtype, device=raw.device)
    kernel = (k1[:, None] * k1[None, :]).view(1, 1, 3, 3)
    out = []
    for a in ANGLES:
        sparse = torch.zeros_like(raw)
        r, c = offs[a]
        sparse[..., r::2, c::2] = raw[..., r::2, c::2]
        out.append(F.conv2d(F.pad(sparse, (1, 1, 1, 1), mode="reflect"), kernel)[:, 0])
    return torch.stack(out, 1)
