"""The age study's report sections on age classification (Tables 5.9–5.15 and the honest protocol)
and its conclusions: each a function of the study returning its lines."""
from __future__ import annotations

import math

import numpy as np

from ...io import markdown_table
from ...models import MODEL_LABELS
from ..thesis import age_tables as thesis_tables
from . import classification
from .report_format import roughness
from .statistics import SIGNIFICANCE
from .study import Study


def classification_section(study: Study) -> list[str]:
    """The age-classification section: the thesis's protocol, the honest one and the age regression."""
    return ["## Age classification", ""] + thesis_protocol(study) + honest_protocol(study) + age_regression(study)


def thesis_protocol(study: Study) -> list[str]:
    """(a) The thesis's protocol: accuracy per model × feature × channel beside the majority guess."""
    rows, fits = study.classification, study.fits
    ch = fits.channels
    o = study.config["classification"]
    out = ["### (a) The thesis's protocol (Tables 5.9–5.15), reproduced as it was done", "",
           f"Samples are (subject, region) curves; each age-group pair ({', '.join(classification.task_name(p) for p in o['pairs'])}) "
           f"is split at random into {100 * (1 - o['test_size']):.0f} % training and {100 * o['test_size']:.0f} % test curves "
           f"(regions of one subject on both sides), a linear SVM on one parameter of one channel, plain accuracy; "
           f"the mean over the pairs and {o['repeats']} seeded splits. The majority-class guess is scored on the same test sets.", ""]
    body, gaps = [], []
    for m in fits.models:
        for p in fits.fitted_parameters(m):
            cells, base = [], []
            for c in ch:
                r = rows.thesis(m, f"{p}:{c}")
                cells.append(f"{100 * r.value:.1f}" if r else "–")
                if r:
                    base.append(r.baseline)
                    gaps.append(r.value - r.baseline)
            if not base:
                continue
            th = thesis_tables.TABLE_5_9_TO_5_15.get((m, p))
            body.append([MODEL_LABELS.get(m, m), p, *cells, f"{100 * np.mean(base):.1f}",
                         " / ".join(f"{v:.1f}" for v in th) if th else "–"])
    out += [markdown_table(["model", "feature", *[f"{c} acc. %" for c in ch], "majority guess %",
                            "thesis R / G / B %"], body),
            "", "– : no value (no thesis number, or too few curves of the pair for a split).", ""]
    if gaps:
        out += [f"Over these {len(gaps)} cells the SVM beats the majority-class guess by "
                f"{100 * np.mean(gaps):+.1f} points on average (median {100 * np.median(gaps):+.1f}); "
                f"{sum(g <= 0 for g in gaps)} cells do not beat it at all.", ""]
    return out


def honest_protocol(study: Study) -> list[str]:
    """(b) The honest protocol: balanced accuracy per model × age-group pair, with its permutation p."""
    rows, fits = study.classification, study.fits
    o = study.config["classification"]
    out = ["### (b) The honest protocol", "",
            f"Every region of a subject on one side (`StratifiedGroupKFold`, up to {o['folds']} folds, fewer when a "
            "class has fewer subjects), balanced class weights, balanced accuracy (mean ± sd over folds) beside the "
            "majority-class baseline, and a permutation p-value that shuffles age groups **between subjects** "
            f"(up to {o['permutations']} permutations, stopping after {o['stop_after']} null scores reach the observed one). "
            "Features: the configured parameters (" + ", ".join(o["parameters"]) + ") that the data identify "
            "(median fit stderr below the spread across the cohort), of "
            + ("all regions" if not o["regions"] else ", ".join(o["regions"])) + ", "
            + ("all channels" if not o["channels"] else ", ".join(o["channels"])) + ":", ""]
    out += features(study) + [""]
    body = []
    for m in fits.models:
        for pair in o["pairs"]:
            t = classification.task_name(pair)
            bal, sd, acc = (rows.honest(m, t, metric) for metric in ("balanced_accuracy", "balanced_accuracy_std",
                                                                      "accuracy"))
            if bal is None:
                continue
            p = bal.p_permutation
            body.append([MODEL_LABELS.get(m, m), t, f"{bal.value:.3f} ± {sd.value:.3f}", f"{bal.baseline:.3f}",
                         f"{acc.value:.3f}", f"{acc.baseline:.3f}",
                         f"**{p:.3f}**" if p < SIGNIFICANCE else f"{p:.3f}"])
    out += [markdown_table(["model", "task", "balanced acc.", "majority (balanced)", "accuracy", "majority accuracy",
                            "p (permutation)"], body), ""]
    return out


def age_regression(study: Study) -> list[str]:
    """The age regression's MAE per model beside predicting the mean age (nothing when none ran)."""
    rows, fits = study.classification, study.fits
    out, body = [], []
    for m in fits.models:
        svr, ridge = rows.honest(m, "age_regression", "mae_svr"), rows.honest(m, "age_regression", "mae_ridge")
        if svr is not None:
            body.append([MODEL_LABELS.get(m, m), f"{svr.value:.2f}", f"{ridge.value:.2f}", f"{svr.baseline:.2f}"])
    if body:
        out += ["Age regression, leave one subject out (MAE in years over curves):", "",
                markdown_table(["model", "SVR", "ridge", "predict the mean age"], body), ""]
    return out


def features(study: Study) -> list[str]:
    """One line per model: the honest protocol's features and the parameters left out, with why."""
    lines = []
    for m, f in study.classification.features.items():
        chosen, excluded = f.chosen, f.excluded
        if chosen:
            head = ", ".join(chosen)
        elif excluded:
            head = "none (not classified)"
        else:
            head = (f"none (not classified): none of the classification parameters "
                    f"({', '.join(study.config['classification']['parameters'])}) is among its fitted ones "
                    f"({', '.join(study.fits.fitted_parameters(m))})")
        lines.append(f"- {MODEL_LABELS.get(m, m)}: {head}" + (f"; left out: {'; '.join(excluded)}" if excluded else ""))
    return lines


def conclusions(study: Study) -> list[str]:
    """What the numbers do and do not support: one bullet per finding."""
    out = ["## What the numbers do and do not support", ""]
    out += fit_conclusions(study) + correlation_conclusions(study) + recovery_conclusion(study)
    out += classification_conclusions(study)
    out += ["- **Not supported by any of this:** that a parameter changes *because* a person ages (the cohort is "
            "cross-sectional: different people at different ages), or that the curve-level p-values are exact (the "
            "four regions of a subject are not independent samples, so they overstate the evidence; the "
            "subject-level figures above and the grouped protocol do not).", ""]
    return out


def fit_conclusions(study: Study) -> list[str]:
    """The best-fitting model, and the parameters pinned at a bound in most fits."""
    fits, out = study.fits, []
    med = {m: v for m, v in fits.median_delta_rms().items() if math.isfinite(v)}
    if not med:
        return ["- **Fit quality.** No model fitted any curve with status ok; the fit-quality table says why."]
    best = min(med, key=med.get)
    out.append(f"- **Fit quality.** {MODEL_LABELS.get(best, best)} fits these curves best (median Δ_RMS {med[best]:.3f}); "
               "the ranking is in the fit-quality table. A better fit says the model can describe the curve, not "
               "that its parameters mean what their names say.")
    pinned = [(m, p, float(res.at_bound[p].double().mean())) for m, res in fits.results.items() for p in res.free
              if float(res.at_bound[p].double().mean()) >= 0.9]
    if pinned:
        out.append("- **Parameters at a bound.** " + "; ".join(f"{MODEL_LABELS.get(m, m)} {p} in {100 * f:.0f} % of the fits"
                                                             for m, p, f in pinned)
                   + ". A parameter pinned at its bound carries no information about age (it is left out of the "
                   "classification); Oren–Nayar's σ at 0 is its Lambert limit: curves that fall faster than "
                   "cos θ, which roughness in that model can only flatten.")
    return out


def correlation_conclusions(study: Study) -> list[str]:
    """How many roughness and other parameter–age correlations are significant, and per subject."""
    fits, rows, out = study.fits, study.correlations, []
    rough_of = {m: roughness(m) for m in fits.models}
    rough = [r for r in rows if r.category == "all" and r.parameter == rough_of.get(r.model)]
    sig = [r for r in rough if np.isfinite(r.p) and r.p < SIGNIFICANCE]
    pos = [r for r in sig if r.r > 0]
    out.append(f"- **Roughness and age.** {len(sig)} of {len(rough)} model × channel roughness correlations have "
               f"p < {SIGNIFICANCE} ({len(pos)} of them positive, as the thesis found).")
    for m, c in rows.subjects.items():
        out.append(f"  - {MODEL_LABELS.get(m, m)}: averaging each subject's regions and channels first "
                   f"(n = {c.n} subjects, the honest sample size) gives r = {c.r:+.3f}, p = {c.p:.2g}.")
    others = [r for r in rows if r.category == "all" and r.parameter != rough_of.get(r.model)]
    osig = [r for r in others if np.isfinite(r.p) and r.p < SIGNIFICANCE]
    if others:
        out.append(f"- **Other parameters.** {len(osig)} of {len(others)} correlations of β, a and the rest with "
                   f"age have p < {SIGNIFICANCE}.")
    return out


def recovery_conclusion(study: Study) -> list[str]:
    """Whether the fit recovers a synthetic cohort's planted parameters (nothing for measured data)."""
    out = []
    if study.recovery is not None:
        planted = study.recovery.model
        fails = [r.parameter for r in study.recovery.rows if r.passed is False]
        unident = [r.parameter for r in study.recovery.rows if r.passed is None]
        out.append(f"- **Known answer.** On this synthetic cohort the fit of {MODEL_LABELS.get(planted, planted)} recovers "
                   + ("every identifiable planted parameter within its stated uncertainty" if not fails else
                      f"the planted parameters except {' and '.join(fails)}, which the curves tell apart across "
                      "the cohort but not to within their stated uncertainty (‡ in the correlation tables: their r "
                      "carries the fit's bias)")
                   + (f"; {' and '.join(unident)} are not identifiable from these curves" if unident else "")
                   + ". A planted age effect the fit recovers tests the pipeline, not skin.")
    return out


def classification_conclusions(study: Study) -> list[str]:
    """The two classification protocols and the age regression against their baselines."""
    cls, out = study.classification, []
    thesis = cls.select("thesis", task="mean")
    if thesis:
        gap = np.mean([x.value - x.baseline for x in thesis])
        out.append(f"- **The thesis's classification protocol** scores {100 * np.mean([x.value for x in thesis]):.1f} % "
                   f"mean accuracy, against {100 * np.mean([x.baseline for x in thesis]):.1f} % for always guessing "
                   f"the larger group ({100 * gap:+.1f} points). Plain accuracy under class imbalance, with regions "
                   "of one subject on both sides of the split, says little on its own.")
    honest = cls.select("honest", metric="balanced_accuracy")
    if honest:
        good = [x for x in honest if x.p_permutation < SIGNIFICANCE]
        out.append(f"- **The honest protocol.** {len(good)} of {len(honest)} model × age-pair tasks beat their "
                   f"permutation null at p < {SIGNIFICANCE} with subjects kept apart"
                   + (": " + ", ".join(f"{MODEL_LABELS.get(x.model, x.model)} {x.task} "
                                       f"({x.value:.2f}, p = {x.p_permutation:.3f})" for x in good[:8])
                      + (" …" if len(good) > 8 else "") if good else "")
                   + f". With {len(honest)} tasks about {SIGNIFICANCE * len(honest):.1f} would pass by chance alone.")
    reg = cls.select("honest", task="age_regression")
    if reg:
        b = min(reg, key=lambda x: x.value)
        out.append(f"- **Age regression.** The best is {MODEL_LABELS.get(b.model, b.model)} {b.metric[4:]} with MAE "
                   f"{b.value:.1f} years against {b.baseline:.1f} for predicting the mean age.")
    return out
