"""The thesis's chapter 3 comparison on real CUReT data, as one command.

    python experiments/curet_comparison.py [--config configs/curet.yaml] [--data DIR] [--out DIR]

Fits every model to every sample and channel and writes, atomically, a CSV of all
fits, a Markdown report with Tables 3.2–3.4 beside the thesis's values, and the
figures (predictions for Figs 3.12/3.13, fitted spheres for Fig 3.14).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from torchskin.analysis import brdf_comparison

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=str(ROOT / "configs" / "curet.yaml"))
    parser.add_argument("--data", help="CUReT folder (overrides the config)")
    parser.add_argument("--out", help="output folder (overrides the config)")
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)
    cfg = brdf_comparison.ComparisonConfig.from_yaml(args.config, data=args.data, out=args.out)
    if not Path(cfg.data).is_absolute() and args.data is None:
        cfg.data = str((ROOT / cfg.data).resolve())
    t = time.perf_counter()
    cmp = brdf_comparison.run(cfg, progress=args.progress)
    files = brdf_comparison.write_outputs(cmp)
    print(f"fitted {len(cmp.results)} models to {len(cmp.dataset.sample_ids)} samples in "
          f"{time.perf_counter() - t:.1f} s")
    for k, p in files.items():
        print(f"  {k:10s} {p}")


if __name__ == "__main__":
    main()
