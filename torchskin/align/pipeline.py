"""The alignment of a whole light-stage capture onto its constant frame C (thesis §4.5, SPEC §8).

Gradient pairs (the thesis's method): each complement X̂ is aligned to C through the
illumination-invariant images (eq 4.7) of C and X̂; then C − g·X̂ (g a least-squares gain of the
complement, so a brighter or dimmer complement frame does not read as misalignment) is in X's
photometry and X is aligned to it directly.

Flash frames (where the thesis failed): a colour transform (eq 4.9, from a colour checker when
one is given, else estimated from the frame itself), the specular-invariant projection
(eq 4.16) and a rendering of the flash view from the normals of the aligned gradients give a
target; then — beyond the thesis — one optimisation moves the flow, the global scale, the
flash fall-off k of 1/(1 + k r²) (:func:`torchskin.capture.flash_falloff_map`) and, without a
checker, the colour transform together, through the differentiable warp, starting from
:func:`~torchskin.align.optical_flow`. The attenuation that defeated the thesis is modelled
instead of ignored.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from torchskin.align.colour import apply_colour_transform, fit_colour_transform
from torchskin.align.flow import optical_flow
from torchskin.align.invariants import illumination_invariant, specular_invariant
from torchskin.align.metrics import AlignmentError, alignment_error
from torchskin.align.warp import check_image, warp
from torchskin.capture.colour_chart import patch_means
from torchskin.capture.photometry import render_diffuse, spherical_gradient_normals
from torchskin.capture.rig import flash_falloff_map

PAIRS = (("X", "Xc"), ("Y", "Yc"), ("Z", "Zc"))
REQUIRED = ("X", "Y", "Z", "Xc", "Yc", "Zc", "C")
FLASH = ("flash_cross", "flash_co")
FLASH_MODES = ("render", "skip")


@dataclass
class AlignedCapture:
    """What :func:`align_capture` returns; every tensor keeps the batch ``B`` of the input.

    - ``images``: the frames in C's frame. Flash frames are also colour-corrected into the
      LEDs' colour space (``T I + c``).
    - ``flows``: per frame ``(B, 2, H, W)`` with ``warp(input frame, flow) = aligned frame``
      (the warp convention; zero for ``C``).
    - ``before`` / ``after``: per frame :class:`~torchskin.align.AlignmentError` (eqs 4.17–4.18)
      of the unaligned and the aligned frame against its reference: for X the pair
      (A = X, B = C − g X̂), for X̂ the same pair, for a flash frame the rendered flash view
      (A = s · fall-off · rendering, B = the colour-corrected frame; ``flash_co`` compares the
      specular-invariant UV magnitude, since its highlights are not in the rendering).
    - ``failed``: per frame ``(B,)`` bool — the flow is not finite, the error after is above
      ``max_error``, or alignment made the error worse. Check it: a failed frame is returned
      warped all the same.
    - ``gains``: complement gains g per pair ``(B,)``; ``colour_transform``: ``(T, c)`` used for
      the flash; ``flash_scale``/``flash_falloff``: per flash frame ``(B,)``.
    - ``normals``, ``albedo``, ``valid``: from the aligned gradients; ``rendering``: the flash
      view rendered from them (LED colour space, before scale and fall-off).
    """

    images: dict[str, Tensor]
    flows: dict[str, Tensor]
    before: dict[str, AlignmentError]
    after: dict[str, AlignmentError]
    failed: dict[str, Tensor]
    mask: Tensor
    gains: dict[str, Tensor] = field(default_factory=dict)
    colour_transform: tuple[Tensor, Tensor] | None = None
    flash_scale: dict[str, Tensor] = field(default_factory=dict)
    flash_falloff: dict[str, Tensor] = field(default_factory=dict)
    normals: Tensor | None = None
    albedo: Tensor | None = None
    valid: Tensor | None = None
    rendering: Tensor | None = None

    def report(self, item: int = 0) -> str:
        """A Markdown table of E_align (μ and σ of eq 4.18) before/after per frame for batch ``item``."""
        lines = ["| frame | E_align before (μ ± σ) | E_align after (μ ± σ) | aligned |",
                 "|---|---|---|---|"]
        for name, after in self.after.items():
            b = self.before[name]
            ok = "**failed**" if bool(self.failed[name][item]) else "yes"
            lines.append(f"| {name} | {float(b.e_align[item]):.4f} ± {float(b.e_align_std[item]):.4f} | "
                         f"{float(after.e_align[item]):.4f} ± {float(after.e_align_std[item]):.4f} | {ok} |")
        notes = []
        for name in self.flash_scale:
            notes.append(f"- {name}: scale {float(self.flash_scale[name][item]):.4g}, "
                         f"fall-off k {float(self.flash_falloff[name][item]):.4g}")
        for name, g in self.gains.items():
            notes.append(f"- complement gain {name}: {float(g[item]):.4f}")
        return "\n".join(lines + ([""] + notes if notes else [])) + "\n"


def _check_images(images: dict, mask: Tensor | None, flash: str) -> tuple[dict[str, Tensor], Tensor]:
    if not isinstance(images, dict):
        raise TypeError(f"images: expected a dict of frames by name, got {type(images).__name__}")
    missing = [n for n in REQUIRED if n not in images]
    if missing:
        raise ValueError(f"images: missing frame(s) {missing}; a capture needs {list(REQUIRED)} "
                         f"(and optionally {list(FLASH)})")
    unknown = [n for n in images if n not in REQUIRED + FLASH]
    if unknown:
        raise ValueError(f"images: unknown frame name(s) {unknown}; expected {list(REQUIRED + FLASH)}")
    if flash not in FLASH_MODES:
        raise ValueError(f"flash: expected one of {FLASH_MODES}, got {flash!r}")
    ref = check_image(images["C"], "images['C']", channels=3)
    out = {}
    for name, img in images.items():
        check_image(img, f"images[{name!r}]", channels=3)
        if img.shape != ref.shape or img.dtype != ref.dtype:
            raise ValueError(f"images[{name!r}]: expected C's shape {tuple(ref.shape)} and dtype {ref.dtype}, "
                             f"got {tuple(img.shape)} {img.dtype}")
        if not bool((img.abs().flatten(1).amax(1) > 0).all()):
            raise ValueError(f"images[{name!r}]: an all-black frame cannot be aligned")
        out[name] = img
    B, _, H, W = ref.shape
    if mask is None:
        grey = ref.mean(1, keepdim=True)
        mask = grey > 0.05 * grey.flatten(1).amax(1)[:, None, None, None]
    else:
        if not isinstance(mask, Tensor) or mask.dim() != 4 or mask.shape[1] != 1 or mask.shape[2:] != (H, W) \
                or mask.shape[0] not in (1, B):
            raise ValueError(f"mask: expected shape ({B} or 1, 1, {H}, {W}), got "
                             f"{tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__}")
        mask = mask.to(ref.device).bool().expand(B, 1, H, W)
    if not bool(mask.flatten(1).any(1).all()):
        raise ValueError("mask: empty (no pixel of the subject)")
    return out, mask


def _gain(C: Tensor, X: Tensor, Xc: Tensor, mask: Tensor) -> Tensor:
    """Least-squares g with C ≈ X + g X̂ over the mask, per batch item."""
    m = mask.to(C.dtype)
    num = ((C - X) * Xc * m).flatten(1).sum(1)
    den = (Xc * Xc * m).flatten(1).sum(1).clamp_min(torch.finfo(C.dtype).tiny)
    return num / den


def _flag(before: AlignmentError, after: AlignmentError, flow: Tensor, max_error: float) -> Tensor:
    finite = torch.isfinite(flow).flatten(1).all(1)
    return ~finite | (after.e_align > max_error) | (after.e_align > before.e_align + 0.01)


def _progress(total: int, progress: bool | None):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="align", disable=not (sys.stderr.isatty() if progress is None else progress))


def _uv_norm(img: Tensor, source: Tensor) -> Tensor:
    return torch.linalg.vector_norm(specular_invariant(img, source), dim=1, keepdim=True)


def _scale_falloff(moving: Tensor, target: Tensor, mask: Tensor, grid: Tensor) -> tuple[Tensor, Tensor]:
    """Least-squares scale s and fall-off k (over a grid of k) with moving ≈ s · fall(k) · target."""
    B, _, H, W = target.shape
    m = mask.to(target.dtype)
    best = None
    for k in grid:
        model = flash_falloff_map(H, W, k, target.dtype, target.device) * target
        s = (moving * model * m).flatten(1).sum(1) / (model * model * m).flatten(1).sum(1).clamp_min(1e-30)
        err = (((moving - s[:, None, None, None] * model) ** 2) * m).flatten(1).sum(1)
        if best is None:
            best = [err, s, torch.full_like(s, float(k))]
        else:
            better = err < best[0]
            best = [torch.where(better, err, best[0]), torch.where(better, s, best[1]),
                    torch.where(better, torch.full_like(s, float(k)), best[2])]
    return best[1], best[2]


def _joint_flash(frame: Tensor, rendering: Tensor, mask: Tensor, flow0: Tensor, T: Tensor, c: Tensor,
                 scale: Tensor, k: Tensor, source: Tensor, fixed_colour: bool, steps: int, lr: float,
                 smoothness: float, grid: int, bar) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Flow, scale, fall-off (and colour transform) refined together by Adam on the specular-invariant
    residual ``UV(T warp(frame) + c) − s · warp(fall) · UV(rendering)``; the flow correction lives on a
    coarse grid (one node per ``grid`` pixels, bicubic) so that it stays smooth."""
    B, _, H, W = frame.shape
    dtype, dev = frame.dtype, frame.device
    gh, gw = max(2, H // grid + 1), max(2, W // grid + 1)
    delta = torch.zeros(B, 2, gh, gw, dtype=dtype, device=dev, requires_grad=True)
    log_s = scale.log().detach().clone().requires_grad_(True)
    raw_k = torch.log(torch.expm1(k.clamp_min(1e-4))).detach().clone().requires_grad_(True)
    T_var = T.detach().clone().requires_grad_(not fixed_colour)
    c_var = c.detach().clone().requires_grad_(not fixed_colour)
    params = [delta, log_s, raw_k] + ([] if fixed_colour else [T_var, c_var])
    opt = torch.optim.Adam([{"params": [delta], "lr": lr}, {"params": params[1:], "lr": 0.01}])
    target_uv = specular_invariant(rendering, source)
    m = mask.to(dtype)
    level = (target_uv.abs().sum(1, keepdim=True) * m).flatten(1).sum(1) / m.flatten(1).sum(1)
    level = level[:, None, None, None].clamp_min(1e-12)
    ones = torch.ones(B, 1, H, W, dtype=dtype, device=dev)
    for _ in range(steps):
        opt.zero_grad()
        flow = flow0 + F.interpolate(delta, size=(H, W), mode="bicubic", align_corners=True)
        moved = warp(frame, flow)
        corrected = torch.einsum("ij,bjhw->bihw", T_var, moved) + c_var[None, :, None, None]
        k_now = F.softplus(raw_k)
        fall = torch.stack([flash_falloff_map(H, W, kk, dtype, dev)[0] for kk in k_now])
        fall = warp(fall * ones, flow)
        pred = log_s.exp()[:, None, None, None] * fall * target_uv
        r = (specular_invariant(corrected, source) - pred) / level
        data = (torch.sqrt(r * r + 1e-6) * m).flatten(1).sum(1) / m.flatten(1).sum(1)
        dx, dy = delta[..., :, 1:] - delta[..., :, :-1], delta[..., 1:, :] - delta[..., :-1, :]
        smooth = (dx ** 2).flatten(1).mean(1) + (dy ** 2).flatten(1).mean(1)
        (data + smoothness * smooth).sum().backward()
        opt.step()
        bar.update(1)
    with torch.no_grad():
        flow = flow0 + F.interpolate(delta, size=(H, W), mode="bicubic", align_corners=True)
    return flow.detach(), T_var.detach(), c_var.detach(), log_s.exp().detach(), F.softplus(raw_k).detach()


def align_capture(images: dict, mask: Tensor | None = None, flash: str = "render", checker=None,
                  method: str = "variational", global_motion: str | None = "similarity",
                  flash_direction=(0.0, 0.0, 1.0), source_colour=(1.0, 1.0, 1.0), joint_steps: int = 150,
                  max_error: float = 0.5, progress: bool | None = None, **flow_options) -> AlignedCapture:
    """Align every frame of a light-stage capture onto its constant frame ``C``.

    Args:
        images: frames ``(B, 3, H, W)`` by name: ``X, Y, Z, Xc, Yc, Zc, C`` and optionally
            ``flash_cross``, ``flash_co`` (linear RGB, same shape and dtype). Not modified.
        mask: ``(B or 1, 1, H, W)`` the subject in C's frame (default: C brighter than 5 % of
            its maximum).
        flash: ``"render"`` (align the flash frames to a rendering of the flash view) or
            ``"skip"`` (leave them out).
        checker: a colour checker for the flash's colour transform: patch labels ``(H, W)``
            (long, −1 off the chart; e.g. ``capture.truth["checker"]``), or a pair of patch
            colours ``(flash (N, 3), led (N, 3))``; None: the transform is estimated from the
            flash frame and the rendering (and refined with the flow).
        method, global_motion, **flow_options: for :func:`~torchskin.align.optical_flow`
            (the global stage serves the gradient pairs; the flash starts from the pairs' frame).
        flash_direction: direction towards the flash (camera frame; default along the view).
        source_colour: the flash's colour in the LEDs' colour space after the colour transform
            (the SUV source; white LEDs: (1, 1, 1)).
        joint_steps: Adam steps of the joint flash optimisation (0: flow only).
        max_error: E_align above which a frame is flagged as failed.
        progress: a progress bar (default: on a terminal).

    Returns:
        :class:`AlignedCapture`.

    Raises:
        ValueError: missing or unknown frames, mismatched shapes or dtypes, non-RGB frames,
            NaN pixels, all-black frames, a bad mask or checker.
    """
    frames, mask = _check_images(images, mask, flash)
    C = frames["C"]
    B, _, H, W = C.shape
    flash_names = [n for n in FLASH if n in frames] if flash == "render" else []
    opts = dict(method=method, **flow_options)
    out_images, flows, before, after, failed, gains = {"C": C}, {"C": torch.zeros(B, 2, H, W, dtype=C.dtype,
                                                                                  device=C.device)}, {}, {}, {}, {}
    bar = _progress(2 * len(PAIRS) + len(flash_names) * (1 + joint_steps), progress)
    try:
        inv_C = illumination_invariant(C)
        for g_name, c_name in PAIRS:
            X, Xc = frames[g_name], frames[c_name]
            flow_c = optical_flow(inv_C, illumination_invariant(Xc), global_motion=global_motion, **opts)
            Xc_al = warp(Xc, flow_c)
            bar.update(1)
            gain = _gain(C, X, Xc_al, mask)
            target = C - gain[:, None, None, None] * Xc_al
            flow_x = optical_flow(target, X, **opts)
            X_al = warp(X, flow_x)
            bar.update(1)
            gain = _gain(C, X_al, Xc_al, mask)
            g4 = gain[:, None, None, None]
            gains[g_name] = gain
            pair_before = alignment_error(X, C - _gain(C, X, Xc, mask)[:, None, None, None] * Xc, mask)
            pair_after = alignment_error(X_al, C - g4 * Xc_al, mask)
            for name, fl, al in ((g_name, flow_x, X_al), (c_name, flow_c, Xc_al)):
                out_images[name], flows[name] = al, fl
                before[name], after[name] = pair_before, pair_after
                failed[name] = _flag(pair_before, pair_after, fl, max_error)
        normals, albedo, valid = spherical_gradient_normals(
            out_images["X"], out_images["Y"], out_images["Z"],
            *(gains[g][:, None, None, None] * out_images[c] for g, c in PAIRS), C=C, mask=mask)
        result = AlignedCapture(out_images, flows, before, after, failed, mask, gains, normals=normals,
                                albedo=albedo, valid=valid)
        if not flash_names:
            return result
        rendering = render_diffuse(normals, albedo, flash_direction)
        result.rendering = rendering
        source = torch.as_tensor(source_colour, dtype=C.dtype, device=C.device)
        fmask = mask & valid & (rendering.mean(1, keepdim=True) > 0)
        T, c, fixed = _colour_transform(checker, frames, rendering, fmask, C)
        grid = torch.linspace(0, 2, 21).tolist()
        for name in flash_names:
            frame = frames[name]
            corrected = apply_colour_transform(frame, T, c)
            scale, k = _scale_falloff(_uv_norm(corrected, source), _uv_norm(rendering, source), fmask,
                                      torch.tensor(grid))
            fall = torch.stack([flash_falloff_map(H, W, kk, C.dtype, C.device)[0] for kk in k])
            ref_uv = scale[:, None, None, None] * fall * specular_invariant(rendering, source)
            flow0 = optical_flow(ref_uv, specular_invariant(corrected, source), mask=fmask, **opts)
            bar.update(1)
            flow, T_f, c_f, scale, k = _joint_flash(frame, rendering, fmask, flow0, T, c, scale, k, source,
                                                    fixed, joint_steps, 0.05, 1.0, 8, bar)
            aligned = apply_colour_transform(warp(frame, flow), T_f, c_f)
            fall = torch.stack([flash_falloff_map(H, W, kk, C.dtype, C.device)[0] for kk in k])
            s4 = scale[:, None, None, None]
            reference = s4 * warp(fall, flow) * rendering
            unaligned = apply_colour_transform(frame, T_f, c_f)
            if name == "flash_co":
                ref_b, al_b, un_b = (_uv_norm(t, source) for t in (reference, aligned, unaligned))
            else:
                ref_b, al_b, un_b = reference, aligned, unaligned
            before[name] = alignment_error(s4 * fall * rendering if name != "flash_co" else
                                           _uv_norm(s4 * fall * rendering, source), un_b, fmask)
            after[name] = alignment_error(ref_b, al_b, fmask)
            out_images[name], flows[name] = aligned, flow
            failed[name] = _flag(before[name], after[name], flow, max_error)
            result.flash_scale[name], result.flash_falloff[name] = scale, k
            if not fixed:
                T, c = T_f, c_f
        result.colour_transform = (T, c)
        return result
    finally:
        bar.close()


def _colour_transform(checker, frames: dict, rendering: Tensor, mask: Tensor, C: Tensor):
    """``(T, c, fixed)``: from the checker (fixed during the joint step) or a first estimate from the pixels."""
    ref_name = "flash_cross" if "flash_cross" in frames else "flash_co"
    if checker is None:
        sel = mask[:, 0]
        src = frames[ref_name].permute(0, 2, 3, 1)[sel]
        dst = rendering.permute(0, 2, 3, 1)[sel]
        T, c = fit_colour_transform(src, dst)
        return T, c, False
    if isinstance(checker, Tensor):
        if checker.shape != C.shape[-2:]:
            raise ValueError(f"checker: expected patch labels of shape {tuple(C.shape[-2:])}, "
                             f"got {tuple(checker.shape)}")
        src = patch_means(frames[ref_name], checker)[0]
        dst = patch_means(C, checker)[0]
    else:
        try:
            src, dst = (torch.as_tensor(t, dtype=C.dtype, device=C.device) for t in checker)
        except (TypeError, ValueError) as exc:
            raise ValueError("checker: expected patch labels (H, W) or a pair (flash (N, 3), led (N, 3))") from exc
    T, c = fit_colour_transform(src, dst)
    return T, c, True
