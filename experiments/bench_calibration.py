"""Are the fits' uncertainties calibrated? Gauss–Newton standard errors against profile-likelihood intervals.

    python experiments/bench_calibration.py [--threads 1] [--curves 576] [--subjects 48]

Two sets of curves with known parameters, both fitted as the face study fits them (the absorptive
Exponential model, ``scale`` normalization, n held at 1.37, ``grid+gradient``):

- ``model curves``: curves drawn from the model itself at face-like parameters (35 bins of 2°,
  the flash beside the camera) with 1 % Gaussian noise: what the stderr formula assumes;
- ``rendered cohort``: the age study's default synthetic cohort (48 subjects × 4 regions × 3
  channels), rendered on the light stage, moved, aligned and binned into curves as the study does.

Per parameter: the median |error| / stderr (0.67 for a calibrated Gaussian error), the share of
planted values within ±1.96 stderr, and the share within the 95 % profile-likelihood intervals
(:func:`torchskin.fitting.profile_intervals`), with the median |error| over their half-width / 1.96.
CPU times at the thread count printed.
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time

import numpy as np
import torch

from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.fitting import fit, profile_intervals
from torchskin.measurements import Measurements
from torchskin.models import build_model
from torchskin.studies.age import fit_cohort, read_truth, study_settings

MODEL = "absorptive-exponential"
PARAMETERS = ("slope", "beta", "absorption")


def model_curves(n: int, seed: int = 0):
    """``n`` curves of the absorptive model with 1 % noise of each curve's mean, and their parameters."""
    g = torch.Generator().manual_seed(seed)
    truth = {"slope": 0.2 + 0.2 * torch.rand(n, generator=g, dtype=torch.float64),
             "beta": 0.4 + 0.5 * torch.rand(n, generator=g, dtype=torch.float64),
             "absorption": 0.1 + 0.5 * torch.rand(n, generator=g, dtype=torch.float64)}
    th = torch.deg2rad(torch.arange(1.0, 70.0, 2.0, dtype=torch.float64))
    y = build_model(MODEL, batch_shape=(n,), dtype=torch.float64, n=1.37, **truth)(th, th, torch.full_like(th, math.pi))
    y = y.detach()
    y = y + 0.01 * y.mean(-1, keepdim=True) * torch.randn(y.shape, generator=g, dtype=torch.float64)
    return Measurements(th, th, torch.full_like(th, math.pi), y), truth


def rendered_cohort(subjects: int, folder):
    """The default cohort's curves, its planted parameters (batch-shaped) and the subjects/regions/channels."""
    root = synthetic_cohort(folder, CohortOptions(subjects=subjects), progress=False)
    curves = extract_curves(load_dataset(root, on_error="skip"), progress=False)
    rows = {(r["subject"], r["region"], r["channel"]): r for r in read_truth(root / "truth.csv")}
    shape = curves.measurements.batch_shape
    truth = {p: torch.tensor([float(rows[(s, r, c)][p]) for s in curves.subjects for r in curves.regions
                              for c in curves.channels], dtype=torch.float64).reshape(shape) for p in PARAMETERS}
    return curves, truth


def judged(res, truth: dict, intervals: dict) -> list[dict]:
    ok = torch.as_tensor(np.asarray(res.status) == "ok")
    out = []
    for p in PARAMETERS:
        err = (res.params[p] - truth[p]).abs()[ok]
        se = res.stderr[p][ok]
        iv = intervals[p]
        half = ((iv.upper - iv.lower) / 2 / 1.96)[ok]
        out.append({"parameter": p, "curves": int(ok.sum()), "median_error": float(err.median()),
                    "error_over_stderr": float((err / se).median()),
                    "stderr_coverage": float((err <= 1.96 * se).double().mean()),
                    "interval_coverage": float(iv.contains(truth[p])[ok].double().mean()),
                    "error_over_interval": float((err / half).median())})
    return out


def table(title: str, rows: list[dict], seconds: dict) -> None:
    print(f"**{title}** (fit {seconds['fit']:.1f} s, intervals {seconds['intervals']:.1f} s CPU)")
    print()
    print("| parameter | curves | median \\|error\\| | median \\|error\\| / stderr | within ±1.96 stderr "
          "| within 95 % profile interval | median \\|error\\| / (half-width / 1.96) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['parameter']} | {r['curves']} | {r['median_error']:.4f} | {r['error_over_stderr']:.2f} "
              f"| {100 * r['stderr_coverage']:.1f} % | {100 * r['interval_coverage']:.1f} % "
              f"| {r['error_over_interval']:.2f} |")
    print()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--curves", type=int, default=576, help="model curves (default 576, the cohort's count)")
    parser.add_argument("--subjects", type=int, default=48, help="subjects of the rendered cohort (default 48)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    bounds, fixed = study_settings(MODEL)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {MODEL}, scale normalization, "
          f"n held at {fixed['n']}; 95 % intervals")
    print()

    data, truth = model_curves(args.curves)
    t = time.process_time()
    res = fit(MODEL, data, normalization="scale", bounds=bounds, fixed=fixed)
    seconds = {"fit": time.process_time() - t}
    t = time.process_time()
    intervals = profile_intervals(MODEL, data, res, fixed=fixed)
    seconds["intervals"] = time.process_time() - t
    table(f"Model curves ({args.curves}, 1 % noise)", judged(res, truth, intervals), seconds)

    with tempfile.TemporaryDirectory() as folder:
        curves, truth = rendered_cohort(args.subjects, f"{folder}/cohort")
    t = time.process_time()
    fits = fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels,
                      ("rh-exponential", MODEL))
    seconds = {"fit": time.process_time() - t}
    res = fits.results[MODEL]
    t = time.process_time()
    intervals = profile_intervals(MODEL, curves.measurements, res, fixed=fixed)
    seconds["intervals"] = time.process_time() - t
    table(f"Rendered cohort ({args.subjects} subjects × 4 regions × 3 channels)", judged(res, truth, intervals),
          seconds)
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_calibration"))
