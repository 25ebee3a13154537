"""The Levenberg–Marquardt's Jacobian, measured: the finite-difference stencil against exact forward-mode derivatives.

    python experiments/bench_jacobian.py [--data DIR] [--threads 1] [--batch 4096] [--repeats 5]
                                         [--curet-curves 61,500] [--face-curves 2000]

Sections (every leg in the same process, interleaved, the best of ``--repeats`` in CPU time):

- ``jacobian``: for every registered model, :meth:`Objective.residuals_and_jacobian`
  (forward differences, the LM's; central ones, the standard errors' alternative) against
  :meth:`Objective.residuals_and_exact_jacobian` on ``--batch`` flash curves × 35 bins,
  ``scale`` normalization, one start per curve.
- ``fit``: the default ``fit`` with the standard errors from central differences (as before)
  and from the exact Jacobian (as shipped), and with the LM's Jacobian exact too, on the
  CUReT-like curves of ``bench_fit`` (198 points, ``max`` normalization) and on face-like
  curves (35 flash bins, absorptive-exponential, ``scale`` normalization, n held, 1 % noise);
  the largest relative Δ_RMS difference per curve.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import math
import sys
import time
from pathlib import Path

import torch

from bench_fit import default_data_dir, repeated
from torchskin.data import curet
from torchskin.fitting import collected, fit
from torchskin.fitting.levenberg_marquardt import jacobian_step
from torchskin.fitting.objective import Objective
from torchskin.fitting.space import SearchSpace
from torchskin.measurements import Measurements
from torchskin.models import available_models, build_model

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from study_curves import noisy_flash_curves  # noqa: E402

STENCIL = Objective.residuals_and_jacobian


@contextlib.contextmanager
def exact_lm_jacobian():
    """The LM's forward-difference Jacobian replaced by the exact one."""
    Objective.residuals_and_jacobian = lambda self, x, steps, central=False: self.residuals_and_exact_jacobian(x)
    try:
        yield
    finally:
        Objective.residuals_and_jacobian = STENCIL


@contextlib.contextmanager
def central_standard_errors():
    """The standard errors from central differences, as before the exact Jacobian."""
    shipped = collected.standard_errors
    collected.standard_errors = functools.partial(shipped, exact=False)
    try:
        yield
    finally:
        collected.standard_errors = shipped


def cpu_best(fn, repeats: int) -> list[float]:
    """CPU seconds of each of ``repeats`` calls of ``fn``."""
    out = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return out


def jacobian_objective(name: str, batch: int):
    """An objective on ``batch`` flash curves of model ``name`` and a random interior point ``x``."""
    g = torch.Generator().manual_seed(0)
    theta = (torch.arange(35, dtype=torch.float64) + 0.5) * math.radians(2.0)
    model = build_model(name, dtype=torch.float64)
    rad = 0.5 + torch.rand((batch, 35), generator=g, dtype=torch.float64)
    space = SearchSpace.build(model, "scale")
    obj = Objective(model, Measurements(theta, theta, torch.full_like(theta, math.pi), rad), space, "scale")
    x = {n: lo + (hi - lo) * (0.1 + 0.8 * torch.rand((batch, 1), generator=g, dtype=torch.float64))
         for n, (lo, hi) in space.bounds.items()}
    steps = {n: jacobian_step(torch.float64) * (hi - lo) for n, (lo, hi) in space.bounds.items()}
    return obj, x, steps


def section_jacobian(batch: int, repeats: int) -> None:
    print(f"\n### Jacobian, {batch} curves × 35 bins, scale normalization (best CPU ms of {repeats})\n")
    print("| model | P | forward stencil | central stencil | exact (forward AD) | exact / forward | exact / central |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name in available_models():
        obj, x, steps = jacobian_objective(name, batch)
        if not obj.space.names:
            continue
        legs = {"forward": lambda: obj.residuals_and_jacobian(x, steps),
                "central": lambda: obj.residuals_and_jacobian(x, steps, central=True),
                "exact": lambda: obj.residuals_and_exact_jacobian(x)}
        times = {k: [] for k in legs}
        for _ in range(repeats):                                  # interleaved: the machine may be shared
            for k, fn in legs.items():
                times[k] += cpu_best(fn, 1)
        best = {k: 1e3 * min(v) for k, v in times.items()}
        print(f"| {name} | {len(obj.space.names)} | {best['forward']:.1f} | {best['central']:.1f} | "
              f"{best['exact']:.1f} | {best['exact'] / best['forward']:.2f} | {best['exact'] / best['central']:.2f} |")
        sys.stdout.flush()


FIT_LEGS = {"stencil LM, central-difference errors": central_standard_errors,
            "stencil LM, exact errors (default)": contextlib.nullcontext,
            "exact LM, exact errors": exact_lm_jacobian}


def fit_pair(label: str, repeats: int, call) -> None:
    """Rows of the fit table: ``call()`` (a FitResult) under each of :data:`FIT_LEGS`, interleaved; the
    first leg is the reference of the speed-ups and of the relative Δ_RMS differences."""
    times, results = {k: [] for k in FIT_LEGS}, {}
    for _ in range(repeats):
        for k, leg in FIT_LEGS.items():
            with leg():
                t = time.process_time()
                results[k] = call()
                times[k].append(time.process_time() - t)
    ref = next(iter(FIT_LEGS))
    a = results[ref].delta_rms.reshape(-1)
    n = a.numel()
    for k in FIT_LEGS:
        b = results[k].delta_rms.reshape(-1)
        rel = (b - a) / a.abs().clamp_min(1e-300)
        print(f"| {label} | {k} | {n} | {1e3 * min(times[k]) / n:.3f} | {min(times[ref]) / min(times[k]):.2f} | "
              f"{float(rel.max()):.1e} | {float(rel.min()):.1e} | {int((rel > 1e-4).sum())} |")
    sys.stdout.flush()


def section_fit(data_dir: str, curet_sizes: list[int], faces: int, repeats: int) -> None:
    print(f"\n### fit, against the stencil throughout (best CPU time of {repeats}; ΔΔ_RMS relative, per curve)\n")
    print("| curves | Jacobians | n | CPU ms/curve | speed-up | max rel ΔΔ_RMS | min rel ΔΔ_RMS "
          "| curves worse > 1e-4 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    base = curet.load(data_dir).measurements(exclude_specular=True)
    for n in curet_sizes:
        data = base if n == base.num_curves else repeated(base, n)
        fit("absorptive-exponential", data)                                   # warm-up
        fit_pair(f"CUReT-like {n}, absorptive-exponential, max", repeats, lambda: fit("absorptive-exponential", data))
    theta, y = noisy_flash_curves(faces)
    data = Measurements(theta, theta, torch.full_like(theta, math.pi), y)
    n_held = {"n": build_model("absorptive-exponential").defaults()["n"]}
    fit_pair(f"face-like {faces}, absorptive-exponential, scale, n held", repeats,
             lambda: fit("absorptive-exponential", data, normalization="scale", fixed=n_held))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=default_data_dir(), help="CUReT folder (default: $TORCHSKIN_DATA/curet)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--batch", type=int, default=4096, help="curves of the Jacobian section (default 4096)")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats of each leg (default 5)")
    parser.add_argument("--curet-curves", default="61,500", help="CUReT-like curve counts (default 61,500)")
    parser.add_argument("--face-curves", type=int, default=2000, help="face-like curves (default 2000)")
    parser.add_argument("--sections", default="jacobian,fit", help="comma-separated sections (default: both)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU time (time.process_time)")
    sections = args.sections.split(",")
    if "jacobian" in sections:
        section_jacobian(args.batch, args.repeats)
    if "fit" in sections:
        section_fit(args.data, [int(n) for n in args.curet_curves.split(",")], args.face_curves, args.repeats)


if __name__ == "__main__":
    main()
