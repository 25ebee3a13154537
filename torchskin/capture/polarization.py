"""Polarization imaging (thesis ch. 4, SPEC §6): measured DOP, Stokes parameters, sensor
demosaicing, the specular/diffuse/mixed DOP models and their batched fit."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .._checks import as_tensor, check_angles, check_finite, check_shape, tiny
from ..optics.dop import diffuse_dop_from_angle, specular_dop_from_cos

# IMX250MZR super-pixel: polarizer angles [[90, 45], [135, 0]] (top-left, top-right / bottom-left, bottom-right)
IMX250MZR = ((90, 45), (135, 0))
ANGLES = (0, 45, 90, 135)
THESIS_RANGES = ((0, 15), (16, 30), (31, 45), (46, 60), (61, 75))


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
    """Linear Stokes vector from images behind polarizers at 0°, 45°, 90° and 135° (SPEC §6)."""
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


# ---- DOP models against angle --------------------------------------------------------

def _prep(theta, n):
    theta = check_angles(as_tensor(theta, "theta"), "theta")
    n = as_tensor(n, "n", like=theta)
    return theta, n


def mixed_dop(theta, n, diffuse_fraction) -> Tensor:
    """Zhang–Hancock mixture (eq 4.5 as SPEC §6 restates it): ρ = |L_s ρ_s − L_d ρ_d|, L_s = 1 − L_d.

    The specular part is polarized perpendicular to the plane of incidence and the
    diffuse part parallel to it, so their Stokes vectors subtract. ρ_s at L_d = 0,
    ρ_d at L_d = 1.
    """
    theta, n = _prep(theta, n)
    ld = as_tensor(diffuse_fraction, "diffuse_fraction", like=theta)
    return _mixed(torch.cos(theta), torch.sin(theta), n, ld)


def _mixed(cos_t, sin_t, n, ld):
    rs = specular_dop_from_cos(cos_t, n)
    rd = diffuse_dop_from_angle(cos_t, sin_t, n)
    return ((1 - ld) * rs - ld * rd).abs()


def delta_rms_dop(measured: Tensor, predicted: Tensor) -> Tensor:
    """Δ_RMSρ of eq 4.6: 100/K · sqrt(Σ (ρ_D − ρ_P)²) over the last dim (same 100/K form as 3.16)."""
    k = measured.shape[-1]
    return 100.0 / k * torch.sqrt(((measured - predicted) ** 2).sum(-1))


class DopFit(NamedTuple):
    diffuse_fraction: Tensor
    n: Tensor
    delta_rms: Tensor


def fit_dop(theta, rho, ld_bounds=(0.0, 1.0), n_bounds=(1.0, 2.5), grid=(101, 151), refinements: int = 4) -> DopFit:
    """Fit (L_d, n) of :func:`mixed_dop` to DOP curves ``rho (*batch, K)``, all curves at once.

    An exhaustive grid over both parameters, then ``refinements`` zooms of the
    grid around each curve's best point (each ×10 finer), minimizing Δ_RMSρ.
    ``theta`` (radians, broadcastable to ``rho``) should stay within 0–75° as in the thesis.
    """
    rho = check_finite(as_tensor(rho, "rho"), "rho")
    theta = check_angles(as_tensor(theta, "theta", like=rho), "theta")
    theta = torch.broadcast_to(theta, rho.shape)
    batch = rho.shape[:-1]
    r = rho.reshape(-1, 1, rho.shape[-1])
    ct, st = torch.cos(theta).reshape(r.shape), torch.sin(theta).reshape(r.shape)
    lo = torch.tensor([ld_bounds[0], n_bounds[0]], dtype=rho.dtype, device=rho.device).expand(r.shape[0], 2)
    hi = torch.tensor([ld_bounds[1], n_bounds[1]], dtype=rho.dtype, device=rho.device).expand(r.shape[0], 2)
    best = None
    for _ in range(refinements + 1):
        a = lo[:, :1] + (hi[:, :1] - lo[:, :1]) * torch.linspace(0, 1, grid[0], dtype=rho.dtype, device=rho.device)
        b = lo[:, 1:] + (hi[:, 1:] - lo[:, 1:]) * torch.linspace(0, 1, grid[1], dtype=rho.dtype, device=rho.device)
        ld = a[:, :, None].expand(-1, -1, grid[1]).reshape(r.shape[0], -1, 1)
        nn = b[:, None, :].expand(-1, grid[0], -1).reshape(r.shape[0], -1, 1)
        err = ((r - _mixed(ct, st, nn, ld)) ** 2).sum(-1)
        idx = err.argmin(1)
        rows = torch.arange(r.shape[0], device=rho.device)
        best = torch.stack([ld[rows, idx, 0], nn[rows, idx, 0]], -1)
        span = (hi - lo) / torch.tensor([grid[0] - 1, grid[1] - 1], dtype=rho.dtype, device=rho.device)
        glo = torch.tensor([ld_bounds[0], n_bounds[0]], dtype=rho.dtype, device=rho.device)
        ghi = torch.tensor([ld_bounds[1], n_bounds[1]], dtype=rho.dtype, device=rho.device)
        lo, hi = torch.maximum(best - span, glo), torch.minimum(best + span, ghi)
    pred = _mixed(ct, st, best[:, 1:2, None], best[:, 0:1, None])
    dr = delta_rms_dop(r, pred)[:, 0]
    return DopFit(best[:, 0].reshape(batch), best[:, 1].reshape(batch), dr.reshape(batch))


def average_in_ranges(theta_deg, rho, valid=None, ranges=THESIS_RANGES) -> tuple[Tensor, Tensor]:
    """Mean DOP of ``rho (*batch, K)`` within each of the thesis's angle ranges (degrees).

    The labelled ranges (0–15, 16–30, …) are made contiguous: range j covers
    lo_j ≤ θ < lo_{j+1}, the last lo ≤ θ ≤ hi. Returns ``(means (*batch, R),
    counts (*batch, R))``; an empty range gives NaN with count 0.
    """
    rho = as_tensor(rho, "rho")
    theta = torch.broadcast_to(as_tensor(theta_deg, "theta_deg", like=rho), rho.shape)
    valid = torch.ones_like(rho, dtype=torch.bool) if valid is None else torch.broadcast_to(valid, rho.shape)
    means, counts = [], []
    for j, (lo, hi) in enumerate(ranges):
        upper = theta < ranges[j + 1][0] if j + 1 < len(ranges) else theta <= hi
        m = valid & (theta >= lo) & upper
        c = m.sum(-1)
        s = torch.where(m, rho, torch.zeros_like(rho)).sum(-1)
        means.append(torch.where(c > 0, s / c.clamp_min(1), torch.full_like(s, math.nan)))
        counts.append(c)
    return torch.stack(means, -1), torch.stack(counts, -1)


def correlate(parameter, dop_means) -> tuple[np.ndarray, np.ndarray]:
    """Pearson r and two-tailed p between a fitted parameter ``(N,)`` and each DOP range ``(N, R)``.

    As the thesis's Tables 4.6/4.7; samples with a NaN in a range are left out of that range.
    """
    from scipy import stats

    x = np.asarray(torch.as_tensor(parameter).detach().cpu(), dtype=float).reshape(-1)
    y = np.asarray(torch.as_tensor(dop_means).detach().cpu(), dtype=float).reshape(x.shape[0], -1)
    r, p = np.full(y.shape[1], np.nan), np.full(y.shape[1], np.nan)
    for j in range(y.shape[1]):
        ok = np.isfinite(x) & np.isfinite(y[:, j])
        if ok.sum() >= 3 and np.ptp(x[ok]) > 0 and np.ptp(y[ok, j]) > 0:
            r[j], p[j] = stats.pearsonr(x[ok], y[ok, j])
    return r, p
