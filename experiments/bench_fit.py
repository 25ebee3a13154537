"""Fit the absorptive Exponential model to all 61 CUReT samples: torchskin vs per-sample SciPy.

    python experiments/bench_fit.py [--data ../shared/data/curet] [--skip-full-grid]

Same problem for both (SPEC §5): 198 non-specular points, `max` normalization,
slope tied, the thesis's bounds. torchskin runs ``fit(method="grid+gradient")``
on the whole batch (its coarse grid included in the time). The baseline is
``scipy.optimize.minimize(method="L-BFGS-B")`` per sample and per start, from
the same starts (the 4 best points of torchskin's coarse grid, found outside
the baseline's time, and the same 2 seeded random starts), with exact
gradients from torch autograd (float64). Then
the thesis's full 5.05 M-point grid is timed on all samples.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import minimize

from torchskin.data import curet
from torchskin.fitting import COARSE_GRID, delta_rms, fit
from torchskin.fitting.api import _build
from torchskin.fitting.grid import grid_search
from torchskin.fitting.objective import Objective
from torchskin.fitting.space import SearchSpace
from torchskin.models import Directions

MODEL = "absorptive-exponential"
STARTS = 4
RANDOM_STARTS = 2


def coarse_starts(data):
    model = _build(MODEL, data.batch_shape, True, torch.float64, "cpu")
    space = SearchSpace.build(model, "max")
    obj = Objective(model, data, space, "max")
    top, _ = grid_search(obj, space.grid_axes(None, COARSE_GRID, torch.float64, "cpu"), keep=STARTS)
    # the same seeded random starts that fit() adds (seed 0)
    g = torch.Generator().manual_seed(0)
    z = torch.rand((obj.C, RANDOM_STARTS, len(space.names)), generator=g, dtype=torch.float64)
    lo = torch.tensor([space.bounds[n][0] for n in space.names], dtype=torch.float64)
    hi = torch.tensor([space.bounds[n][1] for n in space.names], dtype=torch.float64)
    return obj, torch.cat([top.values, lo + (hi - lo) * z], 1)   # (61, S, P)


def scipy_fit(data, space, starts):
    model = _build(MODEL, (), True, torch.float64, "cpu")
    names = space.names
    bounds = [space.bounds[n] for n in names]
    ti, ts, ps = (t.to(torch.float64) for t in (data.theta_i, data.theta_s, data.phi_s))
    d = Directions.from_angles(ti, ts, ps)
    out = []
    for c in range(data.num_curves):
        y = data.radiance.reshape(-1, data.num_angles)[c]
        ok = torch.isfinite(y) & (y > 0)
        yn = torch.where(ok, y, torch.zeros_like(y)) / y[ok].max()

        def loss_and_grad(x):
            xt = torch.tensor(x, dtype=torch.float64, requires_grad=True)
            params = model.complete({n: xt[j] for j, n in enumerate(names)})
            pred = model.evaluate(params, d)
            pn = pred / pred[ok].max()
            loss = ((yn - pn)[ok] ** 2).sum()
            loss.backward()
            return float(loss.detach()), xt.grad.numpy().copy()

        best = None
        for x0 in starts[c].numpy():
            r = minimize(loss_and_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds)
            if best is None or r.fun < best.fun:
                best = r
        out.append(best.x)
    return np.array(out)


def delta_rms_of(obj, values):
    """Δ_RMS (eq 3.16) of parameter rows ``values`` (C, P) under the same objective."""
    x = {n: torch.as_tensor(values[:, j:j + 1]) for j, n in enumerate(obj.space.names)}
    return delta_rms(obj.D, obj.fitted(x)[:, 0], obj.valid).numpy()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared/data/curet"))
    parser.add_argument("--skip-full-grid", action="store_true")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads for both sides (default: torch's own choice)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    ds = curet.load(args.data)
    data = ds.measurements(exclude_specular=True)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {data.num_curves} curves × "
          f"{data.num_angles} points, model {MODEL}, max normalization, slope tied")

    fit(MODEL, data)                                                  # warm-up (imports, allocator)

    def time_ours():
        times = []
        for _ in range(3):
            t = time.perf_counter()
            out = fit(MODEL, data, normalization="max", method="grid+gradient", starts=STARTS,
                      random_starts=RANDOM_STARTS)
            times.append(time.perf_counter() - t)
        return out, float(np.median(times))

    # this class of machine drifts in speed over minutes: time torchskin (median of 3)
    # both before and after the long baseline, and report the ratio against each
    res, t_before = time_ours()
    obj, starts = coarse_starts(data)
    t = time.perf_counter()
    base = scipy_fit(data, obj.space, starts)
    t_base = time.perf_counter() - t
    base_dr = delta_rms_of(obj, base)
    _, t_after = time_ours()
    t_ours = max(t_before, t_after)
    ours_dr = res.delta_rms.reshape(-1).numpy()

    print(f"\n{'sample':>6s} {'name':22s} {'Δ_RMS torchskin':>16s} {'Δ_RMS scipy':>12s} {'diff':>8s}")
    for c, sid in enumerate(ds.sample_ids):
        print(f"{sid:6d} {ds.names.get(sid, ''):22.22s} {ours_dr[c]:16.4f} {base_dr[c]:12.4f} "
              f"{ours_dr[c] - base_dr[c]:+8.4f}")
    worst = float((ours_dr - base_dr).max())
    print(f"\ntorchskin grid+gradient: {t_before:.2f} s before, {t_after:.2f} s after the baseline "
          f"(median of 3 each) for {data.num_curves} samples")
    print(f"scipy L-BFGS-B baseline: {t_base:.2f} s ({STARTS + RANDOM_STARTS} starts per sample, "
          f"autograd gradients)")
    print(f"speed-up: {t_base / t_before:.1f}x / {t_base / t_after:.1f}x; against the slower of the two "
          f"{t_base / t_ours:.1f}x (target ≥ 20x)")
    print(f"Δ_RMS torchskin − scipy: worst {worst:+.4f} (target ≤ +0.002), mean {np.mean(ours_dr - base_dr):+.4f}, "
          f"torchskin better on {(ours_dr < base_dr - 1e-6).sum()} samples")

    if not args.skip_full_grid:
        t = time.perf_counter()
        full = fit(MODEL, data, normalization="max", method="grid")
        t_full = time.perf_counter() - t
        n_points = 50 * 100 * 10 * 101
        print(f"\nthesis grid ({n_points / 1e6:.2f} M points × {data.num_angles} measurements) on all "
              f"{data.num_curves} samples: {t_full:.1f} s = {t_full / data.num_curves:.2f} s per sample (target ≤ 1 s)")
        gap = ours_dr - full.delta_rms.reshape(-1).numpy()
        print(f"grid+gradient vs full grid Δ_RMS: mean {gap.mean():+.4f}, worst {gap.max():+.4f}, "
              f"better on {(gap < -1e-6).sum()} samples")


if __name__ == "__main__":
    main()
