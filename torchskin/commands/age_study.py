"""``torchskin age-study``: the thesis's chapter 5 face study, end to end (also ``experiments/bench_age_study.py``).

Fit every scattering model to each subject's forehead, cheek and nose curves (R, G, B), correlate
the parameters with age overall and by gender, section, skin type and cosmetics, classify age groups
by the thesis's protocol and by a subject-grouped one with permutation tests, and write report.md,
fits.csv, correlations.csv, classification.csv and figures. Without --data a synthetic cohort with a
known answer is generated into the output folder first. Without --config the packaged
age_study.yaml is used (``torchskin config age_study`` prints it). A relative 'data' path in the
config is taken against the config file's folder (the working folder for the packaged one).

The whole config is checked before any work.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .output_options import add_output_options, swapped_output_policy

PACKAGED = "age_study"   # the packaged config used without --config


def _models(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "age-study", help="fit every model to face-region curves and relate the parameters to age (thesis ch. 5)",
        description=__doc__.split("\n\n", 1)[1].strip() + " " + swapped_output_policy("study", "study"))
    p.add_argument("--data", metavar="DATASET", help="capture dataset folder (subjects.csv + one folder per "
                                                     "subject); default: the config's 'data', else generate "
                                                     "the synthetic cohort")
    p.add_argument("--config", metavar="YAML", default=None,
                   help=f"study config (default: the packaged {PACKAGED}.yaml; 'torchskin config {PACKAGED}' "
                        "writes it out to start from)")
    add_output_options(p, "study", "output folder (default: out/age_study)", default="out/age_study")
    p.add_argument("--print-config", action="store_true", help="print the resolved config (YAML) and exit")
    over = p.add_argument_group("config overrides (each replaces its config key)")
    over.add_argument("--seed", type=int, metavar="N", help="cohort.seed")
    over.add_argument("--subjects", type=int, metavar="N", help="cohort.subjects")
    over.add_argument("--size", type=int, metavar="PX", help="cohort.size")
    over.add_argument("--models", type=_models, metavar="A,B", help="models (comma-separated registry names)")
    return p


def resolved_config(args) -> tuple[dict, Path | None]:
    """The checked config of ``args`` (config file, then the override flags) and the config file's path
    (None: the packaged one)."""
    from ..config import load_config, load_packaged_config
    from ..studies.age import check_config

    path = Path(args.config) if args.config else None
    raw = load_config(path) if path is not None else load_packaged_config(PACKAGED)
    overrides = {f: getattr(args, f) for f in ("seed", "subjects", "size") if getattr(args, f) is not None}
    if overrides:
        cohort = raw.get("cohort")
        raw["cohort"] = {**cohort, **overrides} if isinstance(cohort, dict) else cohort or overrides
    if args.models is not None:
        raw["models"] = args.models
    source = str(path) if path else f"{PACKAGED}.yaml (packaged)"
    return check_config(raw, source=source + (" with the command-line flags" if overrides or args.models else "")), path


def run(args) -> int:
    from ..config import config_base_dir, resolve_path
    from ..io import check_apart
    from ..studies.age import age_study
    from ..studies.age.pipeline import config_text
    from ..studies.age.references import check_subject
    from ..studies.age.summary import terminal_summary

    cfg, path = resolved_config(args)
    if args.data is not None:
        data = Path(args.data)
    elif cfg["data"] is not None:
        data = resolve_path(cfg["data"], config_base_dir(path))
    else:
        data = None
    check_subject(cfg, data, str(path) if path else f"{PACKAGED}.yaml (packaged)")
    if args.print_config:
        print(config_text({**cfg, "data": None if data is None else str(data)}), end="")
        return 0
    check_apart(args.out, {"--data" if args.data is not None else "data (the config's)": data})
    study, files = age_study(cfg, data, args.out, progress=args.progress, overwrite=args.overwrite)
    print(terminal_summary(study, files))
    return 0
