"""Fitting at scale, measured: speed against SciPy, the global optimum, memory, per-curve angles, float32 errors.

    python experiments/bench_fit.py [--data DIR] [--threads 1] [--sections speed,optimum,angles,memory,stderr,old,cuda]
                                    [--curves 10000] [--memory-curves 100000] [--write-optima] [--old REF]

Sections (each prints its numbers and ratios; the baseline always runs in the same process):

- ``speed``: the default ``fit("absorptive-exponential")`` on the 61 CUReT
  samples (198 non-specular points, ``max`` normalization, slope tied) against
  ``scipy.optimize.minimize(method="L-BFGS-B")`` per sample and per start from
  as many starts (``--scipy-starts``, scrambled Sobol points), with exact
  gradients from torch autograd (float64).
- ``optimum``: for every model, the default ``fit`` against an independent SciPy
  multi-start (L-BFGS-B from 16 scrambled-Sobol starts; nothing of torchskin's
  fit seeds it); ``--write-optima`` stores its Δ_RMS per sample in
  ``tests/data/curet_optima.json`` (the fixture the tests compare with).
- ``angles``: the same curves with shared and with per-curve angle tensors, at
  61 curves and at ``--curves`` (the CUReT curves repeated with 1 % noise), in CPU time,
  with each fit's peak RSS (``VmHWM``, reset before it).
- ``memory``: ``--memory-curves`` curves × 198 angles of the absorptive model in
  float32, fitted in a subprocess whose peak RSS is its own high-water mark (``VmHWM``);
  throughput per curve beside the 61-curve one.
- ``stderr``: float32 against float64 standard errors on sample 39 (Human Skin).
- ``old``: the default fit with the code of an older commit (``--old``, read out of git) against
  this checkout's, interleaved round by round in this process (``--repeats``; one round above 1000
  curves), in CPU time: the CUReT curves at 61 and ``--curves`` curves, and face-like curves
  (``scale`` normalization, n held, 768 curves); with the worst relative change of a curve's Δ_RMS.
- ``cuda``: where a GPU exists, the default fit on it against the CPU at 61 and ``--curves`` curves,
  in wall time, with the largest Δ_RMS difference; elsewhere one line says it was skipped.

Only the public API (``fit``, ``Measurements``, models, ``SearchSpace``) is used,
so ``PYTHONPATH=OLD_CHECKOUT python experiments/bench_fit.py`` measures an older checkout's
code with the same script.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import minimize
from scipy.stats import qmc

from baseline import OLD, old_package, package
from bench_layer import curves as face_curves

from torchskin.data import curet
from torchskin.fitting import fit
from torchskin.fitting.space import SearchSpace
from torchskin.measurements import Measurements
from torchskin.models import Directions, build_model

MODEL = "absorptive-exponential"
MODELS = ("lambertian", "oren-nayar", "jensen", "rh-gaussian", "rh-exponential",
          "absorptive-gaussian", "absorptive-exponential")
REPO = Path(__file__).resolve().parents[1]
OPTIMA = REPO / "tests" / "data" / "curet_optima.json"
SOBOL_STARTS = 16


def default_data_dir() -> str:
    root = os.environ.get("TORCHSKIN_DATA")
    return str(Path(root) / "curet") if root else str(REPO.parent / "shared" / "data" / "curet")


class SciPyCurve:
    """One curve's max-normalized least squares as SciPy sees it: physical parameters, autograd gradient."""

    def __init__(self, name: str, data: Measurements, c: int):
        self.model = build_model(name, dtype=torch.float64)
        space = SearchSpace.build(self.model, "max")
        self.names, self.bounds = space.names, [space.bounds[n] for n in space.names]
        self.fixed = {k: torch.as_tensor(v, dtype=torch.float64) for k, v in space.fixed.items()}
        ti, ts, ps = (t.to(torch.float64) for t in (data.theta_i, data.theta_s, data.phi_s))
        self.d = Directions.from_angles(ti, ts, ps)
        y = data.radiance.reshape(-1, data.num_angles)[c].to(torch.float64)
        self.ok = torch.isfinite(y)                 # every finite point (conventions: Fit metrics), non-positive ones too
        self.y = y[self.ok] / y[self.ok].max()

    def loss(self, x: np.ndarray, grad: bool = True):
        xt = torch.tensor(x, dtype=torch.float64, requires_grad=grad)
        params = self.model.complete({**self.fixed, **{n: xt[j] for j, n in enumerate(self.names)}})
        pred = self.model.evaluate(params, self.d)[self.ok]
        loss = ((self.y - pred / pred.max()) ** 2).sum()
        if not grad:
            return float(loss)
        loss.backward()
        return float(loss.detach()), xt.grad.numpy().copy()

    def delta_rms(self, x: np.ndarray) -> float:
        return 100.0 / int(self.ok.sum()) * math.sqrt(self.loss(x, grad=False))

    def minimize(self, starts) -> np.ndarray:
        if not self.names:
            return np.zeros(0)
        best = None
        for x0 in starts:
            r = minimize(self.loss, np.clip(x0, *zip(*self.bounds)), jac=True, method="L-BFGS-B", bounds=self.bounds)
            if best is None or r.fun < best.fun:
                best = r
        return best.x


def thorough_optima(name: str, data: Measurements, seed: int = 0) -> tuple[np.ndarray, float]:
    """Δ_RMS per curve of a SciPy multi-start from scrambled-Sobol starts alone (independent of torchskin's fit)."""
    t = time.perf_counter()
    out = []
    for c in range(data.num_curves):
        curve = SciPyCurve(name, data, c)
        if curve.names:
            lo, hi = (np.array(b) for b in zip(*curve.bounds))
            sobol = qmc.Sobol(len(curve.names), scramble=True, seed=seed + c).random(SOBOL_STARTS)
            x = curve.minimize(list(lo + (hi - lo) * sobol))
        else:
            x = np.zeros(0)
        out.append(curve.delta_rms(x))
    return np.array(out), time.perf_counter() - t


def section_speed(data, n_starts: int):
    fit(MODEL, data)                                                   # warm-up
    times = []
    for _ in range(3):
        t = time.perf_counter()
        res = fit(MODEL, data)                                         # the defaults
        times.append(time.perf_counter() - t)
    t_ours = float(np.median(times))
    # the baseline from as many starts: scrambled Sobol points (its own, not torchskin's grid)
    t = time.perf_counter()
    base = []
    for c in range(data.num_curves):
        curve = SciPyCurve(MODEL, data, c)
        lo, hi = (np.array(b) for b in zip(*curve.bounds))
        sobol = qmc.Sobol(len(curve.names), scramble=True, seed=c).random(8)[:n_starts]
        base.append(curve.delta_rms(curve.minimize(lo + (hi - lo) * sobol)))
    t_base = time.perf_counter() - t
    ours = res.delta_rms.reshape(-1).numpy()
    print(f"[speed] torchskin grid+gradient {t_ours:.2f} s (median of 3) for {data.num_curves} curves; "
          f"scipy L-BFGS-B ({n_starts} starts/curve) {t_base:.2f} s → speed-up {t_base / t_ours:.1f}x "
          f"(target ≥ 20x); Δ_RMS torchskin − scipy: worst {np.max(ours - base):+.4f}, mean {np.mean(ours - base):+.4f}")
    return t_ours, t_base


def section_optimum(data, ids, write: bool, models=MODELS):
    table, worst = {}, {}
    t_fit_total = t_scipy_total = 0.0
    for name in models:
        t = time.perf_counter()
        res = fit(name, data)
        t_fit = time.perf_counter() - t
        ours = res.delta_rms.reshape(-1).numpy()
        best, t_scipy = thorough_optima(name, data)
        gap = ours - best
        i = int(np.argmax(gap))
        worst[name] = float(gap[i])
        t_fit_total += t_fit
        t_scipy_total += t_scipy
        table[name] = {str(s): round(float(b), 6) for s, b in zip(ids, best)}
        print(f"[optimum] {name:24s} default fit {t_fit:6.2f} s, scipy multi-start {t_scipy:7.1f} s "
              f"({t_scipy / t_fit:.0f}x); worst Δ_RMS gap {gap[i]:+.4f} (sample {ids[i]}), "
              f"{int((gap > 0.002).sum())} samples over +0.002")
        sys.stdout.flush()
        if write:
            write_optima({name: table[name]})
    print(f"[optimum] {', '.join(models)}: worst gap {max(worst.values()):+.4f} (target ≤ +0.002); "
          f"default fits {t_fit_total:.1f} s vs scipy multi-start {t_scipy_total:.1f} s")


def write_optima(entries: dict) -> None:
    """Merge ``entries`` (model → sample → Δ_RMS) into the fixture, atomically."""
    OPTIMA.parent.mkdir(parents=True, exist_ok=True)
    table = json.loads(OPTIMA.read_text()) if OPTIMA.exists() else {}
    table["_about"] = ("Best Δ_RMS (eq 3.16, max normalization, every finite point, slope tied, thesis bounds) "
                       "per CUReT sample (198 non-specular points) found by experiments/bench_fit.py: SciPy "
                       f"L-BFGS-B from {SOBOL_STARTS} scrambled-Sobol starts alone (no start from torchskin's "
                       "fit), float64.")
    table.update(entries)
    tmp = OPTIMA.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(table, indent=1) + "\n")
    os.replace(tmp, OPTIMA)
    print(f"[optimum] wrote {', '.join(entries)} to {OPTIMA}")


def repeated(data: Measurements, n: int, seed: int = 0) -> Measurements:
    """``n`` curves: the CUReT curves repeated, with 1 % multiplicative noise."""
    g = torch.Generator().manual_seed(seed)
    base = data.radiance.reshape(-1, data.num_angles)
    idx = torch.arange(n) % base.shape[0]
    rad = base[idx] * (1 + 0.01 * torch.randn((n, data.num_angles), generator=g, dtype=base.dtype))
    return Measurements(data.theta_i, data.theta_s, data.phi_s, rad)


def per_curve(data: Measurements) -> Measurements:
    return Measurements(*(a.expand(data.radiance.shape).clone() for a in data.angles()), data.radiance)


def measured_fit(data: Measurements):
    """``fit(MODEL, data)``, its CPU time and this process's peak RSS while it ran (see :func:`peak_memory`)."""
    fresh = reset_peak_memory()
    t = time.process_time()                                             # CPU time: the machine may be shared
    res = fit(MODEL, data)
    return res, time.process_time() - t, peak_memory() if fresh else float("nan")


def section_angles(data, big: int):
    print("| curves | shared angles (CPU s) | per-curve angles (CPU s) | ratio "
          "| peak RSS shared / per-curve (GiB) | max \\|ΔΔ_RMS\\| |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in (data.num_curves, big):
        shared = data if n == data.num_curves else repeated(data, n)
        own = per_curve(shared)
        fit(MODEL, data)                                                # warm-up
        a, t_shared, m_shared = measured_fit(shared)
        b, t_own, m_own = measured_fit(own)
        diff = float((a.delta_rms - b.delta_rms).abs().max())
        print(f"| {n} | {t_shared:.2f} ({1e3 * t_shared / n:.2f} ms/curve) | {t_own:.2f} ({1e3 * t_own / n:.2f} "
              f"ms/curve) | {t_own / t_shared:.2f} | {m_shared / 2 ** 30:.2f} / {m_own / 2 ** 30:.2f} | {diff:.1e} |")
        sys.stdout.flush()


def section_cuda(data: Measurements, big: int):
    """The default fit on a GPU against the CPU, in wall time (the GPU's synchronized), at 61 and ``big``
    curves: what a GPU gives the same code, and that it gives the CPU's answer."""
    if not torch.cuda.is_available():
        print("[cuda] no CUDA device here: skipped")
        return
    print(f"[cuda] {torch.cuda.get_device_name()}")
    print("| curves | CPU wall s | CUDA wall s | speed-up | max \\|ΔΔ_RMS\\| |")
    print("|---:|---:|---:|---:|---:|")
    gpu_data = data.to("cuda")
    fit(MODEL, gpu_data)                                                # warm-up: kernels, allocator
    for n in (data.num_curves, big):
        cpu = data if n == data.num_curves else repeated(data, n)
        gpu = cpu.to("cuda")
        t = time.perf_counter()
        a = fit(MODEL, cpu)
        t_cpu = time.perf_counter() - t
        torch.cuda.synchronize()
        t = time.perf_counter()
        b = fit(MODEL, gpu)
        torch.cuda.synchronize()
        t_gpu = time.perf_counter() - t
        diff = float((a.delta_rms - b.delta_rms.cpu()).abs().max())
        print(f"| {n} | {t_cpu:.2f} | {t_gpu:.2f} | {t_cpu / t_gpu:.2f}x | {diff:.1e} |")
        sys.stdout.flush()


def reset_peak_memory() -> bool:
    """Reset this process's ``VmHWM`` to its current RSS (Linux ``clear_refs``); whether it could."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def peak_memory() -> int:
    """This process's own high-water mark of resident memory in bytes (``VmHWM``): ``ru_maxrss`` of a
    child started by fork and exec carries its parent's peak."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024      # no /proc: not Linux


def memory_child(n: int, data_dir: str) -> None:
    data = curet.load(data_dir).measurements(exclude_specular=True)
    big = repeated(data, n)
    big = Measurements(big.theta_i.float(), big.theta_s.float(), big.phi_s.float(), big.radiance.float())
    t = time.perf_counter()
    res = fit(MODEL, big, dtype=torch.float32)
    dt = time.perf_counter() - t
    rss = peak_memory()
    ok = int((torch.isfinite(res.delta_rms)).sum())
    print(json.dumps({"curves": n, "seconds": dt, "peak_rss": rss, "finite": ok}))


def section_memory(data, data_dir: str, n: int, threads: int):
    small = Measurements(data.theta_i.float(), data.theta_s.float(), data.phi_s.float(), data.radiance.float())
    fit(MODEL, small, dtype=torch.float32)
    t = time.perf_counter()
    fit(MODEL, small, dtype=torch.float32)
    per61 = (time.perf_counter() - t) / data.num_curves
    cmd = [sys.executable, __file__, "--data", data_dir, "--threads", str(threads), "--memory-child", str(n)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    r = json.loads(out)
    print(f"[memory] {n} curves × {data.num_angles} angles, float32, {MODEL}: {r['seconds']:.1f} s, peak RSS "
          f"{r['peak_rss'] / 2 ** 30:.2f} GiB (target < 2 GiB), {r['finite']} curves fitted; "
          f"{1e3 * r['seconds'] / n:.2f} ms/curve vs {1e3 * per61:.2f} ms/curve at 61 "
          f"(ratio {r['seconds'] / n / per61:.2f}, target ≤ 1)")


def section_stderr(ds):
    data = ds.measurements(samples=[39], exclude_specular=True)
    r64 = fit(MODEL, data, dtype=torch.float64)
    r32 = fit(MODEL, data.to(torch.float32), dtype=torch.float32)
    parts = []
    for n in ("slope", "beta", "n", "absorption"):
        a, b = float(r64.stderr[n].reshape(-1)[0]), float(r32.stderr[n].reshape(-1)[0])
        parts.append(f"{n} {b:.4g}/{a:.4g} = {b / a:.3f}")
    print("[stderr] sample 39, float32/float64 standard errors: " + ", ".join(parts) + " (target 0.9–1.1)")


FACE_OPTIONS = dict(normalization="scale", bounds={"slope": (0.01, 2.0), "beta": (0.01, 1.0), "absorption": (0.0, 1.0)},
                    fixed={"n": 1.37})


def _old_new_cases(data: Measurements, big: int) -> list:
    """(name, radiance, angles, fit options) of the old-against-new cases: the CUReT curves (max
    normalization, n free) at 61 and ``big`` curves, and face-like curves (64 subjects × 4 regions × 3
    channels × 35 bins, 1 % noise, "scale" normalization, n held at 1.37, the face study's bounds)."""
    theta, y = face_curves(64)
    theta, y = theta.double(), y.double()
    face = (theta, theta, torch.full_like(theta, math.pi))
    shared = (data.theta_i, data.theta_s, data.phi_s)
    cases = [("CUReT-like", data.radiance, shared, {}), ("face-like", y, face, FACE_OPTIONS)]
    if big > data.num_curves:
        cases.insert(1, ("CUReT-like", repeated(data, big).radiance, shared, {}))
    return cases


def timed_fit(root, radiance, angles, options: dict, model: str = MODEL):
    """``fit(model, …)`` with the package at ``root`` (None: this checkout's): its CPU time and Δ_RMS."""
    with package(root):
        measurements = importlib.import_module("torchskin.measurements").Measurements(*angles, radiance)
        run = importlib.import_module("torchskin.fitting").fit
        t = time.process_time()
        res = run(model, measurements, **options)
        return time.process_time() - t, res.delta_rms.reshape(-1)


def section_old(data: Measurements, ref: str, big: int, repeats: int):
    """The default fit with the code of commit ``ref`` and with this checkout's, interleaved round by round."""
    print(f"| case | curves | CPU s, {ref[:7]} | CPU s, this checkout | speed-up | worst relative Δ_RMS change "
          f"| curves worse by > 1e-4 |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as scratch:
        sides = {"old": old_package(ref, Path(scratch) / "old"), "new": None}
        for name, radiance, angles, options in _old_new_cases(data, big):
            rounds = repeats if radiance.shape[:-1].numel() <= 1000 else 1
            times, out = {"old": [], "new": []}, {}
            if rounds > 1:
                for side, root in sides.items():                           # warm-up
                    timed_fit(root, radiance, angles, options)
            for r in range(rounds):
                for side in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    t, out[side] = timed_fit(sides[side], radiance, angles, options)
                    times[side].append(t)
            old, new = float(np.median(times["old"])), float(np.median(times["new"]))
            change = (out["new"] - out["old"]) / out["old"]
            print(f"| {name} | {radiance.shape[:-1].numel()} | {old:.2f} | {new:.2f} | {old / new:.2f}x | "
                  f"{float(change.nan_to_num().max()):+.1e} | {int((change > 1e-4).sum())} |")
            sys.stdout.flush()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=default_data_dir(), help="CUReT folder (default: $TORCHSKIN_DATA/curet)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--sections", default="speed,optimum,angles,memory,stderr,old,cuda",
                        help="comma-separated sections to run (default: all)")
    parser.add_argument("--curves", type=int, default=10_000, help="curves for the large angles case (default 10000)")
    parser.add_argument("--memory-curves", type=int, default=100_000, help="curves for the memory case (default 100000)")
    parser.add_argument("--scipy-starts", type=int, default=8,
                        help="starts per curve of the speed baseline (default 8: as many as the default fit's LM)")
    parser.add_argument("--old", default=OLD, help=f"the baseline commit of the old section (default {OLD[:7]})")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds of the old section (default 3)")
    parser.add_argument("--write-optima", action="store_true", help="write tests/data/curet_optima.json")
    parser.add_argument("--models", default=",".join(MODELS), help="models of the optimum section (default: all)")
    parser.add_argument("--memory-child", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.memory_child:
        memory_child(args.memory_child, args.data)
        return
    ds = curet.load(args.data)
    data = ds.measurements(exclude_specular=True)
    code = Path(fit.__code__.co_filename).resolve().parents[2]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {data.num_curves} curves × "
          f"{data.num_angles} points, max normalization, slope tied; "
          f"code from {'this checkout' if code == REPO else code}")
    sections = args.sections.split(",")
    if "speed" in sections:
        section_speed(data, args.scipy_starts)
    if "optimum" in sections:
        section_optimum(data, ds.sample_ids, args.write_optima, args.models.split(","))
    if "angles" in sections:
        section_angles(data, args.curves)
    if "memory" in sections:
        section_memory(data, args.data, args.memory_curves, args.threads)
    if "stderr" in sections:
        section_stderr(ds)
    if "old" in sections:
        section_old(data, args.old, args.curves, args.repeats)
    if "cuda" in sections:
        section_cuda(data, args.curves)


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_fit"))
