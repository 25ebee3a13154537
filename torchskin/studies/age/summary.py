"""The age study's conclusion in a few lines, for the terminal after a run."""
from __future__ import annotations

import numpy as np

from ...models import MODEL_LABELS, study_policy
from .statistics import SIGNIFICANCE
from .study import Study


def _label(model: str) -> str:
    return MODEL_LABELS.get(model, model)


def _slopes(study: Study) -> str:
    """Which models' roughness correlates with age (all samples, per channel), with r and p."""
    found, total = [], 0
    for m in study.fits.models:
        p = study_policy(m).roughness
        rows = [r for r in study.correlations if r.model == m and r.parameter == p and r.category == "all"]
        total += bool(rows)
        sig = [r for r in rows if np.isfinite(r.p) and r.p < SIGNIFICANCE]
        if sig:
            best = min(sig, key=lambda r: r.p)
            found.append(f"{_label(m)} {p} {best.channel} r = {best.r:+.2f} (p = {best.p:.2g})")
    if not found:
        return f"roughness–age: no model's roughness correlates with age at p < {SIGNIFICANCE} ({total} models)"
    return f"roughness–age (p < {SIGNIFICANCE}, best channel): " + "; ".join(found)


def _honest(study: Study) -> str:
    honest = study.classification.select("honest", metric="balanced_accuracy")
    good = [x for x in honest if x.p_permutation < SIGNIFICANCE]
    text = f"honest classification: {len(good)} of {len(honest)} model × age-pair tasks beat their permutation null"
    if good:
        best = sorted(good, key=lambda x: -x.value)[:3]
        text += " (" + ", ".join(f"{_label(x.model)} {x.task} {x.value:.2f}, p = {x.p_permutation:.3f}"
                                 for x in best) + (" …" if len(good) > 3 else "") + ")"
    return text


def _recovery(study: Study) -> str | None:
    """The planted parameters' median errors, the share of planted values the fits' 95 % intervals and
    ±1.96 stderr hold, and the finding: each within its stated uncertainty, or which is not."""
    if study.recovery is None:
        return None
    rows = study.recovery.rows
    errors = ", ".join(f"{r.parameter} {100 * r.median_relative_error:.1f} %" if r.tolerance_kind == "relative"
                       else f"{r.parameter} {r.median_absolute_error:.3f}" for r in rows)
    text = f"recovery of the planted {_label(study.recovery.model)} parameters: median error {errors}"
    intervals = all(np.isfinite(r.interval_coverage) for r in rows)
    if intervals:
        text += (f"; their 95 % intervals hold {_shares([r.interval_coverage for r in rows])} of the planted values "
                 f"(±1.96 Gauss–Newton stderr: {_shares([r.stderr_coverage for r in rows])})")
    fails = [r.parameter for r in rows if r.passed is False]
    unident = [r.parameter for r in rows if r.passed is None]
    bound = "stated uncertainty" if intervals else "tolerance"
    if fails:
        verdict = f"FAIL: {' and '.join(fails)} outside {'their' if len(fails) > 1 else 'its'} {bound}"
    elif len(unident) < len(rows):
        verdict = f"each within its {bound}"
    else:
        verdict = "none identifiable"
    if unident and len(unident) < len(rows):
        verdict += f"; {' and '.join(unident)} not identifiable"
    return f"{text} — {verdict}"


def _shares(shares: list[float]) -> str:
    return ", ".join(f"{100 * v:.0f} %" for v in shares)


def terminal_summary(study: Study, files: dict) -> str:
    """3–6 lines: the data, the roughness–age correlations, the honest classification, the
    recovery check on a synthetic cohort, and where the report is."""
    fits = study.fits
    lines = [f"age study: {len(fits.subjects)} subjects × {len(fits.regions)} regions × {len(fits.channels)} "
             f"channels, {len(fits.models)} models, {sum(study.seconds.values()):.0f} s"
             + (f"; {len(study.origin.skipped)} skipped (listed in the report)" if study.origin.skipped else ""),
             _slopes(study), _honest(study), _recovery(study),
             f"report: {files['report.md']} (tables, figures and CSVs beside it)"]
    return "\n".join(line for line in lines if line)
