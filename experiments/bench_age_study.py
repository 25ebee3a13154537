"""Where the time of ``torchskin age-study`` goes, on the default 48-subject synthetic cohort.

Runs the whole study (render → load → curves → fits → statistics → classification → report) and
prints its report's fit-quality and recovery tables and its conclusions, then each stage's seconds
and share, each model's fit time and the thread count. Baseline, in the same process: the absorptive model fitted directly on the curves' own
angles (one ``fit`` call, its grid on every curve's angles) against the study's two-stage fit.

    PYTHONPATH=$PWD python experiments/bench_age_study.py [--threads 2] [--subjects 48] [--no-baseline]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import torch  # noqa: E402

from torchskin.config import load_config  # noqa: E402
from torchskin.fitting import fit  # noqa: E402
from torchskin.studies.age import fit_cohort, study_config, study_settings  # noqa: E402
from torchskin.studies.age.workflow import age_study  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _section(report: str, heading: str, lists: bool) -> list[str]:
    """One section of ``report.md``: its title in bold, its tables and, with ``lists``, its lists."""
    body = next(part for part in report.split("\n## ") if ("## " + part).startswith(heading)).splitlines()
    keep = [line for line in body[1:] if line.startswith("|") or (lists and line.startswith(("- ", "  - ")))]
    return [f"**{body[0].strip()}**", ""] + keep + [""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--subjects", type=int, default=48, help="cohort size (default 48, Table 5.1)")
    ap.add_argument("--config", default=str(REPO / "configs" / "age_study.yaml"), help="study config")
    ap.add_argument("--out", default=None,
                    help="output folder (default: a temporary one, removed after; a folder holding the same "
                         "cohort would skip the render being timed)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the direct-fit baseline (~1–2 min)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = study_config(load_config(args.config), args.config)
    cfg["cohort"]["subjects"] = args.subjects
    print(f"torch threads: {torch.get_num_threads()}, cpus: {os.cpu_count()}")
    with tempfile.TemporaryDirectory() as scratch:
        return _run(cfg, args, Path(args.out or Path(scratch) / "age_study"))


def _run(cfg: dict, args, out: Path) -> int:
    t = time.perf_counter()
    study, files = age_study(cfg, None, out)
    wall = time.perf_counter() - t
    report = files["report.md"].read_text(encoding="utf-8")
    for heading, lists in (("## Fit quality", False), ("## Recovery of the planted parameters", False),
                           ("## What the numbers do and do not", True)):
        print("\n".join(_section(report, heading, lists)))
    total = sum(study.seconds.values())
    print(f"\n{len(study.fits.subjects)} subjects × {len(study.fits.regions)} regions × "
          f"{len(study.fits.channels)} channels = {study.fits.results[study.fits.models[0]].delta_rms.numel()} curves, "
          f"{len(study.fits.models)} models")
    # wall time includes whatever else runs on the cores: CPU time is this process's own work
    cpu_total = sum(study.cpu_seconds.values())
    print(f"{'stage':16s} {'wall s':>8s} {'share':>6s} {'CPU s':>8s} {'share':>6s}")
    names = {"cohort": "render (cohort)"}
    for stage, s in study.seconds.items():
        c = study.cpu_seconds.get(stage, float("nan"))
        print(f"{names.get(stage, stage):16s} {s:8.1f} {100 * s / total:5.0f} % {c:8.1f} {100 * c / cpu_total:5.0f} %")
    print(f"{'total':16s} {total:8.1f}        {cpu_total:8.1f}   (wall {wall:.1f} s)")
    print("\nfits per model:")
    for m, s in study.fits.seconds.items():
        print(f"  {m:24s} {s:6.1f} s")
    if not args.no_baseline:
        curves = study.curves
        name = "absorptive-exponential"
        t = time.perf_counter()
        fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels, (name,),
                   fixed=cfg["fit"]["fixed"])
        two = time.perf_counter() - t
        t = time.perf_counter()
        bounds, fixed = study_settings(name, None, cfg["fit"]["fixed"])
        fit(name, curves.measurements, normalization="scale", bounds=bounds, fixed=fixed)
        direct = time.perf_counter() - t
        print(f"\nbaseline ({name}, same curves, same process): direct fit {direct:.1f} s, "
              f"study's two-stage fit {two:.1f} s, ratio {direct / two:.1f}×")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_age_study"))
