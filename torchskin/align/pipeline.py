"""The alignment of a whole light-stage capture onto its constant frame C (thesis §4.5, conventions: Alignment):
the gradient pairs (:mod:`~torchskin.align.pairs`), the normals and albedo they give, and the flash
frames (:mod:`~torchskin.align.flash`, with the color transform of :mod:`~torchskin.align.chart`).

Gradient pairs (the thesis's method): each complement X̂ is aligned to C through the
illumination-invariant images (eq 4.7) of C and X̂; then C − g·X̂ (g a least-squares gain of the
complement, so a brighter or dimmer complement frame does not read as misalignment) is in X's
photometry and X is aligned to it directly.

Flash frames (where the thesis failed): a color transform (eq 4.9) and a rendering of the flash
view from the normals and albedo of the aligned gradients (inverted through the stage's LEDs when
its geometry is given, :func:`~torchskin.capture.stage_normals.stage_gradient_normals`) give a
target; then — beyond the thesis — one optimization (Adam) moves the flow and the global scale
(and the flash fall-off k of 1/(1 + k r²), :func:`torchskin.capture.flash_falloff_map`, unless a
color chart has measured it) together, through the differentiable warp, starting from
:func:`~torchskin.align.optical_flow`. The attenuation that defeated the thesis is modeled
instead of ignored. The cross-polarized frame is compared in all three channels; the
co-polarized one, whose highlights the rendering lacks, in the specular-invariant UV plane
(eq 4.16). A chart gives the color transform and the fall-off together (its patches stand
still, far from the image center); without one the color transform is first estimated from
the unaligned frame and re-fitted on the aligned one.
"""
from __future__ import annotations

import os

import torch
from torch import Tensor

from torchskin.align.capture_options import FlashOptions, PairOptions
from torchskin.align.chart import flash_color_transform, subject_color_transform
from torchskin.align.checker_file import CheckerFile, read_checker_file
from torchskin.align.color import apply_color_transform
from torchskin.align.flash import FlashProblem, FlashSettings, align_flash
from torchskin.align.frames import (FLASH, INTERPOLATION, PAIRS, REQUIRED, capture_flow_options, check_frames, failed,
                                    progress_bar, uv_norm)
from torchskin.align.invariants import illumination_invariant, specular_invariant
from torchskin.align.metrics import alignment_error
from torchskin.align.pairs import align_pair_frames
from torchskin.align.result import AlignedCapture
from torchskin.capture.photometry import render_diffuse, spherical_gradient_normals
from torchskin.capture.stage import LightStage, flash_falloff_map
from torchskin.capture.stage_normals import stage_gradient_normals
from torchskin.errors import InputError
from torchskin.geometry.warp import warp


def _chart(checker, size: tuple[int, int]):
    """``checker`` as align takes it: a ``checker.yaml`` (or a folder holding one) and a
    :class:`CheckerFile` become their patch labels."""
    if isinstance(checker, (str, os.PathLike)):
        found = read_checker_file(checker, size)
        if found is None:
            raise FileNotFoundError(f"checker: no checker.yaml in {checker}")
        checker = found
    return checker.labels if isinstance(checker, CheckerFile) else checker


def _check_options(pairs, flash) -> None:
    for name, kind, given in (("pairs", PairOptions, pairs), ("flash", FlashOptions, flash)):
        if not isinstance(given, kind):
            raise TypeError(f"{name}: expected a {kind.__name__}, got {type(given).__name__}")


def _check_arguments(frames: dict, checker, stage, flash: FlashOptions) -> None:
    if stage is not None and not isinstance(stage, LightStage):
        raise TypeError(f"stage: expected a LightStage or None, got {type(stage).__name__}")
    if isinstance(checker, Tensor) and frames["C"].shape[0] > 1 and flash.mode == "render":
        # one chart gives one color transform and fall-off; the batch items' flashes may differ
        raise ValueError(f"checker: chart labels give one color transform and fall-off per capture; align a "
                         f"batch of {frames['C'].shape[0]} captures with a chart one capture at a time")


def _align_gradients(frames: dict, mask: Tensor, opts: dict, global_motion, refine: int, max_error: float,
                     bar) -> AlignedCapture:
    """Every gradient pair aligned onto C: an :class:`AlignedCapture` without normals or flash frames."""
    C = frames["C"]
    B, _, H, W = C.shape
    result = AlignedCapture({"C": C}, {"C": torch.zeros(B, 2, H, W, dtype=C.dtype, device=C.device)}, {}, {}, {},
                            mask)
    inv_C = illumination_invariant(C)
    for g_name, c_name in PAIRS:
        pair = align_pair_frames(C, frames[g_name], frames[c_name], mask, inv_C, global_motion, opts, bar, refine)
        result.gains[g_name] = pair.gain
        result.pattern_gains[g_name], result.pattern_residual[g_name] = pair.pattern_gains, pair.residual
        for name, fl, al in ((g_name, pair.flow, pair.aligned), (c_name, pair.flow_complement, pair.complement)):
            result.images[name], result.flows[name] = al, fl
            result.before[name], result.after[name] = pair.before, pair.after
            result.failed[name] = failed(pair.before, pair.after, fl, max_error)
    return result


def _gradient_normals(result: AlignedCapture, stage: LightStage | None) -> None:
    """Normals, albedo and valid pixels of the aligned gradients, each complement scaled by its gain."""
    images, mask = result.images, result.mask
    balanced = {**images, **{c: result.gains[g][:, None, None, None] * images[c] for g, c in PAIRS}}
    if stage is None:
        n, albedo, valid = spherical_gradient_normals(*(balanced[k] for k in REQUIRED[:6]), C=images["C"], mask=mask)
    else:
        n, albedo, valid = stage_gradient_normals(balanced, stage, mask=mask)
    result.normals, result.albedo, result.valid = n, albedo, valid


def _record_flash(result: AlignedCapture, name: str, frame: Tensor, state, T: Tensor, c: Tensor, fmask: Tensor,
                  max_error: float) -> None:
    """The aligned, color-corrected flash frame, its reference s · warp(fall) · rendering and E_align
    before/after (``flash_co`` in the UV magnitude)."""
    H, W = frame.shape[-2:]
    rendering, source = result.rendering, result.source_color
    fall = flash_falloff_map(H, W, state.falloff, frame.dtype, frame.device)
    s4 = state.scale[:, None, None, None]
    reference, reference_before = s4 * warp(fall, state.flow) * rendering, s4 * fall * rendering
    aligned = apply_color_transform(warp(frame, state.flow, mode=INTERPOLATION), T, c)
    unaligned = apply_color_transform(frame, T, c)
    compared = (reference, aligned, unaligned, reference_before)
    if name == "flash_co":
        compared = tuple(uv_norm(t, source) for t in compared)
    result.before[name] = alignment_error(compared[3], compared[2], fmask)
    result.after[name] = alignment_error(compared[0], compared[1], fmask)
    result.images[name], result.flows[name] = aligned, state.flow
    result.failed[name] = failed(result.before[name], result.after[name], state.flow, max_error)
    result.flash_scale[name], result.flash_falloff[name] = state.scale, state.falloff
    result.flash_reference[name] = reference


def _align_flash_frames(result: AlignedCapture, frames: dict, names: list, checker, flash_direction,
                        source_color, settings: FlashSettings, max_error: float, bar) -> None:
    """The flash frames onto the flash view rendered from the aligned gradients (module docstring)."""
    C = frames["C"]
    rendering = render_diffuse(result.normals, result.albedo, flash_direction)
    source = torch.as_tensor(source_color, dtype=C.dtype, device=C.device)
    result.rendering, result.source_color = rendering, source
    fmask = result.mask & result.valid & (rendering.mean(1, keepdim=True) > 0)
    if not bool(fmask.flatten(1).any(1).all()):
        raise InputError(f"flash: the flash view rendered from the gradients is black over the subject "
                         f"(flash_direction {tuple(float(v) for v in flash_direction)} faces away from the surface, "
                         "or the stage's LEDs face away from the camera): no pixel to align the flash frames on")
    T, c, fixed, chart_k = flash_color_transform(checker, frames, rendering, fmask, C)
    settings = FlashSettings(**{**settings.__dict__, "fit_falloff": chart_k is None})
    for name in names:
        frame = frames[name]
        # the cross-polarized frame has no highlights: all three channels carry the shading; the
        # co-polarized one is compared in the specular-invariant UV plane (eq 4.16)
        project = (lambda img: img) if name == "flash_cross" else (lambda img: specular_invariant(img, source))
        state = align_flash(FlashProblem(frame, rendering, fmask, T, c, project, source), settings, chart_k, bar)
        if not fixed:
            # no checker: the color transform from the aligned cross-polarized frame (no highlights),
            # onto its reference; the co-polarized frame reuses it
            H, W = frame.shape[-2:]
            fall = flash_falloff_map(H, W, state.falloff, C.dtype, C.device)
            reference = state.scale[:, None, None, None] * warp(fall, state.flow) * rendering
            sel = fmask[:, 0]
            T, c = subject_color_transform(warp(frame, state.flow, mode=INTERPOLATION).permute(0, 2, 3, 1)[sel],
                                           reference.permute(0, 2, 3, 1)[sel])
            fixed = True
        _record_flash(result, name, frame, state, T, c, fmask, max_error)
    result.color_transform = (T, c)


def align_capture(images: dict, mask: Tensor | None = None, *, pairs: PairOptions = PairOptions(),
                  flash: FlashOptions = FlashOptions(), checker=None, stage: LightStage | None = None,
                  max_error: float = 0.5, progress: bool | None = None) -> AlignedCapture:
    """Align every frame of a light-stage capture onto its constant frame ``C``.

    Args:
        images: frames ``(B, 3, H, W)`` by name: ``X, Y, Z, Xc, Yc, Zc, C`` and optionally
            ``flash_cross``, ``flash_co`` (linear RGB, same shape and dtype). Not modified.
        mask: ``(B or 1, 1, H, W)`` the subject in C's frame (default: C brighter than 5 % of
            its maximum).
        pairs: how each complement's flow starts, the alignment rounds and the optical flow
            (:class:`~torchskin.align.capture_options.PairOptions`); the flash starts from rest in C's frame.
        flash: whether and how the flash frames are aligned: the flash's direction and color, the
            joint optimization's steps (:class:`~torchskin.align.capture_options.FlashOptions`).
        checker: a color checker for the flash's color transform and fall-off: patch labels
            ``(H, W)`` (long, −1 off the chart, at least 5 patches; e.g. ``capture.truth["checker"]``;
            the fall-off is read off the chart into :attr:`AlignedCapture.flash_falloff`; one
            capture per call),
            or a pair of patch colors ``(flash (N, 3), led (N, 3))`` (the transform only), or a
            ``checker.yaml`` of patches placed by hand — its path, its folder or a
            :class:`~torchskin.align.checker_file.CheckerFile` (read as labels); None:
            the transform is estimated from the flash frame and the rendering (and refined with
            the flow), the fall-off fitted with the flow — a subject alone confuses part of the
            fall-off with the transform (flash_cross: k 0.22–0.23 for a true 0.3 on the Yale face,
            near 0 on a small sphere). Without labels the batch shares one color transform (one
            camera and flash).
        stage: the light stage that took the frames. Its LED directions invert the aligned
            gradients exactly (:func:`~torchskin.capture.stage_normals.stage_gradient_normals`)
            for the normals and albedo of the flash rendering; None: the closed form of Ma et al.
            (:func:`~torchskin.capture.spherical_gradient_normals`), which assumes gradients over
            the whole sphere and is biased on a dome (about 6° over a face on the 40-LED dome).
        max_error: E_align above which a frame is flagged as failed.
        progress: a progress bar (default: on a terminal).

    Returns:
        :class:`AlignedCapture`.

    Raises:
        ValueError: missing or unknown frames, mismatched shapes or dtypes, non-RGB frames,
            NaN pixels, all-black frames, a bad mask or checker.
    """
    _check_options(pairs, flash)
    frames, mask = check_frames(images, mask, flash.mode)
    checker = _chart(checker, tuple(frames["C"].shape[-2:]))
    _check_arguments(frames, checker, stage, flash)
    flash_names = [n for n in FLASH if n in frames] if flash.mode == "render" else []
    opts = capture_flow_options(pairs.method, pairs.flow_options)
    bar = progress_bar(2 * len(PAIRS) + len(flash_names) * (1 + flash.joint_steps), progress)
    try:
        result = _align_gradients(frames, mask, opts, pairs.global_motion, pairs.refine, max_error, bar)
        _gradient_normals(result, stage)
        if flash_names:
            _align_flash_frames(result, frames, flash_names, checker, flash.direction, flash.source_color,
                                FlashSettings(steps=flash.joint_steps, flow_options=opts), max_error, bar)
        return result
    finally:
        bar.close()
