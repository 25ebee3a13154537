"""``torchskin compare-curet``: the thesis's chapter 3 comparison (also ``experiments/curet_comparison.py``).

Fit every model of the config to every CUReT sample and write a CSV of all fits, a Markdown report
with Tables 3.2–3.4 beside the thesis's values, and Figures 3.12–3.14. Relative paths in the config
are taken against the config file's folder; the whole config is checked before any work.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from .output_options import add_output_options, swapped_output_policy

# what every comparison writes: a folder whose manifest lists them is a previous output
OWNED = ("report.md", "curet_fits.csv")


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "compare-curet", help="the thesis's chapter 3 comparison on CUReT (CSV, report, figures)",
        description=__doc__.split("\n\n", 1)[1].strip() + " " + swapped_output_policy("run", "comparison"))
    p.add_argument("--config", required=True,
                   help="YAML config, e.g. the packaged one written out by 'torchskin config curet --out curet.yaml'")
    p.add_argument("--data", metavar="DIR", help="CUReT folder; default the config's 'data', else $TORCHSKIN_DATA/curet")
    add_output_options(p, "comparison", "output folder; default the config's 'out', else out/curet_comparison")
    return p


def run(args) -> int:
    import dataclasses

    from ..io import check_apart, staged_output
    from ..studies import curet as brdf_comparison

    cfg = brdf_comparison.ComparisonConfig.from_yaml(args.config, data=args.data, out=args.out)
    check_apart(cfg.out, {"--data": cfg.data})
    t = time.perf_counter()
    # written beside --out and swapped in whole: an interrupted run leaves the previous output as it was
    with staged_output(cfg.out, owned=OWNED, overwrite=args.overwrite, command="torchskin compare-curet") as staging:
        cmp = brdf_comparison.run(cfg, progress=args.progress)
        cmp.config = dataclasses.replace(cfg, out=str(staging))
        files = brdf_comparison.write_outputs(cmp)
    print(f"fitted {len(cmp.results)} models to {len(cmp.dataset.sample_ids)} samples in "
          f"{time.perf_counter() - t:.1f} s")
    for key, path in files.items():
        print(f"  {key:10s} {Path(cfg.out) / path.name}")
    return 0
