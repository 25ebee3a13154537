"""Radiance curves from images by soft (differentiable) angle binning.

A face lit by a flash beside the camera gives, at each pixel, radiance against
θ = the angle between the surface normal and the view/flash direction (conventions: Faces and age).
Hard bins make the curve a step function of the normals; here each pixel adds to
every bin with a Gaussian weight in θ, so the curve is smooth in the normals,
the image and (soft) region masks alike.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from torch.utils.checkpoint import checkpoint

from .._checks import check_finite
from ..protocol import BINS, MAX_ANGLE_DEG, bin_centers

# values of the (B, K, rows, W) bin kernel computed at once: the image is binned in bands of rows,
# so the peak stays near 4 × this many values instead of growing with the image (1.2 GiB of
# kernel alone at 2048² before)
CHUNK_VALUES = 2 ** 22


class SoftCurves(NamedTuple):
    """``radiance (B, R, C, K)``, bin centers ``theta (K,)`` (radians), soft pixel ``count (B, R, K)``,
    and ``valid (B, R, 1, K)`` where the count reaches ``min_count``."""

    radiance: Tensor
    theta: Tensor
    count: Tensor
    valid: Tensor


def _check_images(flash: Tensor, normals: Tensor, masks: Tensor):
    for name, t in (("flash", flash), ("normals", normals), ("region_masks", masks)):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name}: expected a tensor, got {type(t).__name__}")
        if t.dim() != 4:
            raise ValueError(f"{name}: expected 4 dimensions (B, ·, H, W), got shape {tuple(t.shape)}")
    if normals.shape[1] != 3:
        raise ValueError(f"normals: expected shape (B, 3, H, W), got {tuple(normals.shape)}")
    B, H, W = flash.shape[0], flash.shape[-2], flash.shape[-1]
    for name, t in (("normals", normals), ("region_masks", masks)):
        if t.shape[0] != B or t.shape[-2:] != (H, W):
            raise ValueError(f"{name}: expected batch {B} and size {H}×{W} like flash {tuple(flash.shape)}, "
                             f"got {tuple(t.shape)}")
    check_finite(flash, "flash")
    check_finite(normals, "normals")
    check_finite(masks.to(flash.dtype), "region_masks")


def soft_angle_curves(flash: Tensor, normals: Tensor, region_masks: Tensor, bins: int = BINS,
                      max_angle: float = MAX_ANGLE_DEG, width: float | None = None, min_count: float = 1.0,
                      view=(0.0, 0.0, 1.0)) -> SoftCurves:
    """Per-region, per-channel radiance curves against θ with Gaussian bin weights.

    Args:
        flash: ``(B, C, H, W)`` flash image (the radiance).
        normals: ``(B, 3, H, W)`` normal map (x right, y up, z to camera); zero-length
            normals (background) are ignored; lengths are normalized.
        region_masks: ``(B, R, H, W)`` region memberships in [0, 1] (bool or soft).
        bins: number K of bin centers, evenly spread over ``[0, max_angle]`` degrees
            at their midpoints (conventions: Faces and age: 0–70° in 2° bins → 35).
        width: Gaussian σ of a bin in degrees (default half the bin spacing).
        min_count: soft pixel count below which a bin is marked invalid.
        view: the view/flash direction (any non-zero length; normalized).

    Returns:
        :class:`SoftCurves`; radiance is 0 where a bin is empty.

    The image is binned in bands of rows (:data:`CHUNK_VALUES` kernel values at a time), with the
    same result, so the memory stays bounded at any size; with gradients each band is recomputed
    in the backward pass.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1.0
        >>> c = soft_angle_curves(torch.ones(1, 3, 8, 8), n, torch.ones(1, 2, 8, 8), bins=4)
        >>> c.radiance.shape, c.theta.shape, bool(c.valid[0, 0, 0, 0]), bool(c.valid[0, 0, 0, 3])
        (torch.Size([1, 2, 3, 4]), torch.Size([4]), True, False)
    """
    _check_images(flash, normals, region_masks)
    if normals.dtype != flash.dtype:
        raise TypeError(f"flash, normals: expected one floating dtype, got {flash.dtype} and {normals.dtype}; "
                        f"convert one with .to()")
    if bins < 1:
        raise ValueError(f"bins: expected at least 1, got {bins}")
    if not 0 < max_angle <= 90:
        raise ValueError(f"max_angle: expected degrees in (0, 90], got {max_angle}")
    dtype, device = flash.dtype, flash.device
    step = math.radians(max_angle) / bins
    centers = bin_centers(bins, max_angle, dtype=dtype, device=device)
    sigma = math.radians(width) if width is not None else 0.5 * step
    if sigma <= 0:
        raise ValueError(f"width: expected a positive number of degrees, got {width}")
    v = _unit_view(view, dtype, device)
    masks = region_masks.to(dtype)
    rows = max(1, int(CHUNK_VALUES // max(1, flash.shape[0] * bins * flash.shape[-1])))
    track = torch.is_grad_enabled() and any(t.requires_grad for t in (flash, normals, masks))
    count, total = 0, 0
    for top in range(0, flash.shape[-2], rows):
        part = (flash[..., top:top + rows, :], normals[..., top:top + rows, :], masks[..., top:top + rows, :])
        if track:
            # recomputed in the backward pass: the graph keeps no (B, K, H, W) kernel either
            c, t = checkpoint(_binned, *part, v, centers, sigma, use_reentrant=False)
        else:
            c, t = _binned(*part, v, centers, sigma)
        count, total = count + c, total + t
    ok = count >= min_count
    radiance = total / torch.where(ok, count, torch.ones_like(count)).unsqueeze(2)
    radiance = torch.where(ok.unsqueeze(2), radiance, torch.zeros_like(radiance))
    return SoftCurves(radiance, centers, count, ok.unsqueeze(2))


def _unit_view(view, dtype: torch.dtype, device) -> Tensor:
    """The view/flash direction ``(3,)`` of unit length; a one-line error for anything but a finite non-zero 3-vector."""
    v = torch.as_tensor(view, dtype=dtype, device=device)
    if v.shape != (3,) or not bool(torch.isfinite(v).all()) or not float(v.norm()) > 0:
        raise ValueError(f"view: expected a finite non-zero 3-vector (the view/flash direction), got {view!r}")
    return v / v.norm()


def _binned(flash: Tensor, normals: Tensor, masks: Tensor, v: Tensor, centers: Tensor, sigma: float):
    """The soft pixel counts ``(B, R, K)`` and radiance sums ``(B, R, C, K)`` of one band of rows."""
    length2 = (normals * normals).sum(1)                                     # (B, h, W)
    present = length2 > 1e-12
    n = normals / torch.sqrt(torch.where(present, length2, torch.ones_like(length2))).unsqueeze(1)
    cos = torch.einsum("bchw,c->bhw", n, v)
    # θ = atan2(|n × v|, n · v), with a floor under the root so the gradient stays finite at θ = 0
    sin = torch.sqrt(((1.0 - cos * cos).clamp_min(0.0)) + 1e-12)
    theta = torch.atan2(sin, cos)                                            # (B, h, W)
    kernel = torch.exp(-0.5 * ((theta.unsqueeze(1) - centers.view(1, -1, 1, 1)) / sigma) ** 2)  # (B, K, h, W)
    kernel = kernel * present.unsqueeze(1).to(flash.dtype)
    count = torch.einsum("brhw,bkhw->brk", masks, kernel)
    total = torch.einsum("brhw,bkhw,bchw->brck", masks, kernel, flash)
    return count, total
