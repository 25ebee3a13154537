"""The flash's color transform (eqs 4.9–4.13) and fall-off from a color chart, or from the subject's own
pixels when there is none (thesis §4.5): the target colors the flash step aligns to."""
from __future__ import annotations

import torch
from torch import Tensor

from torchskin.align.color import DegenerateColorsError, fit_color_transform
from torchskin.capture.color_chart import patch_means
from torchskin.capture.stage import flash_falloff_map
from torchskin.errors import InputError

# patches a chart needs: 3 colors each for the color transform's 12 coefficients and the fall-off
# (4 patches fit the transform exactly at any fall-off)
MIN_PATCHES = 5


def subject_color_transform(src: Tensor, dst: Tensor) -> tuple[Tensor, Tensor]:
    """Color transform fitted on the subject's own pixels (no checker): the full affine map of
    eqs 4.9–4.13 when their colors span it, else per-channel gains — a subject of one color
    (gray skin, a gray sphere) cannot determine the 12 coefficients, and the gradient frames'
    alignment must not be lost for it."""
    try:
        return fit_color_transform(src, dst)
    except DegenerateColorsError:
        pass
    gains = (src * dst).sum(0) / (src * src).sum(0).clamp_min(torch.finfo(src.dtype).tiny)
    return torch.diag(gains), torch.zeros_like(gains)


def chart_falloff(flash: Tensor, led: Tensor, labels: Tensor, H: int, W: int) -> tuple[float, Tensor, Tensor]:
    """The flash's fall-off k read off the color chart, with the color transform: the chart stands
    still and flat, so its patches under the flash are ``M (fall_k(patch) · LED color) + b`` with one
    k for all of them. k is searched on a grid (then a finer one), (M, b) fitted by least squares
    for each (residual in flash units, so no k is favored by shrinking its targets);
    ``T = M⁻¹, c = −M⁻¹ b``. The chart reaches further from the image center than the subject, where
    the fall-off differs most, and its reflectances do not move; the subject's shading alone
    confuses a gentle fall-off with small errors of the rendering."""
    def residual(k: float):
        fall = patch_means(flash_falloff_map(H, W, k, led.dtype, led.device), labels)[0]     # (N, 1)
        lit = fall * led
        M, b = fit_color_transform(lit, flash)
        return float(((lit @ M.T + b - flash) ** 2).sum()), M, b

    best = min(torch.linspace(0, 2, 41).tolist(), key=lambda k: residual(k)[0])
    best = min(torch.linspace(max(0.0, best - 0.05), best + 0.05, 51).tolist(), key=lambda k: residual(k)[0])
    _, M, b = residual(best)
    T = torch.linalg.inv(M)
    return best, T, -T @ b


def flash_color_transform(checker, frames: dict, rendering: Tensor, mask: Tensor, C: Tensor):
    """``(T, c, fixed, chart fall-off k or None)``: from chart labels (with the fall-off, see
    :func:`chart_falloff`; at least :data:`MIN_PATCHES` patches), from a pair of patch colors, or
    (not fixed) a first estimate from the unaligned pixels against the rendering, re-fitted once
    the frame is aligned."""
    ref_name = "flash_cross" if "flash_cross" in frames else "flash_co"
    if checker is None:
        sel = mask[:, 0]
        src = frames[ref_name].permute(0, 2, 3, 1)[sel]
        dst = rendering.permute(0, 2, 3, 1)[sel]
        T, c = subject_color_transform(src, dst)
        return T, c, False, None
    if isinstance(checker, Tensor):
        if checker.shape != C.shape[-2:]:
            raise ValueError(f"checker: expected patch labels of shape {tuple(C.shape[-2:])}, "
                             f"got {tuple(checker.shape)}")
        flash, led = patch_means(frames[ref_name], checker)[0], patch_means(C, checker)[0]
        if flash.shape[0] < MIN_PATCHES:
            raise InputError(f"checker: {flash.shape[0]} patch(es); a chart needs at least {MIN_PATCHES}, 3 colors "
                             "each for the color transform's 12 coefficients and the fall-off")
        k, T, c = chart_falloff(flash, led, checker, *C.shape[-2:])
        return T, c, True, k
    try:
        src, dst = (torch.as_tensor(t, dtype=C.dtype, device=C.device) for t in checker)
    except (TypeError, ValueError) as exc:
        raise ValueError("checker: expected patch labels (H, W) or a pair (flash (N, 3), led (N, 3))") from exc
    T, c = fit_color_transform(src, dst)
    return T, c, True, None
