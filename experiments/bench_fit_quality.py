"""The fit's quality, old code against new: Δ_RMS of every CUReT sample under every model, and CPU time.

    python experiments/bench_fit_quality.py [--data DIR] [--threads 1] [--old REF] [--models a,b,...]

For each registered model, the default ``fit(model, curves)`` of the 61 CUReT samples (198
non-specular points, ``max`` normalization, slope tied) runs with the code of commit ``--old``
(unpacked from git, see ``baseline.py``) and with this checkout's, in this process, each after a
warm-up. Printed per model: CPU time of each, the speed-up, the median and worst relative change
of a sample's Δ_RMS (positive: the new fit is worse), the number of samples worse by more than
1e-4 relative and better by more than 1e-4, and the worst new Δ_RMS gap to the independent SciPy
multi-start optima stored in ``tests/data/curet_optima.json`` (target ≤ +0.002).
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from baseline import old_package
from baseline import OLD
from bench_fit import MODELS, OPTIMA, default_data_dir, timed_fit
from bench_options import experiment_parser

from torchskin.data import curet

TOLERANCE = 1e-4


def quality_row(name: str, sides: dict, data, optima: dict, ids) -> str:
    """One table row: model ``name`` fitted by the old and the new code."""
    angles = (data.theta_i, data.theta_s, data.phi_s)
    times, out = {}, {}
    for side, root in sides.items():
        timed_fit(root, data.radiance, angles, {}, model=name)                     # warm-up
        times[side], out[side] = timed_fit(root, data.radiance, angles, {}, model=name)
    old, new = out["old"].numpy(), out["new"].numpy()
    change = (new - old) / old
    best = np.array([optima[name][str(s)] for s in ids]) if name in optima else None
    gap = f"{float((new - best).max()):+.5f}" if best is not None else "-"
    return (f"| {name} | {times['old']:.2f} | {times['new']:.2f} | {times['old'] / times['new']:.2f}x | "
            f"{float(np.median(change)):+.1e} | {float(change.max()):+.1e} | {int((change > TOLERANCE).sum())} | "
            f"{int((change < -TOLERANCE).sum())} | {gap} |")


def main(argv=None) -> int:
    parser = experiment_parser(__doc__, data=(default_data_dir(), "CUReT folder"),
                               old=(OLD, "the baseline commit"), models=(",".join(MODELS), "models"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    ds = curet.load(args.data)
    data = ds.measurements(exclude_specular=True)
    optima = json.loads(OPTIMA.read_text()) if OPTIMA.is_file() else {}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {data.num_curves} CUReT samples × "
          f"{data.num_angles} points, max normalization, slope tied; CPU seconds of one fit after a warm-up")
    print(f"| model | CPU s, {args.old[:7]} | CPU s, this checkout | speed-up | median relative Δ_RMS change "
          f"| worst | samples worse by > 1e-4 | better by > 1e-4 | worst gap to the SciPy optima |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as scratch:
        sides = {"old": old_package(args.old, Path(scratch) / "old"), "new": None}
        for name in args.models.split(","):
            print(quality_row(name, sides, data, optima, ds.sample_ids))
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_fit_quality"))
