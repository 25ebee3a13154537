"""The age study's conclusion in a few lines, for the terminal after a run."""
from __future__ import annotations

import numpy as np

from ...models import MODEL_LABELS, build_model
from .pipeline import Study
from .statistics import SIGNIFICANCE


def _label(model: str) -> str:
    return MODEL_LABELS.get(model, model)


def _slopes(study: Study) -> str:
    """Which models' roughness correlates with age (all samples, per channel), with r and p."""
    found, total = [], 0
    for m in study.fits.models:
        p = build_model(m).roughness_parameter
        rows = [r for r in study.correlations if r["model"] == m and r["parameter"] == p and r["category"] == "all"]
        total += bool(rows)
        sig = [r for r in rows if np.isfinite(r["p"]) and r["p"] < SIGNIFICANCE]
        if sig:
            best = min(sig, key=lambda r: r["p"])
            found.append(f"{_label(m)} {p} {best['channel']} r = {best['r']:+.2f} (p = {best['p']:.2g})")
    if not found:
        return f"roughness–age: no model's roughness correlates with age at p < {SIGNIFICANCE} ({total} models)"
    return f"roughness–age (p < {SIGNIFICANCE}, best channel): " + "; ".join(found)


def _honest(study: Study) -> str:
    honest = [x for x in study.classification if x["protocol"] == "honest" and x["metric"] == "balanced_accuracy"]
    good = [x for x in honest if x["p_permutation"] != "" and x["p_permutation"] < SIGNIFICANCE]
    text = f"honest classification: {len(good)} of {len(honest)} model × age-pair tasks beat their permutation null"
    if good:
        best = sorted(good, key=lambda x: -x["value"])[:3]
        text += " (" + ", ".join(f"{_label(x['model'])} {x['task']} {x['value']:.2f}, p = {x['p_permutation']:.3f}"
                                 for x in best) + (" …" if len(good) > 3 else "") + ")"
    return text


def _recovery(study: Study) -> str | None:
    if not study.recovery:
        return None
    planted = study.planted_model
    cells = []
    for r in study.recovery:
        verdict = "not identifiable" if r["passed"] is None else ("pass" if r["passed"] else "FAIL")
        error = (f"{100 * r['median_relative_error']:.1f} %" if r["tolerance_kind"] == "relative"
                 else f"{r['median_absolute_error']:.3f}")
        cells.append(f"{r['parameter']} {error} {verdict}")
    return f"recovery of the planted {_label(planted)} parameters (median error): " + ", ".join(cells)


def terminal_summary(study: Study, files: dict) -> str:
    """3–6 lines: the data, the roughness–age correlations, the honest classification, the
    recovery check on a synthetic cohort, and where the report is."""
    fits = study.fits
    lines = [f"age study: {len(fits.subjects)} subjects × {len(fits.regions)} regions × {len(fits.channels)} "
             f"channels, {len(fits.models)} models, {sum(study.seconds.values()):.0f} s"
             + (f"; {len(study.skipped)} skipped (listed in the report)" if study.skipped else ""),
             _slopes(study), _honest(study), _recovery(study),
             f"report: {files['report.md']} (tables, figures and CSVs beside it)"]
    return "\n".join(line for line in lines if line)
