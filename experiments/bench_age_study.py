"""Where the time of ``torchskin age-study`` goes, on the default 48-subject synthetic cohort, and
what the speed-ups of its models and render saved.

Runs the whole study (render → load → curves → fits → statistics → classification → report) with
the code of an older commit (``--old``, default: the last one before those speed-ups) and then with
this checkout's, one after the other in this process, after an untimed 8-subject study that warms
the process up: the older ``torchskin`` package is read out of git into a temporary folder and
swapped into ``sys.modules`` for its run. Prints the report's
fit-quality and recovery tables and its conclusions, then each stage's CPU time (this process's
own work: wall time also counts whatever else runs on the cores) and wall time, old and new, with
their ratios and the thread count, and whether the two runs' outputs agree (the CSVs byte for
byte, ``report.md`` but for its times and its data path, every file of the rendered cohort).
Optional baseline, in the same process:
the absorptive model fitted directly on the curves' own angles (one ``fit`` call, its grid on
every curve's angles) against the study's two-stage fit.

    PYTHONPATH=$PWD python experiments/bench_age_study.py [--threads 1] [--subjects 48] [--old REF | --no-old]
                                                          [--direct-fit]
"""
from __future__ import annotations

import argparse
import os
import re
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import torch  # noqa: E402

from baseline import OLD, old_package, package  # noqa: E402

CSVS = ("fits.csv", "correlations.csv", "classification.csv", "recovery.csv")
NAMES = {"cohort": "render (cohort)"}


def _section(report: str, heading: str, lists: bool) -> list[str]:
    """One section of ``report.md``: its title in bold, its tables and, with ``lists``, its lists."""
    body = next(part for part in report.split("\n## ") if ("## " + part).startswith(heading)).splitlines()
    keep = [line for line in body[1:] if line.startswith("|") or (lists and line.startswith(("- ", "  - ")))]
    return [f"**{body[0].strip()}**", ""] + keep + [""]


def _study(root: Path | None, raw: dict, out: Path):
    """One whole study of config ``raw`` (resolved by that package's own check) with the package at
    ``root``: (its stage seconds, CPU seconds, the study, files)."""
    with package(root):
        from torchskin.studies.age.schema import check_config
        from torchskin.studies.age.workflow import age_study

        cfg = check_config(raw)
        t = time.perf_counter()
        study, files = age_study(cfg, None, out)
        study.seconds["wall"] = time.perf_counter() - t
        return study, files


def _masked(report: str) -> str:
    """``report.md`` without what differs from run to run: times and the data folder's path."""
    report = report.split("\n## Time\n")[0]
    report = re.sub(r"\| [0-9.]+ s \|$", "| – |", report, flags=re.M)
    return re.sub(r"^Data: `[^`]*`", "Data: `…`", report, flags=re.M)


def _same_files(a: Path, b: Path) -> bool:
    """Whether folders ``a`` and ``b`` hold the same files with the same bytes."""
    names = [sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file()) for root in (a, b)]
    return names[0] == names[1] and all((a / n).read_bytes() == (b / n).read_bytes() for n in names[0])


def _agreement(old: dict, new: dict) -> list[str]:
    """Which outputs of the two runs agree."""
    same, differ = [], []
    for name in CSVS:
        if name in old or name in new:
            (same if name in old and name in new and old[name].read_bytes() == new[name].read_bytes()
             else differ).append(name)
    report = _masked(old["report.md"].read_text(encoding="utf-8")) == _masked(new["report.md"].read_text(encoding="utf-8"))
    (same if report else differ).append("report.md (but for its times and data path)")
    (same if _same_files(*(files["report.md"].parent / "cohort" for files in (old, new))) else differ).append(
        "every file of the rendered cohort")
    lines = [f"- Outputs identical, old and new: {', '.join(same) or 'none'}."]
    if differ:
        lines.append(f"- Outputs that DIFFER: {', '.join(differ)}.")
    return lines + ["- Figures: redrawn at fixed margins (not compared)."]


def _stage_table(old, new) -> list[str]:
    """Per stage: CPU and wall seconds, old and new, and the new/old ratios."""
    rows = ["| stage | old CPU s | new CPU s | CPU new/old | old wall s | new wall s |", "|---|---|---|---|---|---|"]
    for stage in new.seconds:
        if stage == "wall":
            continue
        nc = new.cpu_seconds[stage]
        if stage not in old.cpu_seconds:        # a stage the old code does not have
            rows.append(f"| {NAMES.get(stage, stage)} | — | {nc:.1f} | — | — | {new.seconds[stage]:.1f} |")
            continue
        oc = old.cpu_seconds[stage]
        rows.append(f"| {NAMES.get(stage, stage)} | {oc:.1f} | {nc:.1f} | {nc / oc:.2f} | "
                    f"{old.seconds[stage]:.1f} | {new.seconds[stage]:.1f} |")
    oc, nc = sum(old.cpu_seconds.values()), sum(new.cpu_seconds.values())
    rows.append(f"| **total** | {oc:.1f} | {nc:.1f} | {nc / oc:.2f} | {old.seconds['wall']:.1f} | "
                f"{new.seconds['wall']:.1f} |")
    return rows


def _new_only(study) -> list[str]:
    rows = ["| stage | wall s | CPU s |", "|---|---|---|"]
    rows += [f"| {NAMES.get(s, s)} | {study.seconds[s]:.1f} | {study.cpu_seconds[s]:.1f} |"
             for s in study.seconds if s != "wall"]
    return rows + [f"| **total** | {study.seconds['wall']:.1f} | {sum(study.cpu_seconds.values()):.1f} |"]


def _direct_fit(study) -> str:
    """The absorptive model fitted directly on the curves' own angles against the study's two-stage fit."""
    from torchskin.fitting import fit
    from torchskin.studies.age import fit_cohort, study_settings

    curves, name = study.curves, "absorptive-exponential"
    t = time.perf_counter()
    options = study.config["fit"]
    fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels, (name,), options)
    two = time.perf_counter() - t
    t = time.perf_counter()
    bounds, fixed = study_settings(name, None, options.fixed)
    fit(name, curves.measurements, normalization="scale", bounds=bounds, fixed=fixed)
    direct = time.perf_counter() - t
    return (f"baseline ({name}, same curves, same process): direct fit {direct:.1f} s, "
            f"study's two-stage fit {two:.1f} s, ratio {direct / two:.1f}×")


def _print_report(study, files) -> None:
    report = files["report.md"].read_text(encoding="utf-8")
    for heading, lists in (("## Fit quality", False), ("## Recovery of the planted parameters", False),
                           ("## What the numbers do and do not", True)):
        print("\n".join(_section(report, heading, lists)))
    fits = study.fits
    print(f"{len(fits.subjects)} subjects × {len(fits.regions)} regions × {len(fits.channels)} channels = "
          f"{fits.results[fits.models[0]].delta_rms.numel()} curves, {len(fits.models)} models; fits per model: "
          + ", ".join(f"{m} {s:.1f} s" for m, s in fits.seconds.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--subjects", type=int, default=48, help="cohort size (default 48, Table 5.1)")
    ap.add_argument("--config", default=None, help="study config (default: the packaged age_study.yaml)")
    ap.add_argument("--old", default=OLD, metavar="REF", help="the git commit whose code runs as the old one "
                                                              "(default: the last before the speed-ups)")
    ap.add_argument("--no-old", action="store_true", help="run this checkout's code only")
    ap.add_argument("--direct-fit", action="store_true", help="also the direct-fit baseline (~1–2 min)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from torchskin.config import load_config, load_packaged_config
    from torchskin.studies.age import check_config

    raw = load_config(args.config) if args.config else load_packaged_config("age_study")
    raw["cohort"] = {**(raw.get("cohort") or {}), "subjects": args.subjects}
    check_config(raw, args.config or "age_study.yaml (packaged)")
    print(f"torch threads: {torch.get_num_threads()}, cpus: {os.cpu_count()}")
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        # a small study first, not timed: the process's first allocations of the render's memory and
        # its lazy imports would otherwise fall on whichever timed run comes first
        _study(None, {**raw, "cohort": {**raw["cohort"], "subjects": 8}}, scratch / "warm_up" / "age_study")
        old = None if args.no_old else _study(old_package(args.old, scratch / "old"), raw,
                                              scratch / "old_run" / "age_study")
        new = _study(None, raw, scratch / "new_run" / "age_study")
        _print_report(*new)
        if old is None:
            print("\n".join(["", "**Stages (this checkout)**", ""] + _new_only(new[0])))
        else:
            print("\n".join(["", f"**Stages, old ({args.old[:10]}) against new, {torch.get_num_threads()} thread(s), "
                                 "same process**", ""] + _stage_table(old[0], new[0]) + [""]))
            print("\n".join(_agreement(old[1], new[1])))
        if args.direct_fit:
            print("\n" + _direct_fit(new[0]))
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_age_study"))
