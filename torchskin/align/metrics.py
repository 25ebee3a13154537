"""Alignment quality: the thesis's pixel alignment error (eqs 4.17–4.18) and flow end-point error."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from torchskin._checks import tiny
from torchskin.geometry.warp import check_image, check_mask


@dataclass(frozen=True)
class AlignmentScores:
    """Per image of the batch (each ``(B,)``), over the mask:

    - ``e_align``: eq 4.18, the fraction of pixels with ``E_P >= threshold`` (the thesis's μ);
    - ``e_align_std``: σ of the per-pixel count (the thesis's σ; ``sqrt(μ (1 − μ))``);
    - ``ep_mean``, ``ep_std``: mean and σ of ``E_P`` itself, in percent;
    - ``ep``: the ``(B, 1, H, W)`` map of ``E_P`` (0 outside the mask).
    """

    e_align: Tensor
    e_align_std: Tensor
    ep_mean: Tensor
    ep_std: Tensor
    ep: Tensor


def _mask(mask: Tensor | None, ref: Tensor) -> Tensor:
    """``(B, 1, H, W)`` bool: the checked, non-empty ``mask``, or every pixel of ``ref``."""
    if mask is None:
        B, _, H, W = ref.shape
        return torch.ones(B, 1, H, W, dtype=torch.bool, device=ref.device)
    return check_mask(mask, ref, nonempty=True)


def alignment_error(reference: Tensor, aligned: Tensor, mask: Tensor | None = None,
                    threshold: float = 15.0) -> AlignmentScores:
    """Eqs 4.17–4.18: ``E_P = 100 |A_P − B_P| / B_P`` between the reference ``A`` and the aligned
    frame ``B`` (in ``A``'s photometry), ``Count_P = [E_P >= threshold]``, ``E_align`` = mean count.

    Multi-channel images compare their channel means (pixel brightness). Pixels where ``B`` is
    zero (or below the dtype's tiny floor) divide by that floor, so they count as misaligned
    unless ``A`` is zero too. The Tables 4.9/4.10 pairs are μ = E_align and σ = ``e_align_std``
    (their σ = sqrt(μ(1−μ)) to four digits).

    Args:
        reference: ``(B, ch, H, W)`` A.
        aligned: ``(B, ch, H, W)`` B.
        mask: ``(B or 1, 1, H, W)`` pixels to count (default all); must not be empty.
        threshold: percent.

    Returns:
        :class:`AlignmentScores`.

    Example:
        >>> A = torch.ones(1, 1, 2, 2); B = torch.tensor([[[[1.0, 1.1], [1.0, 2.0]]]])
        >>> alignment_error(A, B).e_align
        tensor([0.2500])
    """
    check_image(reference, "reference")
    check_image(aligned, "aligned")
    if aligned.shape != reference.shape:
        raise ValueError(f"aligned: expected the reference's shape {tuple(reference.shape)}, "
                         f"got {tuple(aligned.shape)}")
    if not threshold > 0:
        raise ValueError(f"threshold: expected a positive percentage, got {threshold}")
    m = _mask(mask, reference)
    a, b = reference.mean(1, keepdim=True), aligned.mean(1, keepdim=True)
    ep = 100 * (a - b).abs() / b.abs().clamp_min(tiny(b))
    ep = torch.where(m, ep, torch.zeros_like(ep))
    n = m.flatten(1).sum(1).to(ep.dtype)
    count = ((ep >= threshold) & m).flatten(1).sum(1).to(ep.dtype)
    e_align = count / n
    ep_mean = ep.flatten(1).sum(1) / n
    ep_var = (torch.where(m, (ep - ep_mean[:, None, None, None]) ** 2, torch.zeros_like(ep))).flatten(1).sum(1) / n
    return AlignmentScores(e_align, torch.sqrt(e_align * (1 - e_align)), ep_mean, ep_var.sqrt(), ep)


def endpoint_error(flow: Tensor, truth: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean end-point error ``|flow − truth|₂`` in pixels over ``mask``, per batch item ``(B,)``.

    Example:
        >>> f = torch.zeros(1, 2, 4, 4); t = torch.zeros(1, 2, 4, 4); t[:, 0] = 3; t[:, 1] = 4
        >>> endpoint_error(f, t)
        tensor([5.])
    """
    check_image(flow, "flow", channels=2)
    check_image(truth, "truth", channels=2)
    if truth.shape != flow.shape:
        raise ValueError(f"truth: expected the flow's shape {tuple(flow.shape)}, got {tuple(truth.shape)}")
    m = _mask(mask, flow)
    epe = torch.linalg.vector_norm(flow - truth, dim=1, keepdim=True)
    return torch.where(m, epe, torch.zeros_like(epe)).flatten(1).sum(1) / m.flatten(1).sum(1)


class AlignmentErrorMetric(nn.Module):
    """Module form of :func:`alignment_error` with a fixed ``threshold``."""

    def __init__(self, threshold: float = 15.0):
        super().__init__()
        self.threshold = threshold

    def forward(self, reference: Tensor, aligned: Tensor, mask: Tensor | None = None) -> AlignmentScores:
        return alignment_error(reference, aligned, mask, self.threshold)


class EndpointErrorMetric(nn.Module):
    """Module form of :func:`endpoint_error`."""

    def forward(self, flow: Tensor, truth: Tensor, mask: Tensor | None = None) -> Tensor:
        return endpoint_error(flow, truth, mask)
