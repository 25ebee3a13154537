"""End-point error and CPU time of the variational flow vs OpenCV DeepFlow, DIS-medium and TV-L1.

    python experiments/bench_align.py [--quick] [--size 512] [--pairs 3] [--threads 1] [--data DIR]
                                      [--leave-out tvl1] [--portraits N]

Two legs, every method on the same frames in the same process, one thread each (``--threads``):

- **synthetic**: a multi-scale color texture (skin-like blotches and fine grain), moved by a known
  flow up to 8 px — rigid (rotation + translation) or non-rigid (a smooth bicubic field) — with
  Gaussian noise (σ = 0.01 of the range) on both frames. EPE is averaged inside a 16 px margin.
- **real**: the 60 FairFace portraits (``fairface_sample``, 448² sRGB JPEG, decoded to linear with
  the exact sRGB EOTF) and frontally lit Yale B02 frames, each warped by its own known smooth flow
  (≤ 5 px) plus a rotation (≤ 3°) about the center, noise σ 0.01 on both frames. EPE is averaged
  inside the face: an ellipse in the middle of the portrait (FairFace crops are centered on the
  face) or, on Yale B, the lit face of the frontal frame.

The truth is in the warp convention: ``reference = warp(moving, truth)`` (then noise). Time is CPU
time of the process (``time.process_time``: robust to other work on the same cores) and, in
brackets, wall time. Ratios are against DeepFlow measured in the same run. ``--quick`` runs a
handful of pairs for development; ``--leave-out tvl1`` drops a method (TV-L1 takes ≈ 5× DeepFlow's
time), ``--portraits N`` the first N FairFace portraits of the real leg.
"""
from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from torchskin.align import endpoint_error, optical_flow, warp

METHODS = {"ours": {}, "deepflow": {"method": "deepflow"}, "dis-medium": {"method": "dis", "preset": "medium"},
           "tvl1": {"method": "tvl1"}}
YALE_FRAMES = ("A+000E+00", "A+000E+20", "A+000E-20", "A+010E+00", "A-010E+00", "A+020E-10", "A-020E+10",
               "A+025E+00")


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


# --------------------------------------------------------------------------- real leg

def srgb_to_linear(v: torch.Tensor) -> torch.Tensor:
    """The exact sRGB EOTF (IEC 61966-2-1) of values in [0, 1]."""
    return torch.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def real_motion(H: int, W: int, g: torch.Generator, smooth: float = 5.0, degrees: float = 3.0) -> torch.Tensor:
    """A smooth bicubic field of largest displacement ≤ ``smooth`` px plus a rotation of ≤ ``degrees``
    about the frame center, both drawn from ``g``."""
    coarse = torch.rand(1, 2, 4, 4, generator=g) * 2 - 1
    field = F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=True)
    field = field * (smooth * float(torch.rand(1, generator=g)) / field.norm(dim=1).amax())
    ang = math.radians(degrees * float(torch.rand(1, generator=g) * 2 - 1))
    ys, xs = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32),
                            indexing="ij")
    x0, y0 = xs - (W - 1) / 2, ys - (H - 1) / 2
    rot = torch.stack([math.cos(ang) * x0 - math.sin(ang) * y0 - x0, math.sin(ang) * x0 + math.cos(ang) * y0 - y0])
    return field + rot[None]


def fairface_frames(root: Path, count: int):
    files = sorted((root / "fairface_sample").glob("fairface_*.jpg"))[:count]
    if not files and count:
        raise SystemExit(f"no FairFace portraits in {root / 'fairface_sample'} (give --data)")
    for f in files:
        bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
        rgb = torch.from_numpy(np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))).float()[None] / 255
        H, W = rgb.shape[-2:]
        ys, xs = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32),
                                indexing="ij")
        face = ((xs - 0.5 * W) / (0.2 * W)) ** 2 + ((ys - 0.45 * H) / (0.27 * H)) ** 2 <= 1
        yield f.stem, srgb_to_linear(rgb), face[None, None]


def yale_frames(root: Path, count: int):
    folder = root / "yaleB02"
    read = lambda tag: torch.from_numpy(cv2.imread(str(folder / f"yaleB02_P00{tag}.pgm"),
                                                   cv2.IMREAD_GRAYSCALE)).float()[None, None] / 255
    if not (folder / "yaleB02_P00A+000E+00.pgm").exists():
        raise SystemExit(f"no Yale B02 frames in {folder} (give --data)")
    face = F.avg_pool2d(read("A+000E+00"), 9, 1, 4) > 0.15
    face[..., :12, :] = face[..., -12:, :] = face[..., :12] = face[..., -12:] = False
    for tag in YALE_FRAMES[:count]:
        yield f"yaleB02 {tag}", read(tag), face


def real_pairs(root: Path, portraits: int, yale: int, noise: float = 0.01):
    frames = list(fairface_frames(root, portraits)) + list(yale_frames(root, yale))
    for k, (name, moving, face) in enumerate(frames):
        g = torch.Generator().manual_seed(k)
        truth = real_motion(*moving.shape[-2:], g)
        reference = warp(moving, truth) + noise * torch.randn(moving.shape, generator=g)
        moving = moving + noise * torch.randn(moving.shape, generator=g)
        yield ("yale" if name.startswith("yale") else "fairface"), (reference, moving, truth, face)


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


def print_table(leg: str, results: dict) -> None:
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
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    portraits, yale, pairs = (6, 2, 1) if args.quick else (60, len(YALE_FRAMES), args.pairs)
    portraits = portraits if args.portraits is None else args.portraits
    methods = {k: v for k, v in METHODS.items() if k not in args.leave_out}
    print(f"threads: torch {torch.get_num_threads()}, OpenCV {cv2.getNumThreads()}; synthetic {args.size}², "
          f"motion ≤ 8 px, {pairs} pair(s) per kind; real: {portraits} FairFace portraits + {yale} Yale B02 "
          f"frames, smooth flow ≤ 5 px + rotation ≤ 3°; noise σ 0.01; methods {', '.join(methods)}")
    optical_flow(*pair("rigid", 64, 99)[:2])                                  # warm-up
    print_table("synthetic", measure(synthetic_pairs(args.size, pairs), methods))
    print_table("real", measure(real_pairs(args.data, portraits, yale), methods))


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_align"))
