"""The variational flow's presets, DeepFlow and DIS-medium on pairs of real photographs of one face
under two lights.

    python experiments/bench_relit_yale.py [--threads 1] [--data DIR]

Pairs of Yale B02 frames whose lights are ≤ 25° apart (both within 35° of frontal), one of them
warped by a known smooth flow up to 5 px. The Yale frames themselves are misregistered by up to
~2 px (the subject moved between exposures): that motion is measured once per pair as a global
similarity map and composed with the known flow into the truth; the non-affine rest of the
subject's own motion stays in every method's error (the pairs:
:func:`torchskin.align.flow.warped_photos.relit_pairs`). Mean end-point error inside the lit face,
over the test's pairs (``tests/test_flow.py``, every k-th pair) and over every such pair; CPU time
of the process per pair. All methods run on the same pairs in one process.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import torch

from bench_align import measure
from bench_options import experiment_parser
from torchskin.align.flow.warped_photos import RELIT_SAMPLE, relit_pairs

METHODS = {"variational relit": {"preset": "relit"}, "variational same-light": {"preset": "same-light"},
           "deepflow": {"method": "deepflow"}, "dis-medium": {"method": "dis", "preset": "medium"}}


def main() -> int:
    ap = experiment_parser(__doc__, data=(None, "the folder holding yaleB02/ (default $TORCHSKIN_DATA or ../shared/data)"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    root = Path(args.data or os.environ.get("TORCHSKIN_DATA", "../shared/data"))
    if not (root / "yaleB02").is_dir():
        print(f"error: no yaleB02/ under {root} (see docs/data.md)")
        return 2
    print(f"threads: torch {torch.get_num_threads()}, OpenCV {cv2.getNumThreads()}")
    rows = {}
    for label, count in ((f"the test's {RELIT_SAMPLE}", RELIT_SAMPLE), (None, None)):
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
