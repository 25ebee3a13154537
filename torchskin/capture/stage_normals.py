"""Normals and albedo from spherical-gradient frames of a *known* light stage.

The closed form of Ma et al. (:func:`~torchskin.capture.spherical_gradient_normals`) assumes
continuous gradients over the whole sphere. A real dome has discrete LEDs over the
camera-facing half only, so a tilted normal sees part of the sphere, its ratio X/C is not
(1 + n_x)/2 and its normal comes out biased — about 6° over a face and 10° over a sphere on
the 40-LED dome — and C is no longer its albedo (a normal at 70° sees half the light). With the LED directions known,
each frame of a Lambertian pixel is linear in b = ρ n once the set of LEDs that light it is
fixed: I_P = Σ_{i lit} w_i^P Ω/π (l_i · b). So the gradients are inverted exactly by iterating
that active set and a 7 × 3 least squares per pixel (photometric stereo with the seven patterns
as its lights), started from the closed form.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .._checks import check_finite, check_shape
from .photometry import spherical_gradient_normals
from .stage import GRADIENTS, LightStage


def stage_gradient_normals(images: dict, stage: LightStage, mask: Tensor | None = None, iterations: int = 8,
                           min_intensity: float = 1e-3) -> tuple[Tensor, Tensor, Tensor]:
    """Lambertian normals and albedo from the seven gradient frames of ``stage``.

    Args:
        images: frames ``(B, ch, H, W)`` named ``X, Y, Z, Xc, Yc, Zc, C`` (others ignored), in the
            rig's photometry: a white Lambertian pixel of normal n reads Σ_i w_i Ω max(0, n·l_i)/π
            under a pattern of LED weights w (:meth:`LightStage.pattern`).
        stage: the light stage that took them (LED directions and solid angle). For
            :meth:`LightStage.ideal` (continuous gradients over the whole sphere) the closed form
            is exact and is what runs.
        mask: optional ``(B, 1, H, W)`` pixels to solve.
        iterations: active-set rounds (each one linear solve per pixel); the rounds stop early
            once no pixel's set of lit LEDs changes.
        min_intensity: pixels whose C (summed over channels) is below this are invalid.

    Returns:
        ``normals (B, 3, H, W)`` (zero where invalid), ``albedo (B, ch, H, W)`` (ρ, the
        Lambertian albedo: C of a pixel facing the camera under the full sphere) and
        ``valid (B, 1, H, W)``.

    Example:
        >>> stage = LightStage.dome()
        >>> n = torch.tensor([0.6, 0.0, 0.8], dtype=torch.float64).view(1, 3, 1, 1)
        >>> from torchskin.capture import Materials, render_capture
        >>> cap = render_capture(stage, n, torch.full((1, 1, 1, 1), 0.5, dtype=torch.float64),
        ...                      materials=Materials(specular=None))
        >>> normals, albedo, valid = stage_gradient_normals(cap.images, stage)
        >>> [round(v, 6) for v in normals.flatten().tolist()], round(float(albedo), 6)
        ([0.6, 0.0, 0.8], 0.5)
    """
    frames = _checked_frames(images, stage, iterations)
    if stage.ideal_lambertian:
        # continuous full-sphere gradients: the closed form is exact
        return spherical_gradient_normals(*frames[:6], C=images["C"], mask=mask, min_intensity=min_intensity)
    return _stage_solve(frames, stage, mask, iterations, min_intensity)


def _checked_frames(images, stage, iterations: int) -> list[Tensor]:
    """The seven gradient frames, in ``GRADIENTS`` order, checked (names, shapes, NaN) with the stage."""
    if not isinstance(images, dict):
        raise TypeError(f"images: expected a dict of frames by name, got {type(images).__name__}")
    missing = [g for g in GRADIENTS if g not in images]
    if missing:
        raise ValueError(f"images: missing gradient frame(s) {missing}; expected {list(GRADIENTS)}")
    if not isinstance(stage, LightStage):
        raise TypeError(f"stage: expected a LightStage, got {type(stage).__name__}")
    if iterations < 1:
        raise ValueError(f"iterations: expected ≥ 1, got {iterations}")
    frames = []
    for g in GRADIENTS:
        t = images[g]
        check_shape(t, f"images[{g!r}]", ndim=4)
        check_finite(t, f"images[{g!r}]")
        if t.shape != images["C"].shape:
            raise ValueError(f"images[{g!r}]: expected C's shape {tuple(images['C'].shape)}, got {tuple(t.shape)}")
        frames.append(t)
    return frames


def _stage_solve(frames: list[Tensor], stage: LightStage, mask: Tensor | None, iterations: int,
                 min_intensity: float) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`stage_gradient_normals` on the seven frames ``(B, ch, H, W)`` of a discrete stage."""
    C = frames[GRADIENTS.index("C")]
    dtype, dev = C.dtype, C.device
    B, ch, H, W = C.shape
    stack = torch.stack(frames, 1)                                         # (B, 7, ch, H, W)
    n0, _, valid = spherical_gradient_normals(*frames, mask=mask, min_intensity=min_intensity)
    leds = stage.led_directions.to(dtype=dtype, device=dev)               # (N, 3) or (B, N, 3)
    weights = torch.stack([stage.pattern(g).to(dtype=dtype, device=dev) for g in GRADIENTS], -2) \
        * (stage.solid_angle / math.pi)                                    # (7, N) or (B, 7, N)
    if stage.batch_shape not in ((), (B,)):
        raise ValueError(f"stage: batch_shape {stage.batch_shape} does not match the {B} frames of the batch")
    sel = valid[:, 0]
    if leds.dim() == 3:
        # per-item LEDs: each pixel's own, (P, N, 3) and (P, 7, N)
        item = torch.arange(B, device=dev)[:, None, None].expand_as(sel)[sel]
        leds, weights = leds[item], weights[item]
    gray = stack.sum(2).permute(0, 2, 3, 1)[sel]                           # (P, 7)
    n = n0.permute(0, 2, 3, 1)[sel]                                        # (P, 3)
    n, b, lit = _active_set(gray, n, leds, weights, iterations)
    shade = _frames_of_white(lit.to(dtype) * _cosines(n, leds), weights)   # (P, 7): a white pixel's frames
    per_channel = stack.permute(0, 3, 4, 1, 2)[sel]                        # (P, 7, ch)
    rho = (per_channel * shade[..., None]).sum(1) / (shade * shade).sum(1, keepdim=True).clamp_min(
        torch.finfo(dtype).tiny)
    # a pixel no LED lights (all frames dark, or a normal facing away from the dome) has no normal
    solved = (torch.linalg.vector_norm(b, dim=1) > 0) & lit.any(1) & torch.isfinite(rho).all(1)
    n, rho = n * solved[:, None], rho * solved[:, None]
    normals = torch.zeros(B, H, W, 3, dtype=dtype, device=dev)
    albedo = torch.zeros(B, H, W, ch, dtype=dtype, device=dev)
    normals[sel], albedo[sel] = n, rho
    valid = valid.clone()
    valid[sel[:, None]] = solved
    return normals.permute(0, 3, 1, 2), albedo.permute(0, 3, 1, 2), valid


def _cosines(n: Tensor, leds: Tensor) -> Tensor:
    """n · l ``(P, N)`` for normals ``(P, 3)`` and LEDs ``(N, 3)`` or per pixel ``(P, N, 3)``."""
    return n @ leds.T if leds.dim() == 2 else (leds @ n[..., None])[..., 0]


def _frames_of_white(lit_cosines: Tensor, weights: Tensor) -> Tensor:
    """Σ_n W_kn max(0, n·l_n) ``(P, 7)`` with weights ``(7, N)`` or per pixel ``(P, 7, N)``."""
    return lit_cosines @ weights.T if weights.dim() == 2 else (weights @ lit_cosines[..., None])[..., 0]


def _active_set(gray: Tensor, n: Tensor, leds: Tensor, weights: Tensor, iterations: int):
    """b = ρ n by least squares over the lit LEDs, re-solved until the lit set stops changing:
    ``(n, b, lit)`` per pixel."""
    eye = 1e-12 * torch.eye(3, dtype=n.dtype, device=n.device)
    lit = _cosines(n, leds) > 0                                            # (P, N)
    shared = leds.dim() == 2
    for _ in range(iterations):
        # frame k of b = ρ n: Σ_{n lit} W_kn l_n · b
        design = torch.einsum("pn,kn,nd->pkd" if shared else "pn,pkn,pnd->pkd", lit.to(n.dtype), weights, leds)
        normal_eq = design.transpose(1, 2) @ design
        b = torch.linalg.solve(normal_eq + eye, (design.transpose(1, 2) @ gray[..., None]))[..., 0]
        n = b / torch.linalg.vector_norm(b, dim=1, keepdim=True).clamp_min(torch.finfo(n.dtype).tiny)
        now = _cosines(n, leds) > 0
        if bool((now == lit).all()):
            break
        lit = now
    return n, b, lit
