"""End-point error and CPU time of the variational flow vs OpenCV DeepFlow, DIS-medium and TV-L1.

    python experiments/bench_align.py [--quick] [--size 512] [--pairs 3] [--threads 1] [--data DIR]
                                      [--leave-out tvl1] [--portraits N] [--gradient-portraits N]
                                      [--legs synthetic real gradient]

Three legs, every method on the same frames in the same process, one thread each (``--threads``):

- **synthetic**: a multi-scale color texture (skin-like blotches and fine grain), moved by a known
  flow up to 8 px — rigid (rotation + translation) or non-rigid (a smooth bicubic field) — with
  Gaussian noise (σ = 0.01 of the range) on both frames. EPE is averaged inside a 16 px margin.
- **real**: the 60 FairFace portraits (``fairface_sample``, 448² sRGB JPEG, decoded to linear with
  the exact sRGB EOTF) and frontally lit Yale B02 frames, each warped by its own known smooth flow
  (≤ 5 px) plus a rotation (≤ 3°) about the center, noise σ 0.01 on both frames. EPE is averaged
  inside the face: an ellipse in the middle of the portrait (FairFace crops are centered on the
  face) or, on Yale B, the lit face of the frontal frame.
- **gradient-lit**: frames lit as a light stage's spherical gradients light a face, bright on one
  side and dark on the other: the first 12 portraits and the Yale B02 frames of the real leg, each
  multiplied by a linear ramp from 0.05 to 1 across the face (bright left, right and top: the
  contrast of a pattern P = (1 + ω)/2), and the 32 Yale B02 frames lit from |azimuth| ≥ 50°;
  warped and noised as in the real leg (:mod:`torchskin.align.flow.warped_photos` makes the pairs
  of both real legs). On the dark side the skin's texture is a few grey levels under the same
  noise, and the ramp's own gradient competes with it. "ours" runs under the preset that the capture
  code picks for such frames (``preset="gradient"``), "ours same-light" under the defaults. Its
  last rows are the mean over its groups.

The truth is in the warp convention: ``reference = warp(moving, truth)`` (then noise). Time is CPU
time of the process (``time.process_time``: robust to other work on the same cores) and, in
brackets, wall time. Ratios are against DeepFlow measured in the same run. ``--quick`` runs a
handful of pairs for development; ``--leave-out tvl1`` drops a method (TV-L1 takes ≈ 5× DeepFlow's
time), ``--portraits N`` the first N FairFace portraits of the real leg, ``--gradient-portraits N``
those of the gradient-lit leg, ``--legs`` some legs only.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import torch
import torch.nn.functional as F

from torchskin.align import endpoint_error, optical_flow, warp
from torchskin.align.flow.warped_photos import RAMP_LOW, RAMPS, SIDE_AZIMUTH, YALE_FRAMES, gradient_pairs, real_pairs

METHODS = {"ours": {}, "deepflow": {"method": "deepflow"}, "dis-medium": {"method": "dis", "preset": "medium"},
           "tvl1": {"method": "tvl1"}}
LEGS = ("synthetic", "real", "gradient")


# --------------------------------------------------------------------------- synthetic leg

def texture(size: int, g: torch.Generator) -> torch.Tensor:
    octaves = [F.interpolate(torch.rand(1, 3, max(size // k, 2), max(size // k, 2), generator=g),
                             size=(size, size), mode="bicubic", align_corners=False) * (k / size) ** 0.3
               for k in (2, 4, 8, 16, 32, 64)]
    img = sum(octaves)
    img = img - img.amin()
    return img / img.amax()


def motion(kind: str, size: int, magnitude: float, g: torch.Generator) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32),
                            indexing="ij")
    if kind == "rigid":
        t = (torch.rand(2, generator=g) * 2 - 1) * magnitude * 0.6
        ang = float((torch.rand(1, generator=g) * 2 - 1)) * magnitude * 0.4 / (size / 2)
        c, s = torch.cos(torch.tensor(ang)), torch.sin(torch.tensor(ang))
        x0, y0 = xs - (size - 1) / 2, ys - (size - 1) / 2
        return torch.stack([c * x0 - s * y0 - x0 + t[0], s * x0 + c * y0 - y0 + t[1]])[None]
    coarse = (torch.rand(1, 2, 4, 4, generator=g) * 2 - 1) * magnitude
    return F.interpolate(coarse, size=(size, size), mode="bicubic", align_corners=True)


def pair(kind: str, size: int, seed: int, magnitude: float = 8.0, noise: float = 0.01):
    g = torch.Generator().manual_seed(seed)
    moving = texture(size, g)
    truth = motion(kind, size, magnitude, g)
    truth = truth * (magnitude / truth.norm(dim=1).amax())                   # largest displacement = magnitude
    reference = warp(moving, truth)
    reference = reference + noise * torch.randn(reference.shape, generator=g)
    moving = moving + noise * torch.randn(moving.shape, generator=g)
    mask = torch.zeros(1, 1, size, size, dtype=torch.bool)
    mask[..., 16:-16, 16:-16] = True
    return reference, moving, truth, mask


def synthetic_pairs(size: int, pairs: int):
    for kind in ("rigid", "nonrigid"):
        for i in range(pairs):
            yield kind, pair(kind, size, 1000 * (kind == "nonrigid") + i)


# --------------------------------------------------------------------------- measurement

def measure(pairs, methods: dict) -> dict:
    """``{group: {method: (mean EPE, mean CPU s, mean wall s)}}`` over the pairs of each group."""
    sums: dict = {}
    for group, (ref, mov, truth, mask) in pairs:
        rows = sums.setdefault(group, {m: [0.0, 0.0, 0.0, 0] for m in methods})
        for name, kw in methods.items():
            t0, w0 = time.process_time(), time.perf_counter()
            flow = optical_flow(ref, mov, **kw)
            rows[name][1] += time.process_time() - t0
            rows[name][2] += time.perf_counter() - w0
            rows[name][0] += float(endpoint_error(flow, truth, mask))
            rows[name][3] += 1
    return {g: {m: tuple(v / n for v in vals) for m, (*vals, n) in rows.items()} for g, rows in sums.items()}


def print_table(leg: str, results: dict, *, mean: bool = False) -> None:
    """One row per group and method (``mean``: and per method the mean over the groups)."""
    if mean:
        methods = next(iter(results.values()))
        results = {**results, "mean of the groups": {
            m: tuple(sum(res[m][i] for res in results.values()) / len(results) for i in range(3)) for m in methods}}
    print(f"\n{leg} leg\n\n| frames | method | EPE (px) | CPU s (wall s) | EPE / DeepFlow | CPU / DeepFlow |")
    print("|---|---|---|---|---|---|")
    for group, res in results.items():
        ref_epe, ref_t = res["deepflow"][0], res["deepflow"][1]
        for name, (epe, t, wall) in res.items():
            print(f"| {group} | {name} | {epe:.3f} | {t:.2f} ({wall:.2f}) | {epe / ref_epe:.2f} | {t / ref_t:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a handful of pairs (development)")
    ap.add_argument("--size", type=int, default=512, help="synthetic frame side in pixels (default 512)")
    ap.add_argument("--pairs", type=int, default=3, help="synthetic pairs per motion kind (default 3)")
    ap.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads (default 1)")
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("TORCHSKIN_DATA", "../shared/data")),
                    help="the real data's folder (default $TORCHSKIN_DATA or ../shared/data)")
    ap.add_argument("--leave-out", nargs="*", default=[], choices=[m for m in METHODS if m not in ("ours", "deepflow")],
                    help="methods not to run (ours and DeepFlow always run: the ratios need them)")
    ap.add_argument("--portraits", type=int, default=None, help="FairFace portraits in the real leg (default 60; 6 quick)")
    ap.add_argument("--gradient-portraits", type=int, default=None,
                    help="FairFace portraits in the gradient-lit leg, each under every ramp (default 12; 2 quick)")
    ap.add_argument("--legs", nargs="*", default=list(LEGS), choices=LEGS, help="the legs to run (default all)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    portraits, ramped, yale, pairs = (6, 2, 2, 1) if args.quick else (60, 12, len(YALE_FRAMES), args.pairs)
    portraits = portraits if args.portraits is None else args.portraits
    ramped = ramped if args.gradient_portraits is None else args.gradient_portraits
    methods = {k: v for k, v in METHODS.items() if k not in args.leave_out}
    print(f"threads: torch {torch.get_num_threads()}, OpenCV {cv2.getNumThreads()}; synthetic {args.size}², "
          f"motion ≤ 8 px, {pairs} pair(s) per kind; real: {portraits} FairFace portraits + {yale} Yale B02 "
          f"frames, smooth flow ≤ 5 px + rotation ≤ 3°; gradient-lit: {ramped} portraits + {yale} Yale B02 frames "
          f"× ramps {RAMP_LOW}–1 bright {'/'.join(RAMPS)}, + the Yale B02 frames lit from |azimuth| ≥ "
          f"{SIDE_AZIMUTH:.0f}°; noise σ 0.01; methods {', '.join(methods)}")
    optical_flow(*pair("rigid", 64, 99)[:2])                                  # warm-up
    if "synthetic" in args.legs:
        print_table("synthetic", measure(synthetic_pairs(args.size, pairs), methods))
    if "real" in args.legs:
        print_table("real", measure(real_pairs(args.data, portraits, yale), methods))
    if "gradient" in args.legs:
        # ours under the preset that the capture code picks for gradient frames, and under the defaults
        ramp_methods = {**methods, "ours": {"preset": "gradient"}}
        ramp_methods = {"ours": ramp_methods.pop("ours"), "ours same-light": {}, **ramp_methods}
        print_table("gradient-lit", measure(gradient_pairs(args.data, ramped, yale), ramp_methods), mean=True)


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_align"))
