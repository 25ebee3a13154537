"""The flash step of the alignment (beyond the thesis, conventions: Alignment): a flash frame aligned onto a rendering
of the flash view from the normals and albedo of the aligned gradients.

A least-squares scale and fall-off k of 1/(1 + k r²) (:func:`torchskin.capture.flash_falloff_map`)
over candidate k evaluated at once, a flow from :func:`~torchskin.align.optical_flow`, then one
optimization (Adam) that moves the flow and the global scale (and k, unless a color chart has
measured it) together, through the differentiable warp. The attenuation that defeated the thesis is
modeled instead of ignored.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

from torchskin.align.color import apply_color_transform
from torchskin.align.flow import optical_flow
from torchskin.align.frames import uv_norm
from torchskin.capture.stage import flash_falloff_map
from torchskin.geometry.warp import warp


@dataclass(frozen=True)
class FlashSettings:
    """How a flash frame is aligned.

    Attributes:
        steps: Adam steps of the joint optimization (0: the flow alone).
        lr: the flow correction's learning rate (pixels per step); scale and k learn at 0.01.
        smoothness: weight of the flow correction's squared differences between grid nodes.
        grid: pixels per node of the coarse grid the flow correction lives on (bicubic between).
        fit_falloff: refine the fall-off k with the flow (off once a chart has measured it).
        falloff_candidates: the k searched for the starting scale and fall-off.
        flow_options: for :func:`~torchskin.align.optical_flow` (``method`` and its options).
    """

    steps: int = 150
    lr: float = 0.05
    smoothness: float = 1.0
    grid: int = 8
    fit_falloff: bool = True
    falloff_candidates: tuple[float, ...] = tuple(torch.linspace(0, 2, 21).tolist())
    flow_options: dict = field(default_factory=dict)


@dataclass
class FlashProblem:
    """A flash frame ``(B, 3, H, W)`` and what it is aligned to: the flash view rendered in the LEDs'
    color space ``(B, 3, H, W)``, the pixels compared ``(B, 1, H, W)``, the color transform ``(T, c)``
    held during the optimization, ``project`` (the identity, or the specular-invariant UV
    projection for the co-polarized frame, whose highlights the rendering lacks) and the SUV
    ``source (3,)`` (the flash's color after the transform)."""

    frame: Tensor
    rendering: Tensor
    mask: Tensor
    T: Tensor
    c: Tensor
    project: Callable[[Tensor], Tensor]
    source: Tensor


@dataclass
class FlashState:
    """Flow ``(B, 2, H, W)`` (warp convention), scale ``(B,)`` and fall-off k ``(B,)`` of a flash frame."""

    flow: Tensor
    scale: Tensor
    falloff: Tensor


def scale_falloff(moving: Tensor, target: Tensor, mask: Tensor, candidates: Tensor) -> tuple[Tensor, Tensor]:
    """Least-squares scale s ``(B,)`` and the fall-off k ``(B,)`` among ``candidates (K,)`` with
    moving ≈ s · fall(k) · target over ``mask``, all candidates evaluated at once.

    Example:
        >>> target = torch.rand(1, 1, 9, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
        >>> moving = 2 * flash_falloff_map(9, 9, 0.4) * target
        >>> s, k = scale_falloff(moving, target, torch.ones(1, 1, 9, 9, dtype=torch.bool),
        ...                      torch.tensor([0.0, 0.2, 0.4, 0.6], dtype=torch.float64))
        >>> round(float(s), 6), round(float(k), 6)
        (2.0, 0.4)
    """
    H, W = target.shape[-2:]
    m = mask.to(target.dtype)
    k = candidates.to(target.dtype)
    model = flash_falloff_map(H, W, k, target.dtype, target.device)[:, None] * target          # (K, B, ch, H, W)
    s = (moving * model * m).flatten(2).sum(2) / (model * model * m).flatten(2).sum(2).clamp_min(1e-30)
    err = (((moving - s[..., None, None, None] * model) ** 2) * m).flatten(2).sum(2)          # (K, B)
    best = err.argmin(0)
    return s.gather(0, best[None])[0], k[best]


def _level(target: Tensor, m: Tensor) -> Tensor:
    level = (target.abs().sum(1, keepdim=True) * m).flatten(1).sum(1) / m.flatten(1).sum(1)
    return level[:, None, None, None].clamp_min(1e-12)


def joint_flash(problem: FlashProblem, start: FlashState, settings: FlashSettings, bar) -> FlashState:
    """Flow, scale (and, with ``settings.fit_falloff``, the fall-off) refined together by Adam on the
    residual ``P(T warp(frame) + c) − s · warp(fall) · P(rendering)``, P = ``problem.project``; the
    flow correction lives on a coarse grid (one node per ``settings.grid`` pixels, bicubic) so that
    it stays smooth. The color transform is held (from the chart, or re-fitted on the aligned frame
    after). ``bar`` advances one step per Adam step."""
    B, _, H, W = problem.frame.shape
    dtype, dev = problem.frame.dtype, problem.frame.device
    gh, gw = max(2, H // settings.grid + 1), max(2, W // settings.grid + 1)
    delta = torch.zeros(B, 2, gh, gw, dtype=dtype, device=dev, requires_grad=True)
    log_s = start.scale.log().detach().clone().requires_grad_(True)
    raw_k = torch.log(torch.expm1(start.falloff.clamp_min(1e-4))).detach().clone().requires_grad_(settings.fit_falloff)
    opt = torch.optim.Adam([{"params": [delta], "lr": settings.lr},
                            {"params": [log_s, raw_k] if settings.fit_falloff else [log_s], "lr": 0.01}])
    # the steps anneal to zero so the last iterate does not dither by ±lr (measured: EPE unchanged to 1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(settings.steps, 1))
    target_uv = problem.project(problem.rendering)
    m = problem.mask.to(dtype)
    level = _level(target_uv, m)
    frame_uv = problem.project(apply_color_transform(problem.frame, problem.T, problem.c))
    for _ in range(settings.steps):
        opt.zero_grad()
        flow = start.flow + F.interpolate(delta, size=(H, W), mode="bicubic", align_corners=True)
        fall = warp(flash_falloff_map(H, W, F.softplus(raw_k), dtype, dev), flow)
        pred = log_s.exp()[:, None, None, None] * fall * target_uv
        # the color transform is affine per pixel, so it commutes with the warp
        r = (warp(frame_uv, flow) - pred) / level
        data = (torch.sqrt(r * r + 1e-6) * m).flatten(1).sum(1) / m.flatten(1).sum(1)
        dx, dy = delta[..., :, 1:] - delta[..., :, :-1], delta[..., 1:, :] - delta[..., :-1, :]
        smooth = (dx ** 2).flatten(1).mean(1) + (dy ** 2).flatten(1).mean(1)
        (data + settings.smoothness * smooth).sum().backward()
        opt.step()
        sched.step()
        bar.update(1)
    with torch.no_grad():
        flow = start.flow + F.interpolate(delta, size=(H, W), mode="bicubic", align_corners=True)
    k = F.softplus(raw_k).detach() if settings.fit_falloff else start.falloff
    return FlashState(flow.detach(), log_s.exp().detach(), k)


def align_flash(problem: FlashProblem, settings: FlashSettings, start_falloff: float | None, bar) -> FlashState:
    """A flash frame's flow, scale and fall-off: the scale and k that best explain the unaligned frame
    (``start_falloff``, from a chart, fixes k; None searches ``settings.falloff_candidates``), the flow
    onto the rendering so scaled, then :func:`joint_flash`. ``bar`` advances ``1 + settings.steps``."""
    H, W = problem.frame.shape[-2:]
    like = problem.rendering
    corrected = apply_color_transform(problem.frame, problem.T, problem.c)
    candidates = settings.falloff_candidates if start_falloff is None else (start_falloff,)
    # the start is searched in the UV magnitude for both frames: the highlights do not bias it
    scale, k = scale_falloff(uv_norm(corrected, problem.source), uv_norm(problem.rendering, problem.source),
                             problem.mask, torch.tensor(candidates, dtype=torch.float32).to(like.dtype))
    fall = flash_falloff_map(H, W, k, like.dtype, like.device)
    # OpenCV's methods take no mask: they see the whole frame, and the joint step then counts the mask only
    variational = settings.flow_options.get("method", "variational") == "variational"
    flow0 = optical_flow(scale[:, None, None, None] * fall * problem.project(problem.rendering),
                         problem.project(corrected), mask=problem.mask if variational else None,
                         **settings.flow_options)
    bar.update(1)
    return joint_flash(problem, FlashState(flow0, scale, k), settings, bar)
