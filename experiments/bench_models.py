"""Forward+backward throughput of every model against plain NumPy and against an older commit's
code, in one run.

    python experiments/bench_models.py [--repeats 5] [--no-fused] [--threads 1 2] [--old REF | --no-old]
                                       [--clock wall|cpu]

For each model and batch size (1, 64, 4096 curves × 198 angles) it times
torch eager forward+backward (gradients of all parameters), the same with the
``torchskin`` package of an older commit (``--old``, default: the last before the
models' speed-ups; read out of git and imported beside this checkout's, in this
process), and the NumPy implementation of the same equations
(torchskin.models.reference): its forward alone, and forward plus a
central-difference gradient (2 evaluations per parameter), which is what NumPy
code needs to get the same gradients. For the absorptive model at the large batch
it also times the fused (``model.fuse()``, torch.compile) path. Rates are
evaluations (curve × angle) per second; ratios are torch / NumPy and new / old in
this process. With several ``--threads`` counts the torch column is measured at
each (``torch.set_num_threads``) and the ratio to the first count is printed; the
old code, the NumPy baseline and the ratios use the first count. The fused row is
timed at the first count only (its kernels are compiled for one thread count).
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from baseline import OLD, old_package, package
from torchskin.models import build_model
from torchskin.models import reference as ref

K = 198
BATCHES = (1, 64, 4096)
NUMPY = {
    "lambertian": lambda a, p: ref.lambertian(*a, p["albedo"]),
    "oren-nayar": lambda a, p: ref.oren_nayar(*a, p["roughness"], p["albedo"]),
    "jensen": lambda a, p: ref.jensen(*a, p["sigma_s"], p["sigma_a"], p["eta"]),
    "rh-gaussian": lambda a, p: ref.layered(*a, p["slope"], p["sub_slope"], p["beta"], p["n"], 0.0, "gaussian"),
    "rh-exponential": lambda a, p: ref.layered(*a, p["slope"], p["sub_slope"], p["beta"], p["n"], 0.0, "exponential"),
    "absorptive-gaussian": lambda a, p: ref.layered(*a, p["slope"], p["sub_slope"], p["beta"], p["n"],
                                                    p["absorption"], "gaussian"),
    "absorptive-exponential": lambda a, p: ref.layered(*a, p["slope"], p["sub_slope"], p["beta"], p["n"],
                                                       p["absorption"], "exponential"),
}


# "cpu": this process's CPU time, which at one thread is the wall time of an idle host and does not count
# what else runs on the cores; at several threads it sums them, so only "wall" shows their speed-up
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def _best(fn, repeats: int, clock=time.perf_counter) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append(clock() - t)
    return min(times)


def _angles(seed=0):
    g = np.random.default_rng(seed)
    return (g.uniform(0, 1.45, K), g.uniform(0, 1.45, K), g.uniform(0, 2 * math.pi, K))


def _torch_rates(build, name: str, batch: int, repeats: int, threads: tuple[int, ...], clock, *, fused: bool = False):
    """Forward+backward evaluations per second at each thread count, and the model timed."""
    model = build(name, batch_shape=(batch,))
    if fused:
        model.fuse()
    ti, ts, ps = (torch.tensor(a, dtype=torch.float32) for a in _angles())

    def torch_step():
        model.zero_grad(set_to_none=True)
        model(ti, ts, ps).sum().backward()

    rates = {}
    for t in threads:
        torch.set_num_threads(t)
        rates[t] = batch * K / _best(torch_step, repeats, clock)
    torch.set_num_threads(threads[0])
    return rates, model


def _old_rates(root: Path, cases, repeats: int, thread: int, clock) -> dict:
    """``{(name, batch): rate}`` of the older package at ``root``, at one thread count."""
    with package(root):
        from torchskin.models import build_model as old_build

        return {(name, b): _torch_rates(old_build, name, b, repeats, (thread,), clock)[0][thread] for name, b in cases}


def bench(name: str, batch: int, repeats: int, threads: tuple[int, ...], clock, *, fused: bool = False) -> dict:
    rates, model = _torch_rates(build_model, name, batch, repeats, threads, clock, fused=fused)
    angles = _angles()
    phys = {k: v.detach().numpy().astype(np.float32)[:, None] for k, v in model.physical().items()}
    a32 = tuple(a.astype(np.float32) for a in angles)
    f = NUMPY[name]

    def numpy_grad():
        f(a32, phys)
        for k in model.free_names():
            for h in (1e-3, -1e-3):
                f(a32, {**phys, k: phys[k] + h})

    with np.errstate(all="ignore"):
        t_np_fwd = _best(lambda: f(a32, phys), repeats, clock)
        t_np_grad = _best(numpy_grad, repeats, clock)
    n = batch * K
    return dict(model=name + (" (fused)" if fused else ""), name=name, batch=batch, torch=rates,
                numpy_fwd=n / t_np_fwd, numpy_grad=n / t_np_grad)


def _print(rows, threads, old) -> None:
    t_cols = "".join(f" {f'torch {t}t M/s':>13s}" for t in threads)
    r_cols = "".join(f" {f'{t}t/{threads[0]}t':>7s}" for t in threads[1:])
    o_cols = f" {'old M/s':>8s} {'new/old':>7s}" if old is not None else ""
    print(f"{'model':32s} {'batch':>5s}{t_cols}{r_cols}{o_cols} {'numpy fwd M/s':>14s} "
          f"{'numpy f+FD M/s':>15s} {'vs fwd':>7s} {'vs f+FD':>8s}")
    for r in rows:
        rates = r["torch"]
        base = rates[threads[0]]
        t_vals = "".join(f" {rates[t] / 1e6:13.2f}" if t in rates else f" {'-':>13s}" for t in threads)
        r_vals = "".join(f" {rates[t] / base:7.2f}" if t in rates else f" {'-':>7s}" for t in threads[1:])
        was = None if old is None or r["model"] != r["name"] else old[(r["name"], r["batch"])]
        o_vals = "" if old is None else (f" {was / 1e6:8.2f} {base / was:7.2f}" if was else f" {'-':>8s} {'-':>7s}")
        print(f"{r['model']:32s} {r['batch']:5d}{t_vals}{r_vals}{o_vals} {r['numpy_fwd'] / 1e6:14.2f} "
              f"{r['numpy_grad'] / 1e6:15.2f} {base / r['numpy_fwd']:7.2f} {base / r['numpy_grad']:8.1f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per case, best kept (default 5)")
    parser.add_argument("--no-fused", action="store_true", help="skip the torch.compile path (saves ~40 s)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="torch intra-op thread counts to measure, the first is the baseline (default: 1 2)")
    parser.add_argument("--old", default=OLD, metavar="REF",
                        help="the git commit whose code is timed as the old one (default: the last before the "
                             "models' speed-ups)")
    parser.add_argument("--no-old", action="store_true", help="time this checkout's code only")
    parser.add_argument("--models", nargs="+", choices=tuple(NUMPY), default=list(NUMPY), metavar="NAME",
                        help=f"models to time (default: all of {', '.join(NUMPY)})")
    parser.add_argument("--batches", type=int, nargs="+", default=list(BATCHES),
                        help=f"batch sizes (default: {' '.join(map(str, BATCHES))})")
    parser.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                        help="wall time (default) or this process's CPU time (at one thread: a shared host's "
                             "other load left out)")
    args = parser.parse_args(argv)
    clock = CLOCKS[args.clock]
    threads = tuple(args.threads)
    if any(t < 1 for t in threads):
        parser.error(f"--threads: expected positive counts, got {list(threads)}")
    if any(b < 1 for b in args.batches):
        parser.error(f"--batches: expected positive sizes, got {args.batches}")
    if args.repeats < 1:
        parser.error(f"--repeats: expected at least 1, got {args.repeats}")
    default_threads = torch.get_num_threads()
    torch.set_num_threads(threads[0])
    print(f"torch {torch.__version__}, float32, K = {K} angles; torch.get_num_threads() = {default_threads} "
          f"by default, measured at {', '.join(map(str, threads))} thread(s) (baseline {threads[0]}), {args.clock} time"
          + ("" if args.no_old else f"; old code: {args.old}"))
    cases = [(name, b) for name in args.models for b in args.batches]
    old = None
    if not args.no_old:
        with tempfile.TemporaryDirectory() as scratch:
            old = _old_rates(old_package(args.old, Path(scratch)), cases, args.repeats, threads[0], clock)
    rows = [bench(name, b, args.repeats, threads, clock) for name, b in cases]
    if not args.no_fused and "absorptive-exponential" in args.models:
        rows.append(bench("absorptive-exponential", 4096, args.repeats, threads[:1], clock, fused=True))
    _print(rows, threads, old)
    print(f"torch.get_num_threads() = {torch.get_num_threads()} at exit")


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_models"))
