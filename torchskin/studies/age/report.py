"""The age study's outputs: ``report.md``, ``fits.csv``, ``correlations.csv``, ``classification.csv``
(``recovery.csv`` on a synthetic cohort) and the figures, every file written atomically. The report's
sections are rendered by :mod:`.report_sections` and :mod:`.report_classification`."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from ...figures import age as figures
from ...io import csv_cell, write_csv, write_text
from ...models import MODEL_LABELS
from . import classification, statistics
from .recovery import RecoveryRow
from .report_classification import classification_section, conclusions
from .report_sections import categories, cohort, correlations, fit_quality, recovery
from .study import Study

FIT_COLUMNS = ("subject", "region", "channel", "model", "delta_rms", "status")
RECOVERY_COLUMNS = tuple(f.name for f in fields(RecoveryRow))


def setup(study: Study) -> list[str]:
    """The title and the study's set-up: the data, the normalization, the bounds and held values."""
    fits, cfg = study.fits, study.config
    m = study.curves.measurements
    th = np.degrees(m.theta_i.detach().cpu().numpy())
    settings = study.settings
    bounds = "; ".join(f"{MODEL_LABELS.get(k, k)} " + ", ".join(f"{p} ∈ [{lo:g}, {hi:g}]" for p, (lo, hi) in b.items())
                       for k, (b, _) in settings.items() if b)
    held: dict[str, list[str]] = {}
    for k, (_, f) in settings.items():
        for p, v in f.items():
            held.setdefault(f"{p} = {csv_cell(v)}", []).append(MODEL_LABELS.get(k, k))
    fixed = "; ".join(f"{pv} ({', '.join(ms)})" for pv, ms in held.items()) or "nothing"
    return ["# Age study (thesis chapter 5)", "",
            f"Data: `{study.origin.source}` — {len(fits.subjects)} subjects × {len(fits.regions)} regions "
            f"({', '.join(fits.regions)}) × {len(fits.channels)} channels; {m.num_angles} points per curve, "
            f"θ {th.min():.0f}–{th.max():.0f}°.", "",
            f"Set-up (thesis §5.2; torchskin docs, Conventions › Faces and age): `scale` normalization (the thesis's k_model: one free positive scale "
            f"per curve, solved in closed form and not bounded to [0, 1], which only means something for "
            f"calibrated data); s = s′ ({'tied' if cfg['fit'].tie_slopes else 'free'}); {bounds}; fixed "
            f"{fixed}; torchskin `{cfg['fit'].method}` (a coarse grid, then bounded "
            "Levenberg–Marquardt), every model in one batched fit over all curves.", ""]


def report(study: Study) -> str:
    """The Markdown report."""
    parts = setup(study) + cohort(study) + ["![ages](age_histogram.png)", ""]
    if study.origin.face is not None:
        parts += ["![regions](regions.png)", ""]
    parts += fit_quality(study) + ["![one subject](subject_fits.png)", ""]
    parts += recovery(study) + correlations(study) + categories(study) + classification_section(study)
    parts += conclusions(study)
    if study.seconds:
        parts += ["## Time", "", " · ".join(f"{k} {v:.1f} s" for k, v in study.seconds.items())
                  + f" · total {sum(study.seconds.values()):.1f} s", ""]
    return "\n".join(parts)


def write_outputs(study: Study, out) -> dict[str, Path]:
    """Write every output of ``study`` into folder ``out``; returns ``{name: path}``."""
    out = Path(out)
    fits = study.fits
    files = {}
    names = []
    for res in fits.results.values():
        names += [n for n in res.params if n not in names]
    fit_cols = list(FIT_COLUMNS) + [c for n in names for c in (n, f"{n}_stderr")]
    files["fits.csv"] = write_csv(out / "fits.csv", fits.records(), fit_cols, cell=csv_cell)
    files["correlations.csv"] = write_csv(out / "correlations.csv", study.correlations.records(), statistics.COLUMNS,
                                          cell=csv_cell)
    files["classification.csv"] = write_csv(out / "classification.csv", study.classification.records(),
                                           classification.COLUMNS, cell=csv_cell)
    if study.recovery is not None:
        files["recovery.csv"] = write_csv(out / "recovery.csv", study.recovery.records(), RECOVERY_COLUMNS, cell=csv_cell)
    files["age_histogram.png"] = figures.age_histogram(study.ages, study.covariates.get("gender"),
                                                       out / "age_histogram.png")
    files["delta_rms_histogram.png"] = figures.delta_rms_histogram(fits, out / "delta_rms_histogram.png")
    s = study.subject
    m = study.curves.measurements
    theta = np.degrees(torch.broadcast_to(m.theta_i, m.radiance.shape).detach().cpu().numpy())
    files["subject_fits.png"] = figures.subject_fits(fits, theta, s, out / "subject_fits.png", _subject_title(study, s))
    settings = study.settings
    for m in fits.models:
        if fits.fitted_parameters(m):
            files[f"parameters_age_{m}.png"] = figures.parameter_age(fits, study.ages, m, out / f"parameters_age_{m}.png",
                                                                     held=settings[m][1])
    if study.origin.face is not None:
        image, labels, who = study.origin.face
        files["regions.png"] = figures.regions_on_face(image, labels, fits.regions, out / "regions.png",
                                                       f"regions of {who}")
    files["report.md"] = write_text(out / "report.md", report(study))
    return files


def _subject_title(study: Study, s: int) -> str:
    cov = study.covariates
    extra = ", ".join(f"{k} {cov[k][s]}" for k in ("gender", "skin_type", "cosmetics") if k in cov)
    return f"subject {study.fits.subjects[s]} (age {study.ages[s]:.0f}{', ' + extra if extra else ''}): " \
           "normalized data (dots) and fits (lines)"
