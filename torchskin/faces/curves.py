"""Radiance curves of face regions (conventions: Faces and age, thesis §5.2): per subject × region × channel, the
flash frame's radiance against θ, the angle between the normal and the flash/view direction,
0–70° only, averaged in angle bins (or the thesis's sampled pixels), as :class:`Measurements`.

The flash sits beside the camera, the retro-reflection case (conventions: Angles and frames): θ_i = θ_s = θ and
φ_s = π. When ``dataset.yaml`` puts the flash off the camera axis, θ_i is the angle to the flash
(the binning angle), θ_s the bin's mean angle to the camera, and φ_s stays π (a small offset).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from typing import Mapping

import torch
from torch import Tensor

from ..align import INTERPOLATION, PAIRS, align_capture
from ..align.capture_options import from_flat
from ..geometry.warp import warp
from ..capture.photometry import spherical_gradient_normals
from ..capture.stage import FLASH, GRADIENTS
from ..measurements import Measurements
from ..protocol import RGB
from .curve_options import FaceCurveOptions
from .dataset import DatasetError, FaceDataset, SubjectFrames
from .face_shape import REGION_LABELS, REGION_NAMES
from .regions import FaceNotFoundError, FaceRegions, face_regions


@dataclass(frozen=True)
class Skip:
    """A subject (``region`` None) or one region of a subject left out, and why."""

    subject: str
    region: str | None
    reason: str


@dataclass
class FaceCurves:
    """Curves of a cohort.

    Attributes:
        measurements: :class:`Measurements`, radiance ``(S, 4, C, K)`` for subjects × regions ×
            channels; angles ``(S, 4, 1, K)``; ``weight`` 0 where there is no data (NaN radiance).
        subjects, ages, covariates, regions, channels: subject ids and ages ``(S,)``, covariates
            (column → list, as in the dataset), region and channel names.
        counts: ``(S, 4, K)`` pixels behind each point (per region; the same for every channel).
        stderr: ``(S, 4, C, K)`` standard error of each bin mean (NaN with fewer than 2 pixels).
        usable: ``(S, 4)`` regions with a curve (False for the ones in ``skipped``).
        skipped: :class:`Skip` records — subjects left out entirely and regions without a curve.
        face_regions: subject → :class:`FaceRegions` used (labels stored as uint8).
        mode, bin_edges_deg: ``"bins"`` with its edges ``(K + 1,)``, or ``"pixels"`` (edges None).
        saturated: subject → pixels left out as saturated (at full scale in any flash channel).
    """

    measurements: Measurements
    subjects: tuple[str, ...]
    ages: Tensor
    covariates: dict[str, list]
    regions: tuple[str, ...]
    channels: tuple[str, ...]
    counts: Tensor
    stderr: Tensor
    usable: Tensor
    skipped: list[Skip] = field(default_factory=list)
    face_regions: dict[str, FaceRegions] = field(default_factory=dict)
    mode: str = "bins"
    bin_edges_deg: Tensor | None = None
    saturated: dict[str, int] = field(default_factory=dict)

    def curve(self, subject: str, region: str, channel: str) -> tuple[Tensor, Tensor]:
        """``(θ in degrees, radiance)`` of one curve, empty points dropped."""
        s, r, c = self.subjects.index(subject), self.regions.index(region), self.channels.index(channel)
        m = self.measurements
        rad = m.radiance[s, r, c]
        theta = torch.broadcast_to(m.theta_i, m.radiance.shape)[s, r, c]
        keep = torch.isfinite(rad)
        return torch.rad2deg(theta[keep]), rad[keep]


def subject_normals(frames: SubjectFrames) -> tuple[Tensor, Tensor]:
    """Normals ``(3, H, W)`` and their validity ``(1, H, W)``: the normal map when the subject has
    one, else the spherical-gradient normals of its seven frames (conventions: Spherical gradient illumination, complement form)."""
    if frames.normals is not None:
        n = frames.normals
        valid = (torch.linalg.vector_norm(n, dim=0, keepdim=True) > 0.5) & (n[2:3] > 0)
        return n, valid
    im = frames.images
    missing = [g for g in GRADIENTS if g not in im]
    if missing:
        raise DatasetError(f"no normals file and missing gradient frame(s) {', '.join(missing)}", frames.subject)
    n, _, valid = spherical_gradient_normals(*(im[g][None] for g in GRADIENTS))
    return n[0], valid[0] & (n[0, 2:3] > 0)


def align_subject(frames: SubjectFrames, **options) -> SubjectFrames:
    """The subject's frames aligned onto ``C`` by :func:`torchskin.align.align_capture` (conventions: Alignment).

    Gradient frames are replaced by their aligned versions, each complement scaled by its gain g
    so that :func:`subject_normals` gives align_capture's normals. Flash frames (unless
    ``flash="skip"``) are resampled along their flows but keep their own photometry: align_capture
    returns them color-corrected into the LEDs' color space, and the curves are the flash's radiance.

    Args:
        frames: one subject's capture with RGB gradient frames (and flash frames of the same size).
        **options: for :func:`~torchskin.align.align_capture` (``flash``, ``joint_steps``,
            ``max_error``, ``method``, ...); ``mask`` is the subject's mask, ``progress`` off.

    Raises:
        DatasetError: frames align_capture refuses (e.g. gray) or flags as failed, named with E_align, or
            gradient pairs that do not add up to C (:meth:`~torchskin.align.AlignedCapture.problems`).
    """
    for key in ("images", "mask", "progress"):
        if key in options:
            raise ValueError(f"align options: {key!r} is set by align_subject")
    im = frames.images
    missing = [g for g in GRADIENTS if g not in im]
    if missing:
        raise DatasetError(f"alignment needs the gradient frame(s) {', '.join(missing)}", frames.subject)
    names = list(GRADIENTS) + ([f for f in FLASH if f in im] if options.get("flash", "render") != "skip" else [])
    dtype = torch.promote_types(im["C"].dtype, torch.float32)
    batch = {n: im[n][None].to(dtype) for n in names}
    mask = None if frames.mask is None else frames.mask[None]
    try:
        res = align_capture(batch, mask, progress=False, **from_flat(options))
    except ValueError as exc:
        raise DatasetError(f"alignment failed: {exc}", frames.subject) from None
    if res.problems(0):     # the cause, before its symptom (E_align that alignment cannot lower)
        raise DatasetError("; ".join(res.problems(0)), frames.subject)
    bad = [n for n in res.failed if bool(res.failed[n].any())]
    if bad:
        detail = ", ".join(f"{n} (E_align {float(res.before[n].e_align[0]):.3f} → "
                           f"{float(res.after[n].e_align[0]):.3f})" for n in bad)
        raise DatasetError(f"alignment failed for {detail}; align=False takes the frames as registered",
                           frames.subject)
    images = dict(im)
    for g, c in PAIRS:
        images[g] = res.images[g][0].to(im[g].dtype)
        images[c] = (res.gains[g][0] * res.images[c][0]).to(im[c].dtype)
    for n in names:
        if n in FLASH:
            images[n] = warp(batch[n], res.flows[n], mode=INTERPOLATION)[0].to(im[n].dtype)
    return replace(frames, images=images)


def _bin_region(theta: Tensor, values: Tensor, edges: Tensor, min_count: int):
    """Bin means ``(C, K)``, stderr ``(C, K)``, mean θ ``(K,)`` and counts ``(K,)``."""
    K = edges.numel() - 1
    idx = torch.bucketize(theta, edges[1:-1], right=True)
    counts = torch.bincount(idx, minlength=K).to(torch.float64)
    tsum = torch.bincount(idx, weights=theta, minlength=K)
    C = values.shape[0]
    sums = torch.stack([torch.bincount(idx, weights=values[c], minlength=K) for c in range(C)])
    sq = torch.stack([torch.bincount(idx, weights=values[c] ** 2, minlength=K) for c in range(C)])
    ok = counts >= min_count
    n = counts.clamp_min(1)
    mean = torch.where(ok, sums / n, torch.full_like(sums, math.nan))
    var = ((sq - sums ** 2 / n) / (n - 1).clamp_min(1)).clamp_min(0)
    se = torch.where(ok & (counts >= 2), torch.sqrt(var / n), torch.full_like(var, math.nan))
    centers = (edges[:-1] + edges[1:]) / 2
    theta_mean = torch.where(ok, tsum / n, centers)
    return mean, se, theta_mean, torch.where(ok, counts, torch.zeros_like(counts))


def extract_curves(dataset: FaceDataset, options: FaceCurveOptions | None = None, *, subjects=None,
                   progress: bool | None = None, dtype=torch.float64) -> FaceCurves:
    """Radiance against θ per subject × region × channel.

    Args:
        dataset: a :class:`FaceDataset` (subjects are read one at a time).
        options: :class:`FaceCurveOptions` (default: 2° bins to 70°, bin means weighted by counts).
        subjects: ids to use (default: all).
        progress: a progress bar over subjects (default: on a TTY).

    Subjects whose frames fail to load or to align (a frame align_capture flags as failed is never
    used), whose face is not found, or whose flash frame has another channel count than most
    subjects' (RGB on a tie) are left out and listed in ``skipped``.

    Returns:
        :class:`FaceCurves`.
    """
    o = options or FaceCurveOptions()
    o.check()
    names = list(dataset.subjects) if subjects is None else [str(s) for s in subjects]
    for s in names:
        dataset.index(s)
    from tqdm.auto import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    K, edges = _angle_bins(o.mode, o.bin_width_deg, o.max_angle_deg, o.pixels)
    edges_rad = None if edges is None else torch.deg2rad(edges)
    flash_dir = dataset.flash_direction.to(torch.float64)
    retro = bool(torch.allclose(flash_dir, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-6))
    sampling = _Sampling(o.mode, K, edges_rad, math.radians(o.max_angle_deg), o.max_angle_deg, o.min_pixels,
                         o.min_bin_count, flash_dir, retro, torch.Generator().manual_seed(o.seed))
    kept, rows, skipped, maps, saturated, layouts = [], [], [], {}, {}, {}
    for sid in tqdm(names, desc="curves", unit="subject", disable=not show):
        try:
            frames, normals, valid, regions = _subject_inputs(dataset.load(sid), o.align, dict(o.align_options or {}))
        except (DatasetError, FaceNotFoundError) as exc:
            skipped.append(Skip(sid, None, str(exc)))
            continue
        flash, saturated[sid] = _unsaturated_flash(frames, valid)
        layouts[sid] = RGB if flash.shape[0] == 3 else ("gray",)
        rows.append(_subject_curves(sid, flash, normals, valid, frames.mask, regions.labels, sampling, skipped))
        maps[sid] = FaceRegions(regions.labels.to(torch.uint8), regions.source, regions.box, regions.nose_tip,
                                regions.brow_row, regions.half_size, regions.notes)
        kept.append(sid)
    if not kept:
        reasons = "; ".join(f"{s.subject}: {s.reason}" for s in skipped[:3])
        raise ValueError(f"extract_curves: no subject gave curves ({reasons})")
    channels, kept, rows = _keep_cohort_layout(layouts, kept, rows, maps, skipped)
    rad, se, th_i, th_s, counts, usable = (torch.stack([r[k] for r in rows]) for k in range(6))
    w = _curve_weights(o.weights, rad, se, counts)
    if o.bin_angle == "center":
        th_i, th_s = _shared_angles(edges_rad, th_s, counts, retro)
    meas = Measurements(th_i.to(dtype), th_s.to(dtype), torch.full_like(th_i, math.pi).to(dtype), rad.to(dtype),
                        w.to(dtype))
    idx = [dataset.index(s) for s in kept]
    covariates = {k: [v[i] for i in idx] for k, v in dataset.covariates.items()}
    return FaceCurves(meas, tuple(kept), dataset.ages[idx].clone(), covariates, REGION_NAMES, channels, counts,
                      se.to(dtype), usable, skipped, maps, o.mode, edges, {k: saturated[k] for k in kept})


def _unsaturated_flash(frames: SubjectFrames, valid: Tensor) -> tuple[Tensor, int]:
    """The subject's cross-polarized flash frame ``(C, H, W)`` (float64) with saturated pixels (at the
    file's maximum, full scale 1 once read, in any channel) set to NaN, left out as no data; and their count."""
    flash = frames.images["flash_cross"].to(torch.float64)
    clipped = (flash >= 1.0).any(0) & valid[0]
    return torch.where(clipped, torch.full_like(flash, math.nan), flash), int(clipped.sum())


def _keep_cohort_layout(layouts: Mapping[str, tuple[str, ...]], kept: list, rows: list, maps: dict, skipped: list):
    """The channels most subjects' flash frames have (RGB on a tie), and ``kept``/``rows`` without the
    subjects whose frames have others (dropped from ``maps``, recorded in ``skipped``)."""
    counts = {ch: sum(1 for v in layouts.values() if v == ch) for ch in set(layouts.values())}
    channels = max(counts, key=lambda ch: (counts[ch], ch == RGB))
    odd = {sid for sid, ch in layouts.items() if ch != channels}
    for sid in kept:
        if sid in odd:
            skipped.append(Skip(sid, None, f"flash frame has {len(layouts[sid])} channel(s), the cohort's "
                                           f"{len(channels)} ({counts[channels]} of {len(kept)} subjects)"))
            del maps[sid]
    return channels, [sid for sid in kept if sid not in odd], [r for sid, r in zip(kept, rows) if sid not in odd]


def _angle_bins(mode: str, bin_width_deg: float, max_angle_deg: float, pixels: int) -> tuple[int, Tensor | None]:
    """Points per curve K and, for ``"bins"``, the bin edges in degrees ``(K + 1,)``."""
    if mode != "bins":
        return pixels, None
    K = max(1, math.ceil(max_angle_deg / bin_width_deg - 1e-9))
    return K, torch.linspace(0, K * bin_width_deg, K + 1, dtype=torch.float64).clamp(max=max_angle_deg)


@dataclass(frozen=True)
class _Sampling:
    """How every subject's regions become curves (the options of :func:`extract_curves`)."""

    mode: str
    K: int
    edges_rad: Tensor | None
    max_theta: float
    max_angle_deg: float
    min_pixels: int
    min_bin_count: int
    flash_dir: Tensor
    retro: bool
    generator: torch.Generator


def _subject_inputs(frames: SubjectFrames, align, align_options: dict):
    """A subject's frames (aligned where ``align`` says), normals, their validity and face regions."""
    if align is True or (align == "auto" and frames.normals is None):
        frames = align_subject(frames, **align_options)
    normals, valid = subject_normals(frames)
    return frames, normals, valid, face_regions(frames, normals)


def _subject_curves(sid: str, flash: Tensor, normals: Tensor, valid: Tensor, mask: Tensor | None, labels: Tensor,
                    sampling: _Sampling, skipped: list):
    """One subject's curves: radiance and stderr ``(R, C, K)``, θ_i and θ_s ``(R, 1, K)``, counts
    ``(R, K)`` and the regions with a curve ``(R,)``; a region with too few pixels is added to
    ``skipped``."""
    sp = sampling
    n = normals.to(torch.float64)
    cos_f = torch.einsum("i,ihw->hw", sp.flash_dir, n).clamp(-1, 1)
    theta_f = torch.acos(cos_f)
    theta_v = torch.acos(n[2].clamp(-1, 1))
    usable = valid[0] & (cos_f > 0) & (theta_f <= sp.max_theta + 1e-12) & torch.isfinite(flash).all(0)
    if mask is not None:
        usable &= mask[0]
    R, C, K = len(REGION_NAMES), flash.shape[0], sp.K
    rad = torch.full((R, C, K), math.nan, dtype=torch.float64)
    se = torch.full((R, C, K), math.nan, dtype=torch.float64)
    th_i = torch.zeros(R, 1, K, dtype=torch.float64)
    th_s = torch.zeros(R, 1, K, dtype=torch.float64)
    cnt = torch.zeros(R, K, dtype=torch.float64)
    ok = torch.zeros(R, dtype=torch.bool)
    for r, region in enumerate(REGION_NAMES):
        sel = usable & (labels.to(usable.device) == REGION_LABELS[region])
        count = int(sel.sum())
        if sp.mode == "bins":
            th_i[r, 0] = (sp.edges_rad[:-1] + sp.edges_rad[1:]) / 2
        if count < sp.min_pixels:
            skipped.append(Skip(sid, region, f"{count} usable pixels at θ ≤ {sp.max_angle_deg:g}° "
                                             f"(fewer than {sp.min_pixels})"))
            th_s[r] = th_i[r]
            continue
        ok[r] = True
        tf, tv, vals = theta_f[sel], theta_v[sel], flash[:, sel]
        if sp.mode == "bins":
            mean, s_e, tmean, counts = _bin_region(tf, torch.cat([vals, tv[None]]), sp.edges_rad, sp.min_bin_count)
            rad[r], se[r], th_i[r, 0], cnt[r] = mean[:-1], s_e[:-1], tmean, counts
            # θ_s: the bins' mean angle to the camera (the same as θ_i for a co-located flash)
            th_s[r, 0] = tmean if sp.retro else torch.where(counts > 0, mean[-1], tmean)
        else:
            pick = torch.randperm(count, generator=sp.generator)[:K]
            m = pick.numel()
            rad[r, :, :m] = vals[:, pick]
            th_i[r, 0, :m] = tf[pick]
            th_s[r, 0, :m] = tf[pick] if sp.retro else tv[pick]
            cnt[r, :m] = 1
    return rad, se, th_i, th_s, cnt, ok


def _curve_weights(weights: str, rad: Tensor, se: Tensor, counts: Tensor) -> Tensor:
    """Per-point weights ``(S, R, C, K)``, 0 where there is no data, mean 1 over each curve's points."""
    if weights == "counts":
        w = counts[:, :, None, :].expand_as(rad).clone()
    elif weights == "stderr":
        w = torch.where(torch.isfinite(se) & (se > 0), 1 / se.clamp_min(1e-12) ** 2, torch.zeros_like(se))
    else:
        w = torch.ones_like(rad)
    w = torch.where(torch.isfinite(rad), w, torch.zeros_like(w))
    mean_w = w.sum(-1, keepdim=True) / (w > 0).sum(-1, keepdim=True).clamp_min(1)
    return w / mean_w.clamp_min(1e-300)


def _shared_angles(edges_rad: Tensor, th_s: Tensor, counts: Tensor, retro: bool) -> tuple[Tensor, Tensor]:
    """``bin_angle="center"``: θ_i the bin centers ``(K,)``, θ_s the same for a co-located flash, else
    each bin's mean angle to the camera over the curves that have the bin."""
    th_i = (edges_rad[:-1] + edges_rad[1:]) / 2
    if retro:
        return th_i, th_i
    filled = (counts > 0).unsqueeze(2).to(th_s.dtype)
    n_filled = filled.sum((0, 1, 2))
    return th_i, torch.where(n_filled > 0, (th_s * filled).sum((0, 1, 2)) / n_filled.clamp_min(1), th_i)
