"""``torchskin sweep``: a grid of trials from a YAML config, resumable, locally or on Ray.

Expand the config's grid over its base config, run every trial not finished yet and write one
result.json per trial (atomically) under the output folder, then results.csv and results.md over all
finished trials. Every trial's config and the output folder are checked before the first trial runs
(a bad one: one line naming the trial and the key, nothing created). Killed and started again, it
skips finished trials.
"""
from __future__ import annotations

import argparse


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep", help="run a grid of trials (model, λ, channels, regions, seed…) from a YAML config",
        description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("--config", required=True,
                   help="sweep YAML, e.g. the packaged one written out by 'torchskin config sweep --out sweep.yaml'")
    p.add_argument("--out", metavar="DIR", help="output folder; default the config's 'out' (relative to the config)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="run trials one after another here, or as Ray tasks (pip install 'torchskin[distributed]')")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="Ray cluster to join ('auto' for the one 'ray start' made here, or ray://host:10001); "
                        "default: the config's ray.address, else a new local instance")
    p.add_argument("--num-cpus", type=int, metavar="N", help="CPUs of a new local Ray instance (default: all)")
    return p


def run(args) -> int:
    from ..sweep import SweepConfig, run_sweep

    cfg = SweepConfig.from_yaml(args.config, out=args.out)
    trials = cfg.trials()
    records = run_sweep(cfg, backend=args.backend, progress=args.progress, ray_address=args.ray_address,
                        num_cpus=args.num_cpus)
    print(f"{len(records)}/{len(trials)} trials finished ({cfg.trial}); results in {cfg.out}")
    print((cfg.out / "results.md").read_text(), end="")
    return 0
