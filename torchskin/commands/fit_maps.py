"""``torchskin fit-maps``: fit a scattering model to every pixel of a multi-light capture.

Reads a capture folder (``lights.csv`` and its frames, optional ``mask.png`` and normals; a Yale B
folder or a psm sphere set; the format is in the data guide), fits every pixel of its mask
(:func:`torchskin.maps.fit_maps`: per-pixel angles, ``scale`` normalization, the face study's ranges
and held values unless --bound/--fix say otherwise) and writes into ``--out``: ``maps.npz`` (one
(H, W) array per fitted parameter, ``<name>_stderr``, ``delta_rms``, ``status``, ``normals``,
``mask``), ``maps.png`` and ``report.md``.
"""
from __future__ import annotations

import argparse
import math

from ..errors import InputError
from .output_options import add_output_options, swapped_output_policy

OWNED = ("report.md", "maps.npz")
DESCRIPTION = ("Fit a scattering model to every pixel of a multi-light capture: a folder with lights.csv "
               "(frame,x,y,z[,intensity]) and its frames, optional mask.png and normals.png/normals.npy (the "
               "format is in the data guide), a Yale B folder or a psm sphere set. Each pixel's curve has its own "
               "angles per light; the fit uses scale normalization and the face study's ranges and held values "
               "(n = 1.37 for the layered models) unless --bound and --fix change them. Writes maps.npz (one "
               "(H, W) array per fitted parameter, <name>_stderr, delta_rms, status, normals, mask), maps.png and "
               "report.md.")


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _setting(text: str) -> tuple[str, list[float]]:
    name, sep, values = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE(S), got {text!r}")
    return name.strip(), [_number(v) for v in values.split(",")]


def register(subparsers) -> argparse.ArgumentParser:
    from ..models import available_models

    p = subparsers.add_parser("fit-maps", help="fit a model to every pixel of a multi-light capture (parameter maps)",
                              description=DESCRIPTION + "\n\n" + swapped_output_policy("fit", "fit-maps"))
    p.add_argument("--data", required=True, metavar="CAPTURE",
                   help="capture folder: lights.csv (frame,x,y,z[,intensity]) and its frames, or a Yale B folder, "
                        "or a psm sphere set (required)")
    p.add_argument("--model", default="absorptive-exponential", choices=available_models(), metavar="MODEL",
                   help="model to fit, one of %(choices)s")
    add_output_options(p, "fit-maps", "output folder (required)", required=True)
    p.add_argument("--bound", type=_setting, action="append", default=None, metavar="NAME=LO,HI",
                   help="fit range of a parameter, replacing the face study's; frees a held one (repeatable)")
    p.add_argument("--fix", type=_setting, action="append", default=None, metavar="NAME=VALUE",
                   help="hold a parameter at a value, besides the study's held ones (repeatable)")
    p.add_argument("--channel", default="gray", choices=("gray", "r", "g", "b"),
                   help="the channel fitted; gray is the mean of the channels")
    p.add_argument("--min-lights", type=int, default=6, metavar="N",
                   help="usable lights a pixel needs; fewer: status no_data")
    p.add_argument("--horizon", type=_number, default=0.05, metavar="COS",
                   help="a light with n·l at most this is below the pixel's horizon")
    p.add_argument("--shadow", type=_number, default=0.1, metavar="FRACTION",
                   help="a sample below this fraction of its Lambertian expectation is shadowed (0: none)")
    p.add_argument("--saturation", type=_number, default=0.98, metavar="LEVEL",
                   help="linear frame value (white = 1) from which a sample is saturated")
    p.add_argument("--noise", default="shot", choices=("uniform", "relative", "shot"),
                   help="noise model weighting the samples: one variance per pixel, σ ∝ value, or σ² ∝ value")
    p.add_argument("--chunk", type=int, default=4096, metavar="PIXELS", help="pixels fitted together")
    p.add_argument("--prior", default="none", choices=("none", "pool"),
                   help="pool: each map averaged over discs of --prior-radius pixels, weighted by 1/stderr²")
    p.add_argument("--prior-radius", type=int, default=2, metavar="PX", help="radius of the prior's discs")
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="local: the chunks here, one after another; ray: each chunk a Ray task")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join ('auto', 'ray://host:10001'); default: start a local instance")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="CPUs of the local Ray instance (default: all)")
    return p


def _options(args):
    from ..maps import CurveOptions, MapOptions
    from ..models import study_policy

    bounds = {}
    for name, values in args.bound or ():
        if len(values) != 2 or not values[0] < values[1]:
            raise InputError(f"--bound {name}: expected NAME=LO,HI with LO < HI, got {values}")
        bounds[name] = tuple(values)
    fixed = {k: v for k, v in study_policy(args.model).fixed.items() if k not in bounds}
    for name, values in args.fix or ():
        if len(values) != 1:
            raise InputError(f"--fix {name}: expected one value, got {values}")
        fixed[name] = values[0]
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: expected at least 1, got {args.workers}")
    try:
        curves = CurveOptions(horizon=args.horizon, saturation=args.saturation, shadow=args.shadow,
                              min_lights=args.min_lights, channel=args.channel, noise=args.noise)
        return MapOptions(bounds=bounds, fixed=fixed, curves=curves, chunk=args.chunk,
                          prior=None if args.prior == "none" else args.prior, prior_radius=args.prior_radius)
    except ValueError as exc:
        flag = str(exc).split(":")[0].replace("_", "-")
        raise InputError(f"--{flag}: {str(exc).split(':', 1)[1].strip()}") from None


def _check_parameters(model: str, options) -> None:
    from ..maps.fit import resolve
    from ..models import build_model

    known = build_model(model).parameter_names()
    for flag, given in (("--bound", options.bounds), ("--fix", options.fixed or {})):
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise InputError(f"{flag}: {', '.join(unknown)} not a parameter of {model} ({', '.join(known)})")
    try:
        resolve(model, options)
    except ValueError as exc:
        raise InputError(f"--bound/--fix: {exc}") from None


def run(args) -> int:
    from pathlib import Path

    from ..capture.light_capture import load_light_capture
    from ..figures.maps import maps_figure
    from ..io import check_apart, shown_path, staged_output, write_text
    from ..maps import fit_maps

    check_apart(args.out, {"--data": args.data})
    if args.backend == "ray":
        from ..sweep.ray_backend import check_reachable

        check_reachable(args.address)
    options = _options(args)
    _check_parameters(args.model, options)
    with staged_output(args.out, owned=OWNED, overwrite=args.overwrite, command="torchskin fit-maps") as folder:
        capture = load_light_capture(args.data)
        maps = fit_maps(capture, args.model, options, backend=args.backend, address=args.address,
                        workers=args.workers, progress=args.progress)
        maps.save(folder / "maps.npz")
        maps_figure(folder / "maps.png", maps, title=f"{args.model} on {Path(args.data).name}")
        write_text(folder / "report.md", maps.report(shown_path(args.data)))
    st = maps.status_counts()
    H, W = maps.status.shape
    print(f"{H} × {W} pixels: {st['ok']} fitted, {st['no_data']} no_data, {st['masked']} outside the mask; "
          f"{maps.counts['usable']} of {maps.counts['total']} samples used; {maps.seconds:.1f} s")
    print(f"maps: {shown_path(Path(args.out) / 'maps.npz')} (report.md and maps.png beside it)")
    return 0
