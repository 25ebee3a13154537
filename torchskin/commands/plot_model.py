"""``torchskin plot-model``: the thesis's Figure 3.6."""
from __future__ import annotations

import argparse


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "plot-model", help="draw the thesis's Figure 3.6 (R–H and the absorptive model) to a PNG",
        description="Radiance against θ_s of the R–H model (a = 0) and the absorptive model (a = 0.25, 0.40), "
                    "Exponential and Gaussian, with a bottom row showing what the absorption removes.")
    p.add_argument("--out", default="figure_3_6.png", help="output PNG path")
    return p


def run(args) -> int:
    from ..figures import figure_3_6
    from ..io import prepare_output_file

    path = figure_3_6(prepare_output_file(args.out))
    print(f"wrote {path}")
    return 0
