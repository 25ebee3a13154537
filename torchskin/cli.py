"""The ``torchskin`` command line."""
from __future__ import annotations

import argparse
import sys


def _plot_model(args) -> int:
    from .figures import figure_3_6

    path = figure_3_6(args.out)
    print(f"wrote {path}")
    return 0


def _fit_brdf(args) -> int:
    from .data import curet
    from .fitting import fit

    ds = curet.load(args.data)
    data = ds.measurements(exclude_specular=not args.keep_specular, samples=[args.sample])
    res = fit(args.model, data, normalization=args.normalization, method=args.method,
              tie_slopes=not args.free_slopes, progress=args.progress)
    name = ds.names.get(args.sample, "")
    for c, channel in enumerate(ds.channels):
        print(f"CUReT sample {args.sample} {name} [{channel}], {int(res.num_points[0, c])} points")
        print(res.summary((0, c)))
    return 0


def _compare_curet(args) -> int:
    from .analysis import brdf_comparison

    cfg = brdf_comparison.ComparisonConfig.from_yaml(args.config, data=args.data, out=args.out)
    cmp = brdf_comparison.run(cfg, progress=args.progress)
    for key, path in brdf_comparison.write_outputs(cmp).items():
        print(f"{key:10s} {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchskin", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plot-model", help="draw the thesis's Figure 3.6 to a PNG")
    p.add_argument("--out", default="figure_3_6.png", help="output PNG path")
    p.set_defaults(func=_plot_model)

    from .models import available_models

    p = sub.add_parser("fit-brdf", help="fit a model to one CUReT sample and print its parameters")
    p.add_argument("--data", required=True, help="CUReT folder (table.txt + abrdf.dat or r/g/bbrdf.dat)")
    p.add_argument("--sample", type=int, required=True, help="CUReT sample number, e.g. 39 (human skin)")
    p.add_argument("--model", default="absorptive-exponential", choices=available_models())
    p.add_argument("--normalization", default="max", choices=("max", "scale", "none"))
    p.add_argument("--method", default="grid+gradient", choices=("grid", "gradient", "grid+gradient"))
    p.add_argument("--free-slopes", action="store_true", help="fit sub_slope separately from slope")
    p.add_argument("--keep-specular", action="store_true", help="keep the 7 mirror-direction measurements")
    p.add_argument("--progress", action="store_true")
    p.set_defaults(func=_fit_brdf)

    p = sub.add_parser("compare-curet", help="the thesis's chapter 3 comparison (CSV, report, figures)")
    p.add_argument("--config", required=True, help="YAML config, e.g. configs/curet.yaml")
    p.add_argument("--data", help="CUReT folder (overrides the config)")
    p.add_argument("--out", help="output folder (overrides the config)")
    p.add_argument("--progress", action="store_true")
    p.set_defaults(func=_compare_curet)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"torchskin {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
