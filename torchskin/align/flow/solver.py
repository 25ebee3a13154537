"""The ``"variational"`` optical flow: a coarse-to-fine solver in torch (Brox et al. 2004 energy with
the practices of Sun et al. 2010): a Charbonnier data term on brightness *and* gradient constancy,
Charbonnier smoothness (edge-aware on small frames), linearised per warp and solved by
lagged-weight red-black SOR, with a median filter of the flow after each level."""
from __future__ import annotations

from dataclasses import replace

import torch
import torch.nn.functional as F
from kornia.filters import median_blur, spatial_gradient
from kornia.geometry.transform import build_pyramid, remap
from torch import Tensor

from torchskin._checks import tiny
from torchskin.align.flow.options import VariationalOptions, variational_options
from torchskin.geometry.warp import pixel_grid

# anti-aliasing blur of a finer pyramid: σ = PYRAMID_BLUR·sqrt(1/scale² − 1) px of the finer level
# (periodic texture, e.g. the scan lines of some Yale B frames, aliases into a false moving
# pattern with less)
PYRAMID_BLUR = 0.9


def _charbonnier_weight(s2: Tensor, eps: float) -> Tensor:
    """ψ'(s²) of the Charbonnier penalty ψ(s²) = ε² sqrt(1 + s²/ε²), scaled to ψ'(0) = 1, so
    that small residuals are penalised quadratically whatever ε (ε only sets where the
    penalty turns linear; a zero starting flow does not freeze the smoothness weight)."""
    return torch.rsqrt(1 + s2 / (eps * eps))


def _blur(img: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur (±3σ, replicated border). Not kornia's ``gaussian_blur2d``: that
    rebuilds its kernel on every call, which on the small levels of a pyramid costs as much as
    the convolution itself."""
    r = int(round(3 * sigma))
    x = torch.arange(-r, r + 1, dtype=img.dtype, device=img.device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = (k / k.sum()).repeat(img.shape[1], 1, 1, 1)
    out = F.conv2d(F.pad(img, (r, r, 0, 0), mode="replicate"), k, groups=img.shape[1])
    return F.conv2d(F.pad(out, (0, 0, r, r), mode="replicate"), k.transpose(-1, -2), groups=img.shape[1])


def _normalize(img: Tensor, sigma: float, floor: float) -> Tensor:
    """Local contrast normalization (I − Gσ*I) / sqrt(Gσ*(I − Gσ*I)² + (floor·s)²), s the frame's
    standard deviation of I − Gσ*I: removes smooth changes of shading and gain between differently
    lit frames, keeps texture. The floor keeps flat regions (untextured skin) from being raised to
    full contrast, which would turn their sensor noise and JPEG blocks into texture."""
    d = img - _blur(img, sigma)
    scale = d.flatten(1).std(1).clamp_min(tiny(img))[:, None, None, None]
    return d / torch.sqrt(_blur(d * d, sigma) + (floor * scale) ** 2)


def _derivatives(img: Tensor) -> tuple[Tensor, Tensor]:
    g = spatial_gradient(img, mode="diff", normalized=False)                 # (B, ch, 2, H, W)
    return g[:, :, 0], g[:, :, 1]


def _neighbours(f: Tensor, wx: Tensor, wy: Tensor) -> Tensor:
    """Σ_q w_pq f_q over the 4-neighborhood (zero-flux image border)."""
    out = torch.zeros_like(f)
    out[..., :-1].addcmul_(wx, f[..., 1:])
    out[..., 1:].addcmul_(wx, f[..., :-1])
    out[..., :-1, :].addcmul_(wy, f[..., 1:, :])
    out[..., 1:, :].addcmul_(wy, f[..., :-1, :])
    return out


def _smoothness_weights(flow: Tensor, edge: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    gx = flow[..., 1:] - flow[..., :-1]
    gy = flow[..., 1:, :] - flow[..., :-1, :]
    mag = F.pad(gx.pow(2).sum(1, keepdim=True), (0, 1)) + F.pad(gy.pow(2).sum(1, keepdim=True), (0, 0, 0, 1))
    w = _charbonnier_weight(mag, eps) * edge
    return 0.5 * (w[..., 1:] + w[..., :-1]), 0.5 * (w[..., 1:, :] + w[..., :-1, :])


def _reference_terms(ref: Tensor, opt: VariationalOptions) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...], Tensor]:
    """Per level: the reference's derivatives ``(rx, ry, rxx, rxy, ryy)``, the gradient-constancy
    products ``(G11, G12, G22)`` and the edge weight, each ``(B, ch or 1, h, w)``."""
    gamma = opt.gamma
    rx, ry = _derivatives(ref)
    # second derivatives of the reference stand in for the warped frame's (equal near
    # convergence): once per level instead of two gradient passes per warp
    rxx, rxy = _derivatives(rx)
    _, ryy = _derivatives(ry)
    grad_ref = torch.sqrt(rx.pow(2).sum(1, keepdim=True) + ry.pow(2).sum(1, keepdim=True))
    edge = torch.exp(-opt.edge * grad_ref)
    # the products that do not change within a level (or a warp, below) are formed once
    G = gamma * (rxx * rxx + rxy * rxy), gamma * (rxx * rxy + rxy * ryy), gamma * (rxy * rxy + ryy * ryy)
    return (rx, ry, rxx, rxy, ryy), G, edge


def _warp_terms(ref: Tensor, mw: Tensor, R: tuple[Tensor, ...], gamma: float) -> tuple[Tensor, ...]:
    """Per warp of the moving frame (``mw``): the linearised data terms
    ``(Ix, Iy, Iz, Ixz, Iyz, P11, P12, P22, q1, q2, h1, h2)``."""
    rx, ry, rxx, rxy, ryy = R
    mx, my = _derivatives(mw)
    Ix, Iy, Iz = 0.5 * (mx + rx), 0.5 * (my + ry), mw - ref
    Ixz, Iyz = mx - rx, my - ry
    P11, P12, P22, q1, q2 = Ix * Ix, Ix * Iy, Iy * Iy, Ix * Iz, Iy * Iz
    h1, h2 = gamma * (rxx * Ixz + rxy * Iyz), gamma * (rxy * Ixz + ryy * Iyz)
    return Ix, Iy, Iz, Ixz, Iyz, P11, P12, P22, q1, q2, h1, h2


def _lagged_update(UV: Tensor, u0: Tensor, inside: Tensor, terms: tuple, red: Tensor, opt: VariationalOptions,
                   sweeps: int) -> None:
    """One lagged-weight update of the flow ``UV`` ``(B, 2, h, w)`` in place (warped at ``u0``):
    the Charbonnier weights at ``UV``, then ``sweeps`` red-black SOR sweeps. ``terms``: those of
    :func:`_reference_terms` and the data terms of :func:`_warp_terms`."""
    (_, _, rxx, rxy, ryy), (G11, G12, G22), edge, data = terms
    Ix, Iy, Iz, Ixz, Iyz, P11, P12, P22, q1, q2, h1, h2 = data
    eps, omega = opt.eps, opt.omega
    du, dv = (UV - u0).unbind(1)
    du, dv = du[:, None], dv[:, None]
    wd = _charbonnier_weight(torch.addcmul(Iz, Ix, du).addcmul_(Iy, dv).square_(), eps) * inside
    wg = _charbonnier_weight(torch.addcmul(Ixz, rxx, du).addcmul_(rxy, dv).square_() +
                             torch.addcmul(Iyz, rxy, du).addcmul_(ryy, dv).square_(), eps) * inside
    A11, A12, A22, b1, b2 = (torch.addcmul(wd * P, wg, G).sum(1, keepdim=True)
                             for P, G in ((P11, G11), (P12, G12), (P22, G22), (q1, h1), (q2, h2)))
    wx, wy = _smoothness_weights(UV, edge, opt.eps_smooth)
    wx, wy = opt.alpha * wx, opt.alpha * wy
    D = _neighbours(torch.ones_like(edge), wx, wy)
    # constant parts of the per-pixel update U = (A11 u0 − A12 (V − v0) − b1 + α N(U)) / (A11 + α D)
    c1 = A11 * u0[:, :1] + A12 * u0[:, 1:] - b1
    c2 = A22 * u0[:, 1:] + A12 * u0[:, :1] - b2
    d1, d2 = A11 + D, A22 + D
    # SOR step U ← U + ω (c − A12 V + N − d U) / d on one color, in place; the color mask
    # is folded into the step sizes (no select and concatenation per half-sweep)
    steps = [(omega * m / d1, omega * m / d2) for m in (red, 1 - red)]
    U, V = UV[:, :1], UV[:, 1:]
    for _ in range(sweeps):
        for s1, s2 in steps:
            N = _neighbours(UV, wx, wy)
            U.addcmul_(s1, torch.addcmul(c1, A12, V, value=-1).add_(N[:, :1]).addcmul_(d1, U, value=-1))
            V.addcmul_(s2, torch.addcmul(c2, A12, U, value=-1).add_(N[:, 1:]).addcmul_(d2, V, value=-1))


def _level_flow(ref: Tensor, mov: Tensor, flow: Tensor, valid: Tensor | None, opt: VariationalOptions, sweeps: int,
                warps: int) -> Tensor:
    """Refine ``flow`` ``(B, 2, h, w)`` on one pyramid level: ``warps`` linearisations, each solved
    by ``outer`` lagged-weight updates of ``sweeps`` red-black SOR sweeps, then a median filter."""
    H, W = ref.shape[-2:]
    R, G, edge = _reference_terms(ref, opt)
    # warp() and flow_valid_mask() inlined on one pixel grid per level: their checks of the
    # (already checked) frames and of the solver's own flow cost a tenth of a small frame's time
    xs, ys = pixel_grid(flow)
    red = ((xs + ys) % 2 == 0)[None, None].to(ref.dtype)
    for k in range(warps):
        x, y = xs + flow[:, 0], ys + flow[:, 1]
        mw = remap(mov, x, y, mode=opt.interpolation, padding_mode="border", align_corners=True)
        inside = ((x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)).unsqueeze(1)
        if valid is not None:
            inside = inside & valid
        inside = inside.to(ref.dtype)
        terms = R, G, edge, _warp_terms(ref, mw, R, opt.gamma)
        u0 = flow
        UV = flow.clone()
        for _ in range(opt.outer):
            _lagged_update(UV, u0, inside, terms, red, opt, sweeps)
        # the median of Sun et al. after each level's last warp only: after every warp it costs a
        # fifth of a small frame's time and changed the bench's EPE by < 0.001 px
        if opt.median > 1 and k == warps - 1:
            UV = median_blur(UV, opt.median)
        flow = UV
    return flow


def _level_sizes(H: int, W: int, opt: VariationalOptions) -> tuple[float, list[tuple[int, int]]]:
    """The pyramid's scale factor and its levels' sizes, finest first (``scale`` and ``min_size``
    from ``opt``, resolved for the frame)."""
    scale, min_size = opt.scale, opt.min_size
    if not 0.3 <= scale <= 0.95:
        raise ValueError(f"scale: expected a pyramid scale factor in [0.3, 0.95], got {scale!r}")
    sizes = [(H, W)]
    while min(H, W) * scale ** len(sizes) >= min_size:
        sizes.append((round(H * scale ** len(sizes)), round(W * scale ** len(sizes))))
    return scale, sizes


def _pyramid(img: Tensor, sizes: list[tuple[int, int]], scale: float) -> list[Tensor]:
    """Levels of ``sizes`` (finest first), each blurred against aliasing and resampled from the
    previous. Dyadic (``scale`` 0.5): kornia's ``build_pyramid``, which has no other factor."""
    if scale == 0.5:
        return build_pyramid(img, len(sizes))
    sigma = PYRAMID_BLUR * (1 / scale ** 2 - 1) ** 0.5
    out = [img]
    for size in sizes[1:]:
        out.append(F.interpolate(_blur(out[-1], sigma), size=size, mode="bilinear", align_corners=False))
    return out


def _resize_flow(flow: Tensor, size: tuple[int, int]) -> Tensor:
    """Resample a flow to ``size`` (pyramid convention: pixel areas, ``align_corners=False``)."""
    h, w = flow.shape[-2:]
    out = F.interpolate(flow, size=size, mode="bilinear", align_corners=False)
    return out * torch.tensor([size[1] / w, size[0] / h], dtype=flow.dtype, device=flow.device)[None, :, None, None]



def variational_flow(reference: Tensor, moving: Tensor, mask: Tensor | None = None, **options) -> Tensor:
    """The ``"variational"`` method of :func:`~torchskin.align.optical_flow` from rest (same
    arguments; no start, no global stage).

    ``**options``: the fields of :class:`~torchskin.align.flow.VariationalOptions` (see its table;
    the None ones chosen by the frame's size, ``BY_FRAME_SIZE``) and ``preset``: ``"same-light"``
    (default: both frames under one lighting) or ``"relit"`` (frames under different lights, e.g.
    two photographs of a face lit from two directions: ``sigma=2, gamma=2, alpha=3, floor=0.05,
    edge=0.1, warps=2, iterations=2, omega=1.8``, a dyadic pyramid, no ``alpha_size`` and no blur,
    whatever the frame's size) or ``"gradient"`` (both frames lit by one gradient, bright on one side
    and dark on the other, as a light stage's spherical gradients light a face: the same-light options
    with the contrast floor lowered to ``floor=0.25``; the alignment of a capture picks it); options
    given beside it override it.
    """
    B, _, H, W = reference.shape
    opt = variational_options(options, H, W)
    scale, sizes = _level_sizes(H, W, opt)
    levels = len(sizes) - 1
    if opt.alpha_size:
        # a smooth motion of a given size in pixels has larger gradients per pixel in a smaller frame
        opt = replace(opt, alpha=opt.alpha * min(1.0, min(H, W) / opt.alpha_size))
    # a finer pyramid starts each level closer to its solution: no extra warps for a small frame,
    # fewer extra sweeps on small levels
    warps = opt.warps * (min(max(1, round((512 / min(H, W)) ** 0.5)), 4) if scale == 0.5 else 1)
    sweeps_cap = 16 if scale == 0.5 else 4
    with torch.no_grad():
        if opt.blur > 0:
            reference, moving = _blur(torch.cat([reference, moving]), opt.blur).split(B)
        refs = _pyramid(reference, sizes, scale)
        movs = _pyramid(moving, sizes, scale)
        masks = [None] * (levels + 1) if mask is None else \
            [F.interpolate(mask.to(reference.dtype), size=r.shape[-2:], mode="area") > 0.5 for r in refs]
        flow = torch.zeros(B, 2, *refs[-1].shape[-2:], dtype=reference.dtype, device=reference.device)
        for lvl in range(levels, -1, -1):
            ref, mov = refs[lvl], movs[lvl]
            if flow.shape[-2:] != ref.shape[-2:]:
                flow = _resize_flow(flow, ref.shape[-2:])
            if opt.normalize:
                ref, mov = _normalize(torch.cat([ref, mov]), opt.sigma, opt.floor).split(B)
            # small levels are cheap and need more work to converge: below 512 px the sweeps grow ×2
            # per halving of the level (at most ×16), and small frames get more warps on every level
            # (×√2 per halving of the frame, at most ×4; not per level: the many small operations of
            # the coarse levels cost more in overhead than in arithmetic)
            sweeps = opt.iterations * min(max(1, round(512 / min(ref.shape[-2:]))), sweeps_cap)
            flow = _level_flow(ref, mov, flow, masks[lvl], opt, sweeps, warps)
    return flow
