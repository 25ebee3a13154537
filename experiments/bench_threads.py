"""1 against 2 torch threads on the CUReT comparison's fits, with and without other work on the cores.

    python experiments/bench_threads.py [--runs 3] [--busy 0 1 4] [--data DIR]

For each count of busy processes beside it (pure-Python loops, one core each), the comparison's
fits of every model to the 61 CUReT samples (``torchskin.studies.curet.run``) run with 1 and with 2
torch threads, alternating, ``--runs`` times each; the table gives the range of wall times. The
results page's Threads table, and the reason ``--threads`` defaults to 1, come from this script.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import torch

from bench_options import experiment_parser
from torchskin.config import data_dir
from torchskin.studies import curet

BUSY_LOOP = "while True: pass"


def fit_seconds(config: curet.ComparisonConfig, threads: int) -> float:
    torch.set_num_threads(threads)
    t = time.perf_counter()
    curet.run(config)
    return time.perf_counter() - t


def span(values: list[float]) -> str:
    return f"{min(values):.1f}–{max(values):.1f} s" if len(values) > 1 else f"{values[0]:.1f} s"


def main(argv=None) -> int:
    parser = experiment_parser(__doc__, threads=False, runs=(3, "timed runs per thread count and condition"),
                               data=(None, "CUReT folder; default $TORCHSKIN_DATA/curet"))
    parser.add_argument("--busy", type=int, nargs="+", default=[0, 1, 4],
                        help="counts of busy processes beside the fits (default 0 1 4)")
    args = parser.parse_args(argv)
    config = curet.ComparisonConfig(data=str(data_dir(args.data, "curet")))
    fit_seconds(config, 1)                                            # data loading and warm-up
    print(f"torch {torch.__version__}, {os.cpu_count()} CPU cores; {args.runs} runs per cell, 1 and 2 threads "
          "alternating; wall time of the fits of 7 models to 61 CUReT samples")
    print("\n| busy processes beside it | 1 thread | 2 threads | 2 threads / 1 thread (medians) |\n|---|---|---|---|")
    for busy in args.busy:
        others = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(busy)]
        try:
            times = {1: [], 2: []}
            for _ in range(args.runs):
                for threads in (1, 2):
                    times[threads].append(fit_seconds(config, threads))
        finally:
            for p in others:
                p.kill()
                p.wait()
        ratio = sorted(times[2])[len(times[2]) // 2] / sorted(times[1])[len(times[1]) // 2]
        print(f"| {busy} | {span(times[1])} | {span(times[2])} | {ratio:.2f}× |")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's table onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_threads"))
