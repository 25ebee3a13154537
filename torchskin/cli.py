"""The ``torchskin`` command line."""
from __future__ import annotations

import argparse
import sys


def _plot_model(args) -> int:
    from .figures import figure_3_6

    path = figure_3_6(args.out)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchskin", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plot-model", help="draw the thesis's Figure 3.6 to a PNG")
    p.add_argument("--out", default="figure_3_6.png", help="output PNG path")
    p.set_defaults(func=_plot_model)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
