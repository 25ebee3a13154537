"""The variational flow's presets, DeepFlow and DIS-medium on pairs of real photographs of one face
under two lights.

    python experiments/bench_relit_yale.py [--threads 1] [--data DIR]

Pairs of Yale B02 frames whose lights are ≤ 25° apart (both within 35° of frontal), one of them
warped by a known smooth flow up to 5 px. The Yale frames themselves are misregistered by up to
~2 px (the subject moved between exposures): that motion is measured once per pair as a global
similarity map and composed with the known flow into the truth; the non-affine rest of the
subject's own motion stays in every method's error. Mean end-point error inside the lit face,
over the test's pairs (``tests/test_flow.py``, every k-th pair) and over every such pair; CPU time
of the process per pair. All methods run on the same pairs in one process.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import torch
import torch.nn.functional as F

from bench_align import measure
from bench_options import experiment_parser
from torchskin.align import global_flow, warp
from torchskin.geometry.warp import compose_flows
from torchskin.data.photometric import load_yale

TEST_PAIRS = 8
METHODS = {"variational relit": {"preset": "relit"}, "variational same-light": {"preset": "same-light"},
           "deepflow": {"method": "deepflow"}, "dis-medium": {"method": "dis", "preset": "medium"}}


def relit_pairs(root: Path, count: int | None = None):
    """``(reference, moving, truth, face)`` for the pairs of frames under two lights ≤ 25° apart
    (``count``: every k-th of them, as many; None: all). ``reference = warp(moving-side frame, known)``."""
    ys = load_yale(root, torch.float32)
    L, names = ys.lights, ys.names
    ang = torch.rad2deg(torch.acos((L @ L.T).clamp(-1, 1)))
    frontal = L[:, 2] > math.cos(math.radians(35))
    pairs = [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))
             if ang[i, j] <= 25 and frontal[i] and frontal[j]]
    if count is not None:
        pairs = pairs[::max(1, len(pairs) // count)][:count]
    base = ys.images[names.index("yaleB02_P00A+000E+00")][None]
    H, W = base.shape[-2:]
    face = F.avg_pool2d(base, 9, 1, 4) > 0.15
    face[..., :12, :] = face[..., -12:, :] = face[..., :12] = face[..., -12:] = False
    out = []
    for k, (i, j) in enumerate(pairs):
        a, b = ys.images[i][None], ys.images[j][None]
        own = global_flow(a, b, "similarity")
        known = F.interpolate(torch.rand(1, 2, 4, 4, generator=torch.Generator().manual_seed(k)) * 2 - 1,
                              size=(H, W), mode="bicubic", align_corners=True)
        known = known * (5.0 / known.norm(dim=1).amax())
        out.append((warp(a, known), b, compose_flows(own, known), face))
    return out


def main() -> int:
    ap = experiment_parser(__doc__, data=(None, "the folder holding yaleB02/ (default $TORCHSKIN_DATA or ../shared/data)"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    root = Path(args.data or os.environ.get("TORCHSKIN_DATA", "../shared/data")) / "yaleB02"
    if not root.is_dir():
        print(f"error: no yaleB02/ under {root.parent} (see docs/data.md)")
        return 2
    print(f"threads: torch {torch.get_num_threads()}, OpenCV {cv2.getNumThreads()}")
    rows = {}
    for label, count in ((f"the test's {TEST_PAIRS}", TEST_PAIRS), (None, None)):
        pairs = relit_pairs(root, count)
        rows[label or f"all {len(pairs)} such pairs"] = measure([("yale", p) for p in pairs], METHODS)["yale"]
    print("\n| pairs | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for label, res in rows.items():
        print(f"| {label} | " + " | ".join(f"{res[m][0]:.3f}" for m in METHODS) + " |")
    print("\nCPU s per pair:\n\n| pairs | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for label, res in rows.items():
        print(f"| {label} | " + " | ".join(f"{res[m][1]:.2f}" for m in METHODS) + " |")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_relit_yale"))
