"""Time the ScatteringFeatures layer: forward (batched LM fit) + backward (implicit function theorem).

    python experiments/bench_layer.py [--threads 1] [--subjects 64] [--repeats 5] [--compile] [--old REF]

Curves: subjects × 4 regions × 3 channels × 35 bins (0–70° in 2° bins, conventions: Faces and age) of
the absorptive Exponential model with 1 % noise, ``scale`` normalization, slope in
[0.01, 2]. In one process, interleaved round by round: the layer capped at 50
iterations (which stops some curves before they converge), the defaults (solved to the
tolerance) and the face study's settings (``ScatteringFeatures.for_study()``: n held); each
line gives CPU time (median and min of the rounds), the converged fraction and the iterations. With
``--compile``, a user model (layer + MLP) goes through ``torch.compile``: the
layer's inner solve is excluded from the graph, the MLP compiles, outputs match. With ``--old REF``,
every case also runs with the code of commit ``REF`` (read out of git) and with this checkout's,
interleaved round by round in this process: CPU times, speed-ups and the largest changes of the
parameters and of the gradient.
"""
from __future__ import annotations

import argparse
import importlib
import math
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import torch

from baseline import old_package, package
from torchskin.layers import ScatteringFeatures
from torchskin.models import build_model


def curves(subjects: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    shape = (subjects, 4, 3)
    theta = (torch.arange(35) + 0.5) * math.radians(2.0)
    truth = build_model("absorptive-exponential", batch_shape=shape)
    truth.set(slope=0.2 + 0.5 * torch.rand(shape, generator=g), beta=0.2 + 0.6 * torch.rand(shape, generator=g),
              absorption=0.5 * torch.rand(shape, generator=g))
    with torch.no_grad():
        y = truth(theta, theta, torch.full_like(theta, math.pi))
    return theta, y * (1 + 0.01 * torch.randn(y.shape, generator=g))


def forward_backward(layer: ScatteringFeatures, theta, y):
    """One forward + backward of ``layer`` on ``y``; returns the forward's CurveInfo."""
    yy = y.clone().requires_grad_(True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p, info = layer(yy, theta, return_info=True)
    p.nan_to_num().sum().backward()
    return info


def timed_rounds(cases: dict, theta, y, repeats: int) -> dict:
    """Every case once per round, the order reversed every other round: the machine's speed drifts
    (it may be shared), and interleaving lets every case see the same drift. Per case: CPU times
    (process_time) and wall times of each round, and the last CurveInfo."""
    out = {name: {"cpu": [], "wall": []} for name in cases}
    for name, layer in cases.items():
        out[name]["info"] = forward_backward(layer, theta, y)          # allocator and kernel warm-up
    for r in range(repeats):
        for name in (list(cases) if r % 2 == 0 else list(reversed(cases))):
            c, t = time.process_time(), time.perf_counter()
            out[name]["info"] = forward_backward(cases[name], theta, y)
            out[name]["cpu"].append(time.process_time() - c)
            out[name]["wall"].append(time.perf_counter() - t)
    return out


CASES = {"capped at 50 iterations": dict(bounds={"slope": (0.01, 2.0)}, max_iter=50),
         "the defaults": dict(bounds={"slope": (0.01, 2.0)}),
         "the study's settings (n 1.37)": None}


def _timed_layer(root, options: dict | None, theta, y):
    """Forward + backward of the layer with ``options`` (None: ``for_study()``) with the package at ``root``
    (None: this checkout's): its CPU time, the parameters and the radiance's gradient."""
    with package(root):
        features = importlib.import_module("torchskin.layers").ScatteringFeatures
        layer = features.for_study() if options is None else features(**options)
        yy = y.clone().requires_grad_(True)
        t = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            p = layer(yy, theta)
        p.nan_to_num().sum().backward()
        return time.process_time() - t, p.detach(), yy.grad


def section_old(ref: str, theta, y, repeats: int) -> None:
    """Every case with the code of commit ``ref`` and with this checkout's, interleaved round by round."""
    print(f"| case | CPU s, {ref[:7]} | CPU s, this checkout | speed-up | max \\|Δ parameter\\| "
          f"| max \\|Δ gradient\\| / max \\|gradient\\| |")
    print("|---|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as scratch:
        sides = {"old": old_package(ref, Path(scratch) / "old"), "new": None}
        for name, options in CASES.items():
            times, out = {"old": [], "new": []}, {}
            for root in sides.values():                                    # warm-up
                _timed_layer(root, options, theta, y)
            for r in range(repeats):
                for side in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    t, *out[side] = _timed_layer(sides[side], options, theta, y)
                    times[side].append(t)
            old, new = statistics.median(times["old"]), statistics.median(times["new"])
            dp = float((out["new"][0] - out["old"][0]).abs().nan_to_num().max())
            dg = float((out["new"][1] - out["old"][1]).abs().max() / out["old"][1].abs().max())
            print(f"| {name} | {old:.3f} | {new:.3f} | {old / new:.2f}x | {dp:.1e} | {dg:.1e} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--subjects", type=int, default=64, help="batch of subjects (default 64)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed rounds, each running every case once; medians reported (default 5)")
    parser.add_argument("--compile", action="store_true", help="also check torch.compile of a model using the layer")
    parser.add_argument("--old", default=None, metavar="REF",
                        help="also time every case with the code of commit REF against this checkout's")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    theta, y = curves(args.subjects)
    layer = ScatteringFeatures(bounds={"slope": (0.01, 2.0)})
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; curves {tuple(y.shape)}, "
          f"parameters {layer.names}; forward + backward, median of {args.repeats} interleaved rounds")
    cases = {name: layer if name == "the defaults" else ScatteringFeatures.for_study() if options is None
             else ScatteringFeatures(**options) for name, options in CASES.items()}
    results = timed_rounds(cases, theta, y, args.repeats)
    for name, lay in cases.items():
        r, info = results[name], results[name]["info"]
        print(f"{name:28s} CPU {statistics.median(r['cpu']):7.3f} s (min {min(r['cpu']):.3f}), wall "
              f"{statistics.median(r['wall']):7.3f} s; converged {float(info.converged.float().mean()):6.1%}, "
              f"iterations median {float(info.iterations.float().median()):.0f}, max {int(info.iterations.max())} "
              f"(cap {lay.settings.max_iter})")
    base = results["capped at 50 iterations"]["cpu"]
    for name in list(cases)[1:]:
        ratios = [t / b for t, b in zip(results[name]["cpu"], base)]
        print(f"CPU ratio {name} / capped at 50: {statistics.median(ratios):.2f} (median of the rounds' ratios)")
    if args.old:
        section_old(args.old, theta, y, args.repeats)

    if args.compile:
        head = torch.nn.Sequential(torch.nn.Flatten(1), torch.nn.Linear(4 * 3 * len(layer.names), 16),
                                   torch.nn.ReLU(), torch.nn.Linear(16, 4))

        class AgeModel(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.features, self.head = layer, head

            def forward(self, radiance, angles):
                return self.head(self.features(radiance, angles))

        eager = AgeModel()
        compiled = torch.compile(eager)
        t = time.perf_counter()
        out_c = compiled(y, theta)
        t_c = time.perf_counter() - t
        out_e = eager(y, theta)
        yy = y.clone().requires_grad_(True)
        compiled(yy, theta).sum().backward()
        ok = torch.allclose(out_c, out_e, atol=1e-5) and bool(torch.isfinite(yy.grad).all())
        print(f"torch.compile(layer + MLP): first call {t_c:.1f} s, matches eager: {ok}, "
              f"backward finite: {bool(torch.isfinite(yy.grad).all())}")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_layer"))
