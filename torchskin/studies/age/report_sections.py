"""The age study's report sections on the cohort, the fits, the recovery of planted parameters and
the parameter–age correlations (Tables 5.1–5.8): each a function of the study returning its lines."""
from __future__ import annotations

import math

import numpy as np

from ...faces.age_groups import AGE_GROUPS, age_group
from ...io import markdown_table
from ...models import MODEL_LABELS
from ...protocol import AGE_GROUP_EDGES, AGE_LABELS, AGE_RANGES
from ..thesis import age_tables as thesis_tables
from . import statistics
from .recovery import MIN_COVERAGE
from .report_format import LEGEND, NOT_RECOVERED, marked, r_cell, roughness
from .statistics import SIGNIFICANCE
from .study import Study


def cohort(study: Study) -> list[str]:
    """The cohort (Table 5.1): subjects per gender and age group, skin type and cosmetics, saturation, skips."""
    cov, ages = study.covariates, study.ages
    genders = [str(g) for g in cov.get("gender", ["?"] * len(ages))]
    out = ["## Cohort (Table 5.1)", "", age_group_table(ages, genders), ""]
    if {"skin_type", "cosmetics"} <= set(cov):
        out += [skin_table(genders, [str(s) for s in cov["skin_type"]], [str(c) for c in cov["cosmetics"]]), ""]
    out += [f"{len(ages)} subjects, ages {ages.min():.0f}–{ages.max():.0f} (median {np.median(ages):.0f}). "
            f"Age groups: {_group_rule()}.", ""]
    saturated = study.curves.saturated
    if sum(saturated.values()):
        worst = max(saturated, key=saturated.get)
        out += [f"Saturated pixels (at the file's maximum in a flash channel), left out of the curves: "
                f"{sum(saturated.values())} in {sum(v > 0 for v in saturated.values())} of {len(saturated)} subjects "
                f"(most: {worst}, {saturated[worst]}).", ""]
    if study.origin.skipped:
        out += ["Skipped (reported, not fatal):", ""] + [f"- {s}" for s in study.origin.skipped] + [""]
    return out


def age_group_table(ages: np.ndarray, genders: list[str]) -> str:
    """Subjects per gender and age group (``ages``, ``genders``: one per subject), beside Table 5.1's."""
    groups = age_group(ages)
    body = []
    for g in sorted(set(genders)):
        counts = [int(np.sum((groups == a) & (np.asarray(genders) == g))) for a in AGE_GROUPS]
        thesis = thesis_tables.TABLE_5_1_AGES.get(g)
        body.append([g, *counts, sum(counts), " / ".join(map(str, thesis)) if thesis else "–"])
    return markdown_table(["gender", *AGE_LABELS, "total", "thesis (Table 5.1)"], body)


def _group_rule() -> str:
    """Which ages make each group: "< 30 → 20, 30–39 → 30, …, ≥ 50 → 50"."""
    middle = [f"{lo}–{hi} → {g}" for (lo, hi), g in zip(AGE_RANGES[1:-1], AGE_GROUPS[1:-1])]
    return ", ".join([f"< {AGE_GROUP_EDGES[0]} → {AGE_GROUPS[0]}", *middle,
                      f"≥ {AGE_RANGES[-1][0]} → {AGE_GROUPS[-1]}"])


def skin_table(genders: list[str], skins: list[str], cosmetics: list[str]) -> str:
    """Subjects per skin type, gender and cosmetics (one value of each per subject)."""
    body = []
    for s in sorted(set(skins)):
        cells = [sum(1 for i in range(len(skins)) if skins[i] == s and genders[i] == g and cosmetics[i] == c)
                 for g in ("M", "F") for c in ("no", "yes")]
        body.append([s, *cells, sum(cells)])
    return markdown_table(["skin type", "M", "M with cream", "F", "F with make-up/cream", "total"], body)


def fit_quality(study: Study) -> list[str]:
    """Fit quality (Fig 5.2): curves fitted, Δ_RMS, RMSE, χ²/ν, parameters at a bound and fit time per model."""
    fits = study.fits
    body, medians = [], fits.median_delta_rms()
    for m, res in fits.results.items():
        ok = res.status == "ok"
        d = res.delta_rms.detach().cpu().double().numpy()[ok]
        rm = res.rmse.detach().cpu().double().numpy()[ok]
        chi = res.chi2_dof.detach().cpu().double().numpy()[ok]
        bound = ", ".join(f"{p} {100 * float(res.at_bound[p].double().mean()):.0f} %" for p in res.free) or "–"
        body.append([MODEL_LABELS.get(m, m), f"{int(ok.sum())}/{ok.size}", f"{medians[m]:.4f}", f"{np.mean(d):.4f}",
                     f"{np.median(rm):.5f}", f"{np.median(chi):.3g}", bound, f"{fits.seconds.get(m, 0):.1f} s"])
    order = sorted((m for m in medians if math.isfinite(medians[m])), key=lambda k: medians[k])
    out = ["## Fit quality (Fig 5.2)", "",
           markdown_table(["model", "curves ok", "median Δ_RMS", "mean Δ_RMS", "median RMSE", "median χ²/ν",
                   "at a bound", "fit time"], body), "",
           "Δ_RMS is eq 3.16 **as printed** (100/K outside the root); RMSE is the ordinary root-mean-square "
           "error of the same normalized residuals. Ranking by median Δ_RMS: "
           + " < ".join(MODEL_LABELS.get(m, m) for m in order) + ". The thesis (§5.4): New Exp lowest, then New Gauss; "
           "BSSRDF highest, then Oren–Nayar.", "", "![Δ_RMS histogram](delta_rms_histogram.png)", ""]
    notes = sorted({n for r in fits.results.values() for n in r.notes})
    if notes:
        out += ["Notes from the fits:", ""] + [f"- {n}" for n in notes] + [""]
    return out


def recovery(study: Study) -> list[str]:
    """The recovery of a synthetic cohort's planted parameters (nothing for measured data)."""
    if study.recovery is None:
        return []
    planted, rows = study.recovery.model, study.recovery.rows
    intervals = all(np.isfinite(r.interval_coverage) for r in rows)
    body = []
    for r in rows:
        verdict = "not identifiable" if r.passed is None else ("pass" if r.passed else "FAIL")
        if intervals:
            criterion = [f"{100 * r.interval_coverage:.0f} %", f"{r.error_over_interval:.2f}"]
        else:
            criterion = [f"{100 * r.tolerance:.0f} % relative" if r.tolerance_kind == "relative"
                         else f"{r.tolerance:.2f} absolute"]
        body.append([r.parameter, r.n, f"{100 * r.median_relative_error:.2f} %",
                     f"{r.median_absolute_error:.4f}", f"{r.median_stderr:.4f}", f"{r.spread:.4f}",
                     f"{r.error_over_stderr:.2f}", f"{100 * r.stderr_coverage:.0f} %", *criterion, verdict])
    judged = (["in 95 % profile intervals", "median |error| / (half-width / 1.96)"] if intervals else ["tolerance"])
    rule = (f"passes when its 95 % profile-likelihood intervals hold at least {100 * MIN_COVERAGE:.0f} % of the "
            "planted values (a stated uncertainty at most 1.5× too small)" if intervals else "is held to its tolerance")
    out = ["## Recovery of the planted parameters", "",
           f"The synthetic cohort's `truth.csv` planted `{planted}` parameters per subject × region × channel; "
           "the same model's fit is compared with them. A parameter the data identify (by the rule that chooses "
           f"the classification features: its median fit stderr is below its spread across the cohort) {rule}. "
           "For a calibrated Gaussian error the median |error| / stderr is 0.67 and 95 % of the planted values "
           "lie within ±1.96 stderr; the Gauss–Newton stderr comes from the loss's curvature at the optimum, "
           "which understates the error where the valleys of β and a bend or come twice.", "",
           markdown_table(["parameter", "curves", "median rel. error", "median abs. error", "median fit stderr", "spread",
                   "median |error| / stderr", "within ±1.96 stderr", *judged, "verdict"], body), ""]
    truth_r = study.recovery.planted_r
    if truth_r is not None:
        out += ["Slope–age correlation planted (truth) and recovered (fit) over the same curves, per channel: "
                + "; ".join(f"{c}: {a:+.3f} → {b:+.3f}" for c, (a, b) in truth_r.channels.items())
                + f"; per subject (its regions and channels averaged): {truth_r.subject[0]:+.3f} → "
                  f"{truth_r.subject[1]:+.3f}.", ""]
    return out


def planted_effects(study: Study) -> list[str]:
    """A line naming the age effects a synthetic cohort planted (none for measured data)."""
    dataset = study.origin.dataset
    planted = (dataset.meta.get("synthetic") if dataset is not None else None) or {}
    if not planted:
        return []
    effects = {k: v for k, v in (planted.get("age_effect") or {}).items() if v}
    what = ", ".join(f"{k} ({v:+g} per decade)" for k, v in effects.items()) or "no parameter"
    return [f"The cohort is synthetic (`{planted.get('model')}`): it planted an age effect on {what} only, so a "
            "significant r of any other parameter is a trade-off with it in the fit, not a finding.", ""]


def correlations(study: Study) -> list[str]:
    """Parameter–age correlation over all samples (Tables 5.2–5.4), ours beside the thesis's."""
    rows, fits = study.correlations, study.fits
    ch = fits.channels
    n_all = thesis_tables.SAMPLES["all"]
    body, agree, cells = [], 0, 0
    for m in fits.models:
        for p in fits.fitted_parameters(m):
            ours = [rows.get(m, p, c) for c in ch]
            th = thesis_tables.TABLE_5_2_TO_5_4.get((m, p))
            cells_ours = [r_cell(o.r, o.p) if o else "–" for o in ours]
            n = ours[0].n if ours[0] else 0
            if th and tuple(ch) == ("R", "G", "B"):
                th_p = [statistics.p_from_r(r, n_all) for r in th]
                cells_th = [r_cell(r, q) for r, q in zip(th, th_p)]
                for o, q in zip(ours, th_p):
                    if o and np.isfinite(o.p):
                        cells += 1
                        agree += (o.p < SIGNIFICANCE) == (q < SIGNIFICANCE)
            else:
                cells_th = ["–"] * len(ch)
            body.append([MODEL_LABELS.get(m, m), marked(study, m, p), n, *cells_ours, *cells_th])
    out = ["## Parameter–age correlation, all samples (Tables 5.2–5.4)", "",
           f"Pearson r over (subject, region) curves per channel, two-tailed p; **bold**\\* marks p < {SIGNIFICANCE}. The "
           f"thesis prints r only: its p here is read off r with n = {n_all} (48 subjects × 4 regions).", "",
           markdown_table(["model", "parameter", "n", *[f"{c} (ours)" for c in ch], *[f"{c} (thesis)" for c in ch]], body),
           "", LEGEND, ""]
    if any("‡" in row[1] for row in body):
        out += [NOT_RECOVERED, ""]
    out += planted_effects(study)
    if cells:
        out += [f"Significance pattern (p < {SIGNIFICANCE} or not) agrees with the thesis's in **{agree} of {cells}** cells.",
                ""]
    out += [f"![{MODEL_LABELS.get(m, m)}](parameters_age_{m}.png)" for m in fits.models if fits.fitted_parameters(m)]
    out += [""]
    return out


def categories(study: Study) -> list[str]:
    """Roughness–age correlation by category (Tables 5.5–5.8), and by the categories the thesis did not tabulate."""
    out = ["## Roughness–age correlation by category (Tables 5.5–5.8)", ""]
    for value, title in (("M", "men (Table 5.5)"), ("F", "women (Table 5.6)"), ("forehead", "forehead (Table 5.7)"),
                         ("cheeks", "both cheeks (Table 5.8)")):
        out += thesis_category_table(study, value, title)
    # the categories the thesis described but did not tabulate
    for category, title in (("skin_type", "skin type"), ("cosmetics", "cosmetics"), ("section", "every section")):
        out += category_table(study, category, title)
    return out + [LEGEND, ""]


def _roughness_models(study: Study) -> list[tuple[str, str]]:
    """(model, its roughness parameter) for every model that fitted one."""
    return [(m, roughness(m)) for m in study.fits.models if roughness(m) in study.fits.fitted_parameters(m)]


def thesis_category_table(study: Study, value: str, title: str) -> list[str]:
    """The roughness–age r of one category ``value`` the thesis tabulated (Tables 5.5–5.8), beside its r."""
    rows, ch = study.correlations, study.fits.channels
    category, n_th = thesis_tables.CATEGORY_OF[value], thesis_tables.SAMPLES[value]
    body = []
    for m, p in _roughness_models(study):
        ours = [rows.get(m, p, c, category, value) for c in ch]
        if not any(ours):
            continue
        th = thesis_tables.TABLE_5_5_TO_5_8[value].get(m)
        th_cells = [r_cell(r, statistics.p_from_r(r, n_th)) for r in th] if th and len(th) == len(ch) else ["–"] * len(ch)
        body.append([MODEL_LABELS.get(m, m), marked(study, m, p), ours[0].n if ours[0] else 0,
                     *[r_cell(o.r, o.p) if o else "–" for o in ours], *th_cells])
    if not body:
        return []
    return [f"### {title}", "", markdown_table(["model", "parameter", "n", *[f"{c} (ours)" for c in ch],
                                                *[f"{c} (thesis, n = {n_th})" for c in ch]], body), ""]


def category_table(study: Study, category: str, title: str) -> list[str]:
    """The roughness–age r for every value of a ``category`` the thesis gives no numbers for."""
    rows, ch = study.correlations, study.fits.channels
    values = rows.values(category)
    if not values:
        return []
    body = []
    for m, p in _roughness_models(study):
        cells = []
        for v in values:
            rs = [rows.get(m, p, c, category, v) for c in ch]
            cells.append(" / ".join(r_cell(o.r, o.p) if o else "–" for o in rs) + f" (n {rs[0].n if rs[0] else 0})")
        body.append([f"{MODEL_LABELS.get(m, m)} ({marked(study, m, p)})", *cells])
    return [f"### By {title} ({'/'.join(ch)}; the thesis gives no numbers)", "",
            markdown_table(["model", *values], body), ""]
