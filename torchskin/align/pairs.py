"""Gradient pairs aligned onto the constant frame C (thesis §4.5, conventions: Alignment): each complement X̂ onto C
through the illumination-invariant images (eq 4.7) of C and X̂, from a global start (a rotation search or
a feature-based similarity); then C − g·X̂ (g a least-squares gain of the complement, so a brighter or
dimmer complement frame does not read as misalignment) is in X's photometry and X is aligned to it
directly, in Wilson et al.'s alternation."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from torchskin.align.flow import global_flow, optical_flow
from torchskin.align.frames import INTERPOLATION, capture_flow_options, check_frames, progress_bar
from torchskin.align.invariants import illumination_invariant
from torchskin.align.metrics import AlignmentScores, alignment_error
from torchskin.geometry.warp import warp


def complement_gain(C: Tensor, X: Tensor, Xc: Tensor, mask: Tensor) -> Tensor:
    """Least-squares g with C ≈ X + g X̂ over the mask, per batch item."""
    m = mask.to(C.dtype)
    num = ((C - X) * Xc * m).flatten(1).sum(1)
    den = (Xc * Xc * m).flatten(1).sum(1).clamp_min(torch.finfo(C.dtype).tiny)
    return num / den


def pattern_gains(C: Tensor, X: Tensor, Xc: Tensor, mask: Tensor, iterations: int = 10) -> tuple[Tensor, Tensor]:
    """Per-frame pattern gains: ``(a, b)`` ``(B, 2)`` with C ≈ a·X + b·X̂ over the mask, by least
    absolute deviations (iteratively reweighted least squares, so highlights and shadows at the
    border do not pull the fit), and the median relative residual ``(B,)`` |C − a X − b X̂| / C.

    A capture in linear light gives gains near 1 and a residual at the noise level. A tone curve on
    C alone (an sRGB JPEG's curve, a camera's auto-exposure) or light that is not the stage's
    cannot be explained by any gains; one curve on every frame is, with small residuals, by gains
    both well below 1 (:data:`~torchskin.align.result.MIN_PATTERN_GAIN`).

    Example:
        >>> X = torch.rand(1, 3, 8, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
        >>> Xc = 1 - X
        >>> g, r = pattern_gains(2 * X + 0.5 * Xc, X, Xc, torch.ones(1, 1, 8, 8, dtype=torch.bool))
        >>> [round(v, 6) for v in g[0].tolist()], float(r) < 1e-9
        ([2.0, 0.5], True)
    """
    gains, residuals = [], []
    for c, x, xc, m in zip(C, X, Xc, mask.expand(C.shape[0], 1, *C.shape[-2:])):
        sel = m.expand_as(c)
        y, A = c[sel], torch.stack((x[sel], xc[sel]), 1)
        w = torch.ones_like(y)
        for _ in range(iterations):
            sw = w.sqrt()[:, None]
            g = torch.linalg.lstsq(A * sw, y[:, None] * sw).solution[:, 0]
            w = 1 / (y - A @ g).abs().clamp_min(1e-6 * float(y.abs().max()))
        gains.append(g)
        residuals.append(((y - A @ g).abs() / y.abs().clamp_min(torch.finfo(y.dtype).tiny)).median())
    return torch.stack(gains), torch.stack(residuals)


@dataclass
class PairAlignment:
    """A gradient pair aligned to C (:func:`align_pair`): the aligned gradient and complement, their
    flows (``warp(input, flow) = aligned``), the complement gain g, E_align of
    (A = X, B = C − g X̂) before and after, and the aligned pair's pattern gains ``(B, 2)`` and
    median relative residual ``(B,)`` (:func:`pattern_gains`)."""

    aligned: Tensor
    complement: Tensor
    flow: Tensor
    flow_complement: Tensor
    gain: Tensor
    before: AlignmentScores
    after: AlignmentScores
    pattern_gains: Tensor
    residual: Tensor


def _similarity_flow(angle: Tensor, shift: Tensor, H: int, W: int, like: Tensor) -> Tensor:
    """``(B, 2, H, W)`` flow x ↦ R(angle)(x − c) + c + shift − x (c the image center)."""
    ys, xs = torch.meshgrid(torch.arange(H, dtype=like.dtype, device=like.device),
                            torch.arange(W, dtype=like.dtype, device=like.device), indexing="ij")
    x0, y0 = xs - (W - 1) / 2, ys - (H - 1) / 2
    c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    return torch.stack((c * x0 - s * y0 - x0 + shift[:, 0, None, None],
                        s * x0 + c * y0 - y0 + shift[:, 1, None, None]), 1)


def rotation_search(reference: Tensor, moving: Tensor, mask: Tensor, max_angle: float = 45.0,
                     step: float = 2.5, max_shift: float = 8.0) -> Tensor:
    """The similarity (a rotation about the image center within ±``max_angle``, then a shift within
    ±``max_shift`` pixels) that best maps ``moving`` onto ``reference``, as a starting flow ``(B, 2, H, W)``.

    A brute-force search at about 64 pixels across (whole pixels of that scale for the shift),
    scored by the L1 residual over the mask. The feature-based global stage can lose large
    rotations of faintly textured invariant images; an exhaustive search over so few
    parameters cannot be led astray, and the flow that follows refines what it leaves."""
    B, _, H, W = reference.shape
    factor = max(1, min(H, W) // 64)
    ref = F.avg_pool2d(reference, factor) if factor > 1 else reference
    mov = F.avg_pool2d(moving, factor) if factor > 1 else moving
    m = (F.interpolate(mask.to(reference.dtype), size=ref.shape[-2:], mode="area") > 0.5).to(ref.dtype)
    h, w = ref.shape[-2:]
    zero = torch.zeros(B, 2, dtype=ref.dtype, device=ref.device)
    reach = int(round(max_shift / factor))
    stride = 1 if reach <= 4 else 2
    shifts = [(dy, dx) for dy in range(-reach, reach + 1, stride) for dx in range(-reach, reach + 1, stride)]
    best_err = torch.full((B,), float("inf"), dtype=ref.dtype, device=ref.device)
    best_angle = torch.zeros(B, dtype=ref.dtype, device=ref.device)
    best_d = torch.zeros(B, 2, dtype=ref.dtype, device=ref.device)
    for a in torch.arange(-max_angle, max_angle + step / 2, step, dtype=ref.dtype).deg2rad():
        angle = a.expand(B).to(ref.device)
        # rotated(x) = ref(x − d) with d = R⁻¹ t: rolling it back by d lines it up with ref
        rotated = warp(mov, _similarity_flow(angle, zero, h, w, ref))
        for dy, dx in shifts:
            err = ((ref - torch.roll(rotated, (-dy, -dx), (2, 3))).abs().sum(1, keepdim=True) * m).flatten(1).sum(1)
            better = err < best_err
            best_err = torch.where(better, err, best_err)
            best_angle = torch.where(better, angle, best_angle)
            d = torch.tensor([dx, dy], dtype=ref.dtype, device=ref.device).expand(B, 2)
            best_d = torch.where(better[:, None], d, best_d)
    c, s = torch.cos(best_angle), torch.sin(best_angle)
    shift = torch.stack((c * best_d[:, 0] - s * best_d[:, 1], s * best_d[:, 0] + c * best_d[:, 1]), 1) * factor
    return _similarity_flow(best_angle, shift, H, W, reference)


def _composed_flow(reference: Tensor, moved_by, init: Tensor, opts: dict) -> Tensor:
    """Flow onto ``reference`` of the frame ``moved_by(f)`` (the frame warped by ``f``, then turned into
    the flow's input), starting at ``init``: the residual flow r of ``moved_by(init)`` is estimated from
    rest and composed, f = r + warp(init, r). (Starting the solver from rest on the pre-warped frame
    keeps a good global estimate that the solver's own ``init`` path can lose.)"""
    residual = optical_flow(reference, moved_by(init), **opts)
    return residual + warp(init, residual)


def _global_start(inv_C: Tensor, inv: Tensor, mask: Tensor, global_motion) -> Tensor:
    if global_motion is None:
        return torch.zeros(inv_C.shape[0], 2, *inv_C.shape[-2:], dtype=inv_C.dtype, device=inv_C.device)
    if global_motion == "rotation-search":
        return rotation_search(inv_C, inv, mask)
    return global_flow(inv_C, inv, kind=global_motion)


def align_pair_frames(C, X, Xc, mask, inv_C, global_motion, opts, bar, refine: int) -> PairAlignment:
    """:func:`align_pair` on frames already checked, ``inv_C`` C's illumination-invariant image, ``opts``
    the flow's options and ``bar`` a progress bar (two steps)."""
    init = _global_start(inv_C, illumination_invariant(Xc), mask, global_motion)
    flow_c = _composed_flow(inv_C, lambda f: illumination_invariant(warp(Xc, f)), init, opts)
    Xc_al = warp(Xc, flow_c, mode=INTERPOLATION)
    bar.update(1)
    gain = complement_gain(C, X, Xc_al, mask)
    flow_x = optical_flow(C - gain[:, None, None, None] * Xc_al, X, **opts)
    X_al = warp(X, flow_x, mode=INTERPOLATION)
    # Wilson et al.'s alternation, now in one photometry: X̂ against (C − X)/g, then X again
    for _ in range(refine):
        gain = complement_gain(C, X_al, Xc_al, mask)
        flow_c = _composed_flow((C - X_al) / gain[:, None, None, None], lambda f: warp(Xc, f), flow_c, opts)
        Xc_al = warp(Xc, flow_c, mode=INTERPOLATION)
        flow_x = _composed_flow(C - gain[:, None, None, None] * Xc_al, lambda f: warp(X, f), flow_x, opts)
        X_al = warp(X, flow_x, mode=INTERPOLATION)
    bar.update(1)
    gain = complement_gain(C, X_al, Xc_al, mask)
    before = alignment_error(X, C - complement_gain(C, X, Xc, mask)[:, None, None, None] * Xc, mask)
    after = alignment_error(X_al, C - gain[:, None, None, None] * Xc_al, mask)
    return PairAlignment(X_al, Xc_al, flow_x, flow_c, gain, before, after, *pattern_gains(C, X_al, Xc_al, mask))


def align_pair(C: Tensor, X: Tensor, Xc: Tensor, mask: Tensor | None = None, method: str = "variational",
               global_motion: str | None = "rotation-search", refine: int = 1, **flow_options) -> PairAlignment:
    """Align one gradient pair to ``C`` (conventions: Alignment): X̂ → C through the illumination-invariant images
    (eq 4.7), then X → C − g X̂ (g the least-squares complement gain, C ≈ X + g X̂).

    Args:
        C, X, Xc: ``(B, 3, H, W)`` the constant frame, a gradient and its complement.
        mask: ``(B or 1, 1, H, W)`` where E_align counts (default: C above 5 % of its maximum).
        method, **flow_options: for :func:`~torchskin.align.optical_flow` (the variational
            method without its small-frame blur unless ``blur`` is given: ``CAPTURE_FLOW``).
        global_motion: the start of X̂'s flow: ``"rotation-search"`` (default: the best rotation
            about the image center within ±45°), ``"similarity"`` / ``"homography"`` (the
            feature-based :func:`~torchskin.align.flow.global_flow`) or None (from rest).
        refine: rounds of the alternation X̂ → (C − X)/g, X → C − g X̂ after the first pass.

    Returns:
        :class:`PairAlignment`.

    Example:
        >>> n = torch.zeros(1, 3, 32, 32, dtype=torch.float64); n[:, 2] = 1
        >>> rho = 0.3 + 0.4 * torch.rand(1, 3, 32, 32, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
        >>> pair = align_pair(rho, rho / 2, rho / 2, global_motion=None)
        >>> float(pair.after.e_align), round(float(pair.gain), 6)
        (0.0, 1.0)
    """
    frames, mask = check_frames({"C": C, "X": X, "Y": X, "Z": X, "Xc": Xc, "Yc": Xc, "Zc": Xc}, mask, "skip")
    bar = progress_bar(2, False)
    try:
        return align_pair_frames(frames["C"], frames["X"], frames["Xc"], mask, illumination_invariant(frames["C"]),
                           global_motion, capture_flow_options(method, flow_options), bar, refine)
    finally:
        bar.close()
