"""The thesis's Tables 4.9 and 4.10 (chapter 4: the alignment of a light-stage capture) reproduced on
rendered captures of real shapes, with the thesis's published values beside them, and the
flash-frame alignment the thesis could not do. ``experiments/alignment_tables.py`` runs them on the
shared data and writes the results page's tables.

- Table 4.9: the complement of each gradient pair rotated clockwise by 0–40° (4° steps) and
  aligned back by :func:`~torchskin.align.align_pair`; E_align (eq 4.18, μ and σ) of (X, C − X̂).
- Table 4.10: the complement rotated by 8° and its brightness scaled by 1.05–1.35.
- Flash: color transform (M, b), flash fall-off 0.3 and 3–8 px rigid motion of every frame but C;
  :func:`~torchskin.align.align_capture` with and without the rendered color checker; EPE against
  the ground truth over the face mask and E_align before/after.

Example:
    >>> len(THESIS_ROTATION[("1", "X")]) == len(ANGLES), len(THESIS_BRIGHTNESS[("2", "Z")]) == len(BRIGHTNESS)
    (True, True)
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from ...align import FlashOptions, align_capture, align_pair
from ...align.metrics import alignment_error, endpoint_error
from ...capture import Flash, LightStage, Materials, photometric_stereo, render_capture
from ...capture.motion import move_capture
from ...capture.skin_color import pigment_albedo
from ...data.photometric import load_diligent_normals, load_yale

__all__ = ["ANGLES", "BRIGHTNESS", "THESIS_ROTATION", "THESIS_BRIGHTNESS", "READ_NOISE", "SHOT_NOISE", "SUPERSAMPLE",
           "face_sample", "object_sample", "inner_mask", "camera_capture", "gradient_tables", "markdown_tables",
           "flash_experiment", "flash_markdown"]

ANGLES = tuple(range(0, 41, 4))
BRIGHTNESS = (1.05, 1.10, 1.15, 1.20, 1.25, 1.30, 1.35)
# the thesis's Tables 4.9 and 4.10: μ of E_align per gradient pair, samples 1 and 2
THESIS_ROTATION = {
    ("1", "X"): (0.0704, 0.0684, 0.0700, 0.0715, 0.0744, 0.0803, 0.1000, 0.1300, 0.1532, 0.1541, 0.1593),
    ("1", "Y"): (0.0806, 0.0807, 0.0808, 0.0809, 0.0845, 0.0849, 0.1184, 0.1368, 0.1849, 0.2107, 0.2011),
    ("1", "Z"): (0.0739, 0.0712, 0.0715, 0.0750, 0.0741, 0.0915, 0.0998, 0.1249, 0.1583, 0.1634, 0.1513),
    ("2", "X"): (0.0256, 0.0241, 0.0236, 0.0242, 0.0372, 0.0416, 0.0460, 0.0512, 0.0526, 0.0716, 0.0670),
    ("2", "Y"): (0.0287, 0.0276, 0.0275, 0.0291, 0.0340, 0.0416, 0.0456, 0.0631, 0.0710, 0.0842, 0.0884),
    ("2", "Z"): (0.0356, 0.0329, 0.0327, 0.0354, 0.0362, 0.0389, 0.0567, 0.0628, 0.0769, 0.0768, 0.0889),
}
THESIS_BRIGHTNESS = {
    ("1", "X"): (0.0705, 0.0707, 0.0711, 0.0855, 0.1128, 0.1188, 0.1191),
    ("1", "Y"): (0.0806, 0.0809, 0.0810, 0.0819, 0.0825, 0.0837, 0.0862),
    ("1", "Z"): (0.0807, 0.0762, 0.0797, 0.0906, 0.0867, 0.0855, 0.0821),
    ("2", "X"): (0.0239, 0.0240, 0.0268, 0.0243, 0.0306, 0.0407, 0.0481),
    ("2", "Y"): (0.0274, 0.0275, 0.0276, 0.0275, 0.0276, 0.0277, 0.0275),
    ("2", "Z"): (0.0340, 0.0351, 0.0433, 0.0455, 0.0436, 0.0426, 0.0486),
}
READ_NOISE, SHOT_NOISE = 0.002, 5e-5
# camera pixels of the tables' captures integrate 2 × 2 samples: point-sampled silhouettes and
# creases alias, and resampling an aliased frame twice (the rotation, then the alignment) costs
# the DiLiGenT buddha's X pair E_align 0.028 with the true flow at 8° (0.014 integrated)
SUPERSAMPLE = 2
FLASH_M = ((1.10, 0.06, 0.00), (0.02, 0.95, 0.03), (0.04, 0.00, 0.82))
FLASH_B = (0.01, 0.00, 0.02)


def face_sample(root: Path, pad: int = 32, dtype=torch.float64):
    """Normals, mask and a skin albedo of the Yale B02 face, padded so a color chart fits beside it."""
    ys = load_yale(root, dtype)
    n, gray, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    n, gray, valid = (F.pad(t, (pad, pad, pad, pad)) for t in (n, gray, valid))
    mask = valid & (n[:, 2:3] > 0.2)
    pigment = -torch.log((gray / gray[mask].quantile(0.9)).clamp(0.05, 1.0))
    return n * mask, mask, pigment_albedo(pigment) * mask


def object_sample(folder: Path, stride: int = 1, seed: int = 0, dtype=torch.float64):
    """A DiLiGenT shape's normals and mask (every ``stride``-th pixel; 1: the native 612 × 512) with a
    smooth random skin albedo."""
    normals, mask = load_diligent_normals(folder, dtype)
    normals, mask = normals[None, :, ::stride, ::stride], mask[None, :, ::stride, ::stride].bool()
    H, W = normals.shape[-2:]
    g = torch.Generator().manual_seed(seed)
    # blotches at two scales (a sixteenth and a quarter of the object): a flow needs texture to see
    pigment = torch.zeros(1, 1, H, W, dtype=dtype)
    for cells, weight in ((16, 0.6), (64, 0.5)):
        coarse = torch.rand(1, 1, max(2, H * cells // 512), max(2, W * cells // 512), generator=g, dtype=dtype)
        pigment = pigment + weight * F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=False)
    pigment = pigment.clamp_min(0)
    return normals * mask, mask, pigment_albedo(pigment) * mask


def inner_mask(mask, width: int = 2):
    """The mask without its outermost ``width`` pixels: there a resampled frame mixes in the black
    background, which no flow can undo (90 % of the counted pixels of a rotated DiLiGenT pair lie there)."""
    return ~(F.max_pool2d((~mask).to(torch.float64), 2 * width + 1, 1, width) > 0)


def camera_capture(stage, normals, mask, albedo, supersample: int = SUPERSAMPLE):
    """A static capture seen by a camera whose pixels integrate over their area: rendered on a grid
    ``supersample`` times finer (normals and albedo bilinearly upsampled, the mask by nearest
    neighbor) and averaged back, so silhouettes and creases are band-limited as in a photograph.
    The mask is the pixels the subject covers by more than half."""
    if supersample == 1:
        return render_capture(stage, normals, albedo, mask, materials=Materials(specular=None))
    f = supersample
    up_mask = F.interpolate(mask.to(normals.dtype), scale_factor=f, mode="nearest") > 0.5
    up = F.interpolate(normals, scale_factor=f, mode="bilinear", align_corners=False)
    up = up / torch.linalg.vector_norm(up, dim=1, keepdim=True).clamp_min(1e-12) * up_mask
    up_albedo = F.interpolate(albedo, scale_factor=f, mode="bilinear", align_corners=False) * up_mask
    fine = render_capture(stage, up, up_albedo, up_mask, materials=Materials(specular=None))
    cover = F.avg_pool2d(up_mask.to(normals.dtype), f)
    images = {k: F.avg_pool2d(v, f) for k, v in fine.images.items()}
    flows = {k: torch.zeros(v.shape[0], 2, *cover.shape[-2:], dtype=normals.dtype) for k, v in fine.flow.items()}
    return dataclasses.replace(fine, images=images, flow=flows, mask=cover > 0.5)


def _pair_errors(cap, axis: str, angle: float, brightness: float, seed: int):
    """(μ, σ) of E_align over the mask, μ over the inner mask, μ before alignment."""
    moved = move_capture(cap, "rigid", angle=angle, frames=[axis + "c"], read_noise=READ_NOISE,
                         shot_noise=SHOT_NOISE, seed=seed)
    im = moved.images
    pair = align_pair(im["C"], im[axis], brightness * im[axis + "c"], mask=cap.mask)
    inner = alignment_error(pair.aligned, im["C"] - pair.gain[:, None, None, None] * pair.complement,
                            inner_mask(cap.mask))
    return (float(pair.after.e_align[0]), float(pair.after.e_align_std[0]), float(inner.e_align[0]),
            float(pair.before.e_align[0]))


def gradient_tables(shapes: dict, angles=ANGLES, brightness=BRIGHTNESS, stage=None, *, progress=True):
    """E_align (μ, σ) per sample, axis and column, averaged over the sample's shapes."""
    from tqdm.auto import tqdm

    stage = stage or LightStage.dome()
    cols = [("rot", a, 1.0) for a in angles] + [("bright", 8.0, b) for b in brightness]
    results = {}
    total = sum(len(v) for v in shapes.values()) * 3 * len(cols)
    with tqdm(total=total, desc="tables", disable=not progress) as bar:
        for sample, items in shapes.items():
            caps = [camera_capture(stage, n, mask, albedo) for _, n, mask, albedo in items]
            for axis in "XYZ":
                row = {}
                for kind, angle, b in cols:
                    vals = []
                    for j, cap in enumerate(caps):
                        vals.append(_pair_errors(cap, axis, angle, b, seed=j))
                        bar.update(1)
                    mean = tuple(sum(v[i] for v in vals) / len(vals) for i in range(4))
                    # the worst shape's μ: every shape must beat the thesis, not just their mean
                    row[(kind, angle if kind == "rot" else b)] = mean + (max(v[0] for v in vals),)
                results[(sample, axis)] = row
    return results


def markdown_tables(results: dict, angles=ANGLES, brightness=BRIGHTNESS, shapes=None) -> tuple[str, bool]:
    """The tables side by side with the thesis's, and whether every shape's μ is ≤ the thesis's at every column."""
    results_shapes = shapes or {}
    ok = True
    parts = []
    for kind, cols, thesis, title in (
            ("rot", angles, THESIS_ROTATION, "Table 4.9 — complement rotated clockwise by r°"),
            ("bright", brightness, THESIS_BRIGHTNESS, "Table 4.10 — complement rotated 8° and scaled by b")):
        head = "r" if kind == "rot" else "b"
        lines = [f"**{title}**", "",
                 "| sample | pair | | " + " | ".join(f"{head} = {c:g}" for c in cols) + " |",
                 "|---|---|---|" + "---|" * len(cols)]
        for (sample, axis), row in results.items():
            full = dict(zip(ANGLES if kind == "rot" else BRIGHTNESS, thesis[(sample, axis)]))
            ours = [row[(kind, c)] for c in cols]
            th = [full[c] for c in cols]
            ok &= all(o[4] <= t for o, t in zip(ours, th))
            lines.append(f"| {sample} | {axis} − {axis}̂ | ours μ | " + " | ".join(f"{o[0]:.4f}" for o in ours) + " |")
            lines.append("| | | ours σ | " + " | ".join(f"{o[1]:.4f}" for o in ours) + " |")
            lines.append("| | | thesis μ | " + " | ".join(f"{t:.4f}" for t in th) + " |")
            if len(results_shapes.get(sample, ())) > 1:
                lines.append("| | | ours μ, worst shape | " + " | ".join(f"{o[4]:.4f}" for o in ours) + " |")
            lines.append("| | | ours μ, inner mask | " + " | ".join(f"{o[2]:.4f}" for o in ours) + " |")
            lines.append("| | | before alignment μ | " + " | ".join(f"{o[3]:.4f}" for o in ours) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n", ok


def flash_experiment(name, n, mask, albedo, stage, *, checker: bool, exposure: float = math.pi, seed: int = 0,
                     progress=False):
    """Align a moved capture with flash color transform and fall-off 0.3; EPE and E_align per frame."""
    M, b = torch.tensor(FLASH_M, dtype=n.dtype), torch.tensor(FLASH_B, dtype=n.dtype)
    cap = render_capture(stage, n, albedo, mask, flash=Flash(transform=(M, b), falloff=0.3, exposure=exposure),
                         checker="top-left" if checker else None)
    moved = move_capture(cap, "rigid", magnitude=(3.0, 8.0), seed=seed, read_noise=READ_NOISE,
                         shot_noise=SHOT_NOISE)
    t0 = time.perf_counter()
    res = align_capture(moved.images, mask=mask, flash=FlashOptions(direction=stage.flash_direction),
                        checker=cap.truth["checker"] if checker else None, stage=stage, progress=progress)
    seconds = time.perf_counter() - t0
    epe = {k: float(endpoint_error(res.flows[k], moved.flow[k], mask)[0]) for k in res.flows if k != "C"}
    pair = sum(float(res.after[a].e_align[0]) for a in "XYZ") / 3
    inner = res.alignment_errors(inner_mask(mask))
    pair_inner = sum(float(inner[a].e_align[0]) for a in "XYZ") / 3
    return {"name": name, "exposure": exposure, "result": res, "moved": moved, "still": cap, "epe": epe,
            "pair_e_align": pair,
            "inner": inner, "pair_inner": pair_inner, "seconds": seconds}


def flash_markdown(runs) -> tuple[str, bool]:
    ok = True
    lines = ["| shape | stage | flash exposure | checker | frame | EPE (px) | E_align before | E_align after | "
             "after / gradient pairs' | inner mask: after, / pairs' | fall-off k (true 0.3) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for stage_name, checker, r in runs:
        res = r["result"]
        for f in ("flash_cross", "flash_co"):
            ratio = float(res.after[f].e_align[0]) / max(r["pair_e_align"], 1e-12)
            # the criterion: the cross-polarized frame everywhere; the co-polarized one, compared in the
            # UV plane (a third of the signal), when exposed like C
            if f == "flash_cross" or r["exposure"] == math.pi:
                ok &= r["epe"][f] < 1.0 and ratio <= 1.5
            inner = float(r["inner"][f].e_align[0])
            expo = "π (like C)" if r["exposure"] == math.pi else f"{r['exposure']:g}"
            lines.append(f"| {r['name']} | {stage_name} | {expo} | {'yes' if checker else 'no'} | {f} | {r['epe'][f]:.3f} | "
                         f"{float(res.before[f].e_align[0]):.4f} | {float(res.after[f].e_align[0]):.4f} | "
                         f"{ratio:.2f} | {inner:.4f}, {inner / max(r['pair_inner'], 1e-12):.2f} | "
                         f"{float(res.flash_falloff[f][0]):.3f} |")
    return "\n".join(lines) + "\n", ok
