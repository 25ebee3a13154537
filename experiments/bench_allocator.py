"""Where a large fit's CPU time goes besides the arithmetic: the kernel's page faults, with glibc's malloc as it
comes, with it told to keep the memory it frees, and with PyTorch's transparent huge pages.

    python experiments/bench_allocator.py [--data DIR] [--threads 1] [--curves 61,2000] [--models a,b,...]

Each case runs the default ``fit(model, curves)`` (CUReT curves repeated with 1 % noise, as bench_fit's
``--curves``; 198 points, ``max`` normalization) in a fresh child process, once as a warm-up and once
measured, and prints that fit's user and system CPU seconds, its minor page faults and the child's peak
RSS, under three environments: as it is; "kept": ``MALLOC_MMAP_THRESHOLD_`` = 64 MiB and
``MALLOC_TRIM_THRESHOLD_`` = 256 MiB; "huge": ``THP_MEM_ALLOC_ENABLE`` = 1. glibc's malloc maps every
block above its mmap threshold afresh (the threshold follows the blocks freed, up to 32 MiB) and hands
memory above its trim threshold back to the kernel; a fit whose temporaries are tens of MiB then faults
every page of them in again at every step, and the kernel's zeroing of those pages counts as system
time. The two malloc variables (read when a process starts) keep that memory in the process; PyTorch's
variable asks the kernel for 2 MiB pages for blocks of 2 MiB and more (where transparent huge pages
are allowed on request), up to 512 times fewer faults. The fit's Δ_RMS are the same to the bit under
all three (checked here: the children print a digest of them). The malloc variables act on glibc's
malloc only, the huge pages on Linux only. Each cell is one run.
"""
from __future__ import annotations

import hashlib
import json
import os
import resource
import subprocess
import sys
import time

import torch

from bench_fit import default_data_dir, repeated
from bench_options import experiment_parser
from torchskin.data import curet
from torchskin.fitting import fit

VARIANTS = {"kept": {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)},
            "huge": {"THP_MEM_ALLOC_ENABLE": "1"}}


def child(model: str, curves: int, data_dir: str) -> None:
    """One warm-up fit and one measured fit; prints its numbers as one JSON line."""
    data = curet.load(data_dir).measurements(exclude_specular=True)
    data = repeated(data, curves) if curves != data.num_curves else data
    fit(model, data)
    before = resource.getrusage(resource.RUSAGE_SELF)
    res = fit(model, data)
    after = resource.getrusage(resource.RUSAGE_SELF)
    digest = hashlib.sha256(res.delta_rms.numpy().tobytes()).hexdigest()[:12]
    print(json.dumps({"user": after.ru_utime - before.ru_utime, "sys": after.ru_stime - before.ru_stime,
                      "faults": after.ru_minflt - before.ru_minflt, "rss_mb": after.ru_maxrss / 1024,
                      "digest": digest}))


def measure(model: str, curves: int, args, env: dict) -> dict:
    """A child's numbers for one fit under the environment ``env``."""
    cmd = [sys.executable, __file__, "--child", f"{model}:{curves}", "--data", args.data, "--threads", str(args.threads)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = experiment_parser(__doc__, data=(default_data_dir(), "CUReT folder"), curves=("61,2000", "curve counts"),
                               models=("absorptive-exponential,rh-exponential,oren-nayar", "models"),
                               child=("", "internal: MODEL:CURVES of a child fit"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.child:
        model, curves = args.child.split(":")
        child(model, int(curves), args.data)
        return 0
    plain = {k: v for k, v in os.environ.items() if not any(k in env for env in VARIANTS.values())}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; one fit per child process after a warm-up; "
          + "; ".join(f"'{name}': {' '.join(f'{k}={v}' for k, v in env.items())}" for name, env in VARIANTS.items()))
    head = ["model", "curves", "user s", "system s", "page faults", "peak RSS MB"]
    for name in VARIANTS:
        head += [f"user s, {name}", f"system s, {name}", f"page faults, {name}", f"peak RSS MB, {name}",
                 f"CPU ratio, {name}"]
    print("| " + " | ".join(head) + " | same Δ_RMS |")
    print("|---|" + "---:|" * (len(head) - 1) + "---|")
    t = time.perf_counter()
    for model in args.models.split(","):
        for curves in (int(c) for c in args.curves.split(",")):
            base = measure(model, curves, args, plain)
            cells = [model, str(curves), f"{base['user']:.2f}", f"{base['sys']:.2f}", str(base["faults"]),
                     f"{base['rss_mb']:.0f}"]
            same = True
            for env in VARIANTS.values():
                m = measure(model, curves, args, {**plain, **env})
                ratio = (base["user"] + base["sys"]) / (m["user"] + m["sys"])
                cells += [f"{m['user']:.2f}", f"{m['sys']:.2f}", str(m["faults"]), f"{m['rss_mb']:.0f}", f"{ratio:.2f}x"]
                same &= m["digest"] == base["digest"]
            print("| " + " | ".join(cells) + f" | {'yes' if same else 'no'} |", flush=True)
    print(f"\nwall {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_allocator"))
