"""The age study's outputs: ``report.md``, ``fits.csv``, ``correlations.csv``, ``classification.csv``
(``recovery.csv`` on a synthetic cohort) and the figures, every file written atomically."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import torch

from ...errors import ConfigError
from ...faces.age_groups import AGE_GROUPS, age_group
from ...figures import age as figures
from ...io import write_text
from ...models import MODEL_LABELS, build_model
from . import classification, statistics
from ..thesis import age_tables as thesis_tables
from .fits import study_settings
from .identifiability import identifiability
from .pipeline import Study, honest_features
from .recovery import MIN_COVERAGE

FIT_COLUMNS = ("subject", "region", "channel", "model", "delta_rms", "status")
LEGEND = ("† not identifiable from these curves: the median fit stderr is not below the parameter's spread "
          "across the cohort, so its r reflects trade-offs with the other parameters, not a finding. "
          "– : no value (no thesis number for this cell, or a parameter held fixed or constant in every fit).")
NOT_RECOVERED = ("‡ identifiable, but the fit of the planted model does not recover it within its tolerance "
                 "(Recovery above): its r carries the fit's bias.")
RECOVERY_COLUMNS = ("parameter", "n", "median_relative_error", "median_absolute_error", "median_stderr", "spread",
                    "identifiable", "error_over_stderr", "stderr_coverage", "interval_coverage", "error_over_interval",
                    "tolerance", "tolerance_kind", "passed")


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else f"{float(v):.6g}"
    return "" if v is None else str(v)


def write_csv(path, rows: list[dict], columns=None) -> Path:
    """``rows`` as CSV with ``columns`` first (default: every key in order of appearance)."""
    keys = list(columns or [])
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for r in rows:
        w.writerow([_fmt(r.get(k, "")) for k in keys])
    return write_text(path, buf.getvalue())


def _table(header, body) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def _r(r: float, p: float) -> str:
    """r with its significance: **bold** and a star when p < 0.05."""
    if not np.isfinite(r):
        return "–"
    return f"**{r:+.3f}**\\*" if np.isfinite(p) and p < statistics.SIGNIFICANCE else f"{r:+.3f}"


def _cohort(study: Study) -> list[str]:
    cov = dict(getattr(study.curves, "covariates", {}) or {})
    ages = study.ages
    groups = age_group(ages)
    genders = [str(g) for g in cov.get("gender", ["?"] * len(ages))]
    out = ["## Cohort (Table 5.1)", ""]
    labels = {20: "19–29", 30: "30–39", 40: "40–49", 50: "50 +"}
    body = []
    for g in sorted(set(genders)):
        counts = [int(np.sum((groups == a) & (np.asarray(genders) == g))) for a in AGE_GROUPS]
        thesis = thesis_tables.TABLE_5_1_AGES.get(g)
        body.append([g, *counts, sum(counts), " / ".join(map(str, thesis)) if thesis else "–"])
    out += [_table(["gender", *labels.values(), "total", "thesis (Table 5.1)"], body), ""]
    if {"skin_type", "cosmetics"} <= set(cov):
        cosm = [str(c) for c in cov["cosmetics"]]
        skins = [str(s) for s in cov["skin_type"]]
        body = []
        for s in sorted(set(skins)):
            cells = [sum(1 for i in range(len(ages)) if skins[i] == s and genders[i] == g and cosm[i] == c)
                     for g in ("M", "F") for c in ("no", "yes")]
            body.append([s, *cells, sum(cells)])
        out += [_table(["skin type", "M", "M with cream", "F", "F with make-up/cream", "total"], body), ""]
    out += [f"{len(ages)} subjects, ages {ages.min():.0f}–{ages.max():.0f} (median {np.median(ages):.0f}). "
            "Age groups: < 30 → 20, 30–39 → 30, 40–49 → 40, ≥ 50 → 50.", ""]
    saturated = dict(getattr(study.curves, "saturated", {}) or {})
    if sum(saturated.values()):
        worst = max(saturated, key=saturated.get)
        out += [f"Saturated pixels (at the file's maximum in a flash channel), left out of the curves: "
                f"{sum(saturated.values())} in {sum(v > 0 for v in saturated.values())} of {len(saturated)} subjects "
                f"(most: {worst}, {saturated[worst]}).", ""]
    if study.skipped:
        out += ["Skipped (reported, not fatal):", ""] + [f"- {s}" for s in study.skipped] + [""]
    return out


def _fit_quality(study: Study) -> list[str]:
    fits = study.fits
    body, medians = [], {}
    for m, res in fits.results.items():
        ok = res.status == "ok"
        d = res.delta_rms.detach().cpu().double().numpy()[ok]
        rm = res.rmse.detach().cpu().double().numpy()[ok]
        chi = res.chi2_dof.detach().cpu().double().numpy()[ok]
        medians[m] = float(np.median(d)) if d.size else float("nan")
        bound = ", ".join(f"{p} {100 * float(res.at_bound[p].double().mean()):.0f} %" for p in res.free) or "–"
        body.append([MODEL_LABELS.get(m, m), f"{int(ok.sum())}/{ok.size}", f"{medians[m]:.4f}", f"{np.mean(d):.4f}",
                     f"{np.median(rm):.5f}", f"{np.median(chi):.3g}", bound, f"{fits.seconds.get(m, 0):.1f} s"])
    order = sorted(medians, key=lambda k: medians[k])
    out = ["## Fit quality (Fig 5.2)", "",
           _table(["model", "curves ok", "median Δ_RMS", "mean Δ_RMS", "median RMSE", "median χ²/ν",
                   "at a bound", "fit time"], body), "",
           "Δ_RMS is eq 3.16 **as printed** (100/K outside the root); RMSE is the ordinary root-mean-square "
           "error of the same normalized residuals. Ranking by median Δ_RMS: "
           + " < ".join(MODEL_LABELS.get(m, m) for m in order) + ". The thesis (§5.4): New Exp lowest, then New Gauss; "
           "BSSRDF highest, then Oren–Nayar.", "", "![Δ_RMS histogram](delta_rms_histogram.png)", ""]
    notes = sorted({n for r in fits.results.values() for n in r.notes})
    if notes:
        out += ["Notes from the fits:", ""] + [f"- {n}" for n in notes] + [""]
    return out


def _recovery(study: Study) -> list[str]:
    if not study.recovery:
        return []
    planted = study.planted_model
    intervals = all(np.isfinite(r.get("interval_coverage", np.nan)) for r in study.recovery)
    body = []
    for r in study.recovery:
        verdict = "not identifiable" if r["passed"] is None else ("pass" if r["passed"] else "FAIL")
        if intervals:
            criterion = [f"{100 * r['interval_coverage']:.0f} %", f"{r['error_over_interval']:.2f}"]
        else:
            criterion = [f"{100 * r['tolerance']:.0f} % relative" if r["tolerance_kind"] == "relative"
                         else f"{r['tolerance']:.2f} absolute"]
        body.append([r["parameter"], r["n"], f"{100 * r['median_relative_error']:.2f} %",
                     f"{r['median_absolute_error']:.4f}", f"{r['median_stderr']:.4f}", f"{r['spread']:.4f}",
                     f"{r['error_over_stderr']:.2f}", f"{100 * r['stderr_coverage']:.0f} %", *criterion, verdict])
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
           _table(["parameter", "curves", "median rel. error", "median abs. error", "median fit stderr", "spread",
                   "median |error| / stderr", "within ±1.96 stderr", *judged, "verdict"], body), ""]
    planted_r = _planted_r(study, planted)
    if planted_r:
        subject = planted_r.pop("subject")
        out += ["Slope–age correlation planted (truth) and recovered (fit) over the same curves, per channel: "
                + "; ".join(f"{c}: {a:+.3f} → {b:+.3f}" for c, (a, b) in planted_r.items())
                + f"; per subject (its regions and channels averaged): {subject[0]:+.3f} → {subject[1]:+.3f}.", ""]
    return out


def _roughness(model: str) -> str | None:
    """The model's roughness parameter, None for a model without one (Lambert)."""
    return build_model(model).roughness_parameter


def _planted_r(study: Study, model: str) -> dict:
    """Planted and fitted r of the roughness with age: per channel over the fitted curves, and per subject."""
    if not study.truth or model not in study.fits.results:
        return {}
    p = _roughness(model)
    if p not in study.truth[0]:
        return {}
    fits = study.fits
    index = {(s, r, c): (i, j, k) for i, s in enumerate(fits.subjects) for j, r in enumerate(fits.regions)
             for k, c in enumerate(fits.channels)}
    fitted = fits.values(model, p)
    planted = np.full(fitted.shape, np.nan)
    for row in study.truth:
        key = (row["subject"], row["region"], row["channel"])
        if key in index:
            planted[index[key]] = float(row[p])
    planted[~np.isfinite(fitted)] = np.nan
    ages = study.ages
    out = {}
    for k, c in enumerate(fits.channels):
        a = np.repeat(ages, len(fits.regions))
        out[c] = (statistics.pearson(a, planted[:, :, k].ravel())[0], statistics.pearson(a, fitted[:, :, k].ravel())[0])
    with np.errstate(all="ignore"):
        out["subject"] = (statistics.pearson(ages, np.nanmean(planted, axis=(1, 2)))[0],
                          statistics.pearson(ages, np.nanmean(fitted, axis=(1, 2)))[0])
    return out


def _not_recovered(study: Study, model: str) -> set[str]:
    """The parameters of ``model`` that the recovery check holds to a tolerance and that fail it."""
    if model != study.planted_model or not study.recovery:
        return set()
    return {r["parameter"] for r in study.recovery if r["passed"] is False}


def _marked(study: Study, model: str, parameter: str) -> str:
    """``parameter``, with a † when the data do not identify it (see :data:`LEGEND`), a ‡ when
    the recovery check fails it (:data:`NOT_RECOVERED`)."""
    ident = (study.identifiability.get(model) or {}).get(parameter, {"identifiable": True})
    if not ident["identifiable"]:
        return f"{parameter} †"
    return f"{parameter} ‡" if parameter in _not_recovered(study, model) else parameter


def _planted_effects(study: Study) -> list[str]:
    """A line naming the age effects a synthetic cohort planted (none for measured data)."""
    meta = getattr(getattr(study, "dataset", None), "meta", None) or {}
    planted = meta.get("synthetic") or {}
    if not planted:
        return []
    effects = {k: v for k, v in (planted.get("age_effect") or {}).items() if v}
    what = ", ".join(f"{k} ({v:+g} per decade)" for k, v in effects.items()) or "no parameter"
    return [f"The cohort is synthetic (`{planted.get('model')}`): it planted an age effect on {what} only, so a "
            "significant r of any other parameter is a trade-off with it in the fit, not a finding.", ""]


def _correlations(study: Study) -> list[str]:
    rows, fits = study.correlations, study.fits
    ch = fits.channels
    n_all = thesis_tables.SAMPLES["all"]
    body, agree, cells = [], 0, 0
    for m in fits.models:
        for p in fits.fitted_parameters(m):
            ours = [statistics.lookup(rows, m, p, c) for c in ch]
            th = thesis_tables.TABLE_5_2_TO_5_4.get((m, p))
            cells_ours = [_r(o["r"], o["p"]) if o else "–" for o in ours]
            n = ours[0]["n"] if ours[0] else 0
            if th and tuple(ch) == ("R", "G", "B"):
                th_p = [statistics.p_from_r(r, n_all) for r in th]
                cells_th = [_r(r, q) for r, q in zip(th, th_p)]
                for o, q in zip(ours, th_p):
                    if o and np.isfinite(o["p"]):
                        cells += 1
                        agree += (o["p"] < 0.05) == (q < 0.05)
            else:
                cells_th = ["–"] * len(ch)
            body.append([MODEL_LABELS.get(m, m), _marked(study, m, p), n, *cells_ours, *cells_th])
    out = ["## Parameter–age correlation, all samples (Tables 5.2–5.4)", "",
           "Pearson r over (subject, region) curves per channel, two-tailed p; **bold**\\* marks p < 0.05. The "
           f"thesis prints r only: its p here is read off r with n = {n_all} (48 subjects × 4 regions).", "",
           _table(["model", "parameter", "n", *[f"{c} (ours)" for c in ch], *[f"{c} (thesis)" for c in ch]], body),
           "", LEGEND, ""]
    if any("‡" in row[1] for row in body):
        out += [NOT_RECOVERED, ""]
    out += _planted_effects(study)
    if cells:
        out += [f"Significance pattern (p < 0.05 or not) agrees with the thesis's in **{agree} of {cells}** cells.",
                ""]
    out += [f"![{MODEL_LABELS.get(m, m)}](parameters_age_{m}.png)" for m in fits.models if fits.fitted_parameters(m)]
    out += [""]
    return out


def _categories(study: Study) -> list[str]:
    rows, fits = study.correlations, study.fits
    ch = fits.channels
    out = ["## Roughness–age correlation by category (Tables 5.5–5.8)", ""]
    for value, title in (("M", "men (Table 5.5)"), ("F", "women (Table 5.6)"), ("forehead", "forehead (Table 5.7)"),
                         ("cheeks", "both cheeks (Table 5.8)")):
        category = thesis_tables.CATEGORY_OF[value]
        n_th = thesis_tables.SAMPLES[value]
        body = []
        for m in fits.models:
            p = _roughness(m)
            if p not in fits.fitted_parameters(m):
                continue
            ours = [statistics.lookup(rows, m, p, c, category, value) for c in ch]
            if not any(ours):
                continue
            th = thesis_tables.TABLE_5_5_TO_5_8[value].get(m)
            th_cells = [_r(r, statistics.p_from_r(r, n_th)) for r in th] if th and len(th) == len(ch) else ["–"] * len(ch)
            body.append([MODEL_LABELS.get(m, m), _marked(study, m, p), ours[0]["n"] if ours[0] else 0,
                         *[_r(o["r"], o["p"]) if o else "–" for o in ours], *th_cells])
        if body:
            out += [f"### {title}", "", _table(["model", "parameter", "n", *[f"{c} (ours)" for c in ch],
                                                *[f"{c} (thesis, n = {n_th})" for c in ch]], body), ""]
    # the categories the thesis described but did not tabulate
    for category, title in (("skin_type", "skin type"), ("cosmetics", "cosmetics"), ("section", "every section")):
        values = sorted({r["value"] for r in rows if r["category"] == category})
        if not values:
            continue
        body = []
        for m in fits.models:
            p = _roughness(m)
            if p not in fits.fitted_parameters(m):
                continue
            cells = []
            for v in values:
                rs = [statistics.lookup(rows, m, p, c, category, v) for c in ch]
                cells.append(" / ".join(_r(o["r"], o["p"]) if o else "–" for o in rs) + f" (n {rs[0]['n'] if rs[0] else 0})")
            body.append([f"{MODEL_LABELS.get(m, m)} ({_marked(study, m, p)})", *cells])
        out += [f"### By {title} ({'/'.join(ch)}; the thesis gives no numbers)", "",
                _table(["model", *values], body), ""]
    return out + [LEGEND, ""]


def _classification(study: Study) -> list[str]:
    rows, fits = study.classification, study.fits
    ch = fits.channels
    o = study.config["classification"]
    out = ["## Age classification", "",
           "### (a) The thesis's protocol (Tables 5.9–5.15), reproduced as it was done", "",
           f"Samples are (subject, region) curves; each age-group pair ({', '.join(classification.task_name(p) for p in o['pairs'])}) "
           f"is split at random into {100 * (1 - o['test_size']):.0f} % training and {100 * o['test_size']:.0f} % test curves "
           f"(regions of one subject on both sides), a linear SVM on one parameter of one channel, plain accuracy; "
           f"the mean over the pairs and {o['repeats']} seeded splits. The majority-class guess is scored on the same test sets.", ""]
    body, gaps = [], []
    for m in fits.models:
        for p in fits.fitted_parameters(m):
            cells, base = [], []
            for c in ch:
                r = next((x for x in rows if x["protocol"] == "thesis" and x["task"] == "mean" and x["model"] == m
                          and x["features"] == f"{p}:{c}"), None)
                cells.append(f"{100 * r['value']:.1f}" if r else "–")
                if r:
                    base.append(r["baseline"])
                    gaps.append(r["value"] - r["baseline"])
            if not base:
                continue
            th = thesis_tables.TABLE_5_9_TO_5_15.get((m, p))
            body.append([MODEL_LABELS.get(m, m), p, *cells, f"{100 * np.mean(base):.1f}",
                         " / ".join(f"{v:.1f}" for v in th) if th else "–"])
    out += [_table(["model", "feature", *[f"{c} acc. %" for c in ch], "majority guess %", "thesis R / G / B %"], body),
            "", "– : no value (no thesis number, or too few curves of the pair for a split).", ""]
    if gaps:
        out += [f"Over these {len(gaps)} cells the SVM beats the majority-class guess by "
                f"{100 * np.mean(gaps):+.1f} points on average (median {100 * np.median(gaps):+.1f}); "
                f"{sum(g <= 0 for g in gaps)} cells do not beat it at all.", ""]
    out += ["### (b) The honest protocol", "",
            f"Every region of a subject on one side (`StratifiedGroupKFold`, up to {o['folds']} folds, fewer when a "
            "class has fewer subjects), balanced class weights, balanced accuracy (mean ± sd over folds) beside the "
            "majority-class baseline, and a permutation p-value that shuffles age groups **between subjects** "
            f"(up to {o['permutations']} permutations, stopping after {o['stop_after']} null scores reach the observed one). "
            "Features: the configured parameters (" + ", ".join(o["parameters"]) + ") that the data identify "
            "(median fit stderr below the spread across the cohort), of "
            + ("all regions" if not o["regions"] else ", ".join(o["regions"])) + ", "
            + ("all channels" if not o["channels"] else ", ".join(o["channels"])) + ":", ""]
    out += _features(study) + [""]
    body = []
    for m in fits.models:
        for pair in o["pairs"]:
            t = classification.task_name(pair)
            get = lambda metric: next((x for x in rows if x["protocol"] == "honest" and x["task"] == t
                                       and x["model"] == m and x["metric"] == metric), None)
            bal, sd, acc = get("balanced_accuracy"), get("balanced_accuracy_std"), get("accuracy")
            if bal is None:
                continue
            p = bal["p_permutation"]
            body.append([MODEL_LABELS.get(m, m), t, f"{bal['value']:.3f} ± {sd['value']:.3f}", f"{bal['baseline']:.3f}",
                         f"{acc['value']:.3f}", f"{acc['baseline']:.3f}",
                         f"**{p:.3f}**" if p < 0.05 else f"{p:.3f}"])
    out += [_table(["model", "task", "balanced acc.", "majority (balanced)", "accuracy", "majority accuracy",
                    "p (permutation)"], body), ""]
    body = []
    for m in fits.models:
        reg = {x["metric"]: x for x in rows if x["task"] == "age_regression" and x["model"] == m}
        if reg:
            body.append([MODEL_LABELS.get(m, m), f"{reg['mae_svr']['value']:.2f}", f"{reg['mae_ridge']['value']:.2f}",
                         f"{reg['mae_svr']['baseline']:.2f}"])
    if body:
        out += ["Age regression, leave one subject out (MAE in years over curves):", "",
                _table(["model", "SVR", "ridge", "predict the mean age"], body), ""]
    return out


def _features(study: Study) -> list[str]:
    """One line per model: the honest protocol's features and the parameters left out, with why."""
    lines = []
    for m in study.fits.models:
        if not study.fits.fitted_parameters(m):
            continue
        chosen, excluded = honest_features(study.fits, m, study.config["classification"]["parameters"],
                                           study.identifiability.get(m) or identifiability(study.fits, m))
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


def _conclusions(study: Study) -> list[str]:
    fits, rows, cls = study.fits, study.correlations, study.classification
    out = ["## What the numbers do and do not support", ""]
    med = {m: float(np.median(r.delta_rms.detach().cpu().numpy()[r.status == "ok"])) for m, r in fits.results.items()}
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
    roughness = {m: _roughness(m) for m in fits.models}
    rough = [r for r in rows if r["category"] == "all" and r["parameter"] == roughness.get(r["model"])]
    sig = [r for r in rough if np.isfinite(r["p"]) and r["p"] < 0.05]
    pos = [r for r in sig if r["r"] > 0]
    out.append(f"- **Roughness and age.** {len(sig)} of {len(rough)} model × channel roughness correlations have "
               f"p < 0.05 ({len(pos)} of them positive, as the thesis found).")
    ages = study.ages
    for m in fits.models:
        p = roughness[m]
        if p in fits.fitted_parameters(m):
            v = np.nanmean(fits.values(m, p), axis=(1, 2))
            r, pv = statistics.pearson(ages, v)
            if np.isfinite(r):
                out.append(f"  - {MODEL_LABELS.get(m, m)}: averaging each subject's regions and channels first "
                           f"(n = {int(np.isfinite(v).sum())} subjects, the honest sample size) gives r = {r:+.3f}, "
                           f"p = {pv:.2g}.")
    others = [r for r in rows if r["category"] == "all" and r["parameter"] != roughness.get(r["model"])]
    osig = [r for r in others if np.isfinite(r["p"]) and r["p"] < 0.05]
    if others:
        out.append(f"- **Other parameters.** {len(osig)} of {len(others)} correlations of β, a and the rest with "
                   "age have p < 0.05.")
    if study.recovery:
        planted = study.planted_model
        fails = [r["parameter"] for r in study.recovery if r["passed"] is False]
        unident = [r["parameter"] for r in study.recovery if r["passed"] is None]
        out.append(f"- **Known answer.** On this synthetic cohort the fit of {MODEL_LABELS.get(planted, planted)} recovers "
                   + ("every identifiable planted parameter within its stated uncertainty" if not fails else
                      f"the planted parameters except {' and '.join(fails)}, which the curves tell apart across "
                      "the cohort but not to within their stated uncertainty (‡ in the correlation tables: their r "
                      "carries the fit's bias)")
                   + (f"; {' and '.join(unident)} are not identifiable from these curves" if unident else "")
                   + ". A planted age effect the fit recovers tests the pipeline, not skin.")
    thesis = [x for x in cls if x["protocol"] == "thesis" and x["task"] == "mean"]
    if thesis:
        gap = np.mean([x["value"] - x["baseline"] for x in thesis])
        out.append(f"- **The thesis's classification protocol** scores {100 * np.mean([x['value'] for x in thesis]):.1f} % "
                   f"mean accuracy, against {100 * np.mean([x['baseline'] for x in thesis]):.1f} % for always guessing "
                   f"the larger group ({100 * gap:+.1f} points). Plain accuracy under class imbalance, with regions "
                   "of one subject on both sides of the split, says little on its own.")
    honest = [x for x in cls if x["protocol"] == "honest" and x["metric"] == "balanced_accuracy"]
    if honest:
        good = [x for x in honest if x["p_permutation"] != "" and x["p_permutation"] < 0.05]
        out.append(f"- **The honest protocol.** {len(good)} of {len(honest)} model × age-pair tasks beat their "
                   "permutation null at p < 0.05 with subjects kept apart"
                   + (": " + ", ".join(f"{MODEL_LABELS.get(x['model'], x['model'])} {x['task']} "
                                       f"({x['value']:.2f}, p = {x['p_permutation']:.3f})" for x in good[:8])
                      + (" …" if len(good) > 8 else "") if good else "")
                   + f". With {len(honest)} tasks about {0.05 * len(honest):.1f} would pass by chance alone.")
    reg = [x for x in cls if x["task"] == "age_regression"]
    if reg:
        b = min(reg, key=lambda x: x["value"])
        out.append(f"- **Age regression.** The best is {MODEL_LABELS.get(b['model'], b['model'])} {b['metric'][4:]} with MAE "
                   f"{b['value']:.1f} years against {b['baseline']:.1f} for predicting the mean age.")
    out += ["- **Not supported by any of this:** that a parameter changes *because* a person ages (the cohort is "
            "cross-sectional: different people at different ages), or that the curve-level p-values are exact (the "
            "four regions of a subject are not independent samples, so they overstate the evidence; the "
            "subject-level figures above and the grouped protocol do not).", ""]
    return out


def report(study: Study) -> str:
    """The Markdown report."""
    fits, cfg = study.fits, study.config
    m = study.curves.measurements
    th = np.degrees(m.theta_i.detach().cpu().numpy())
    settings = {k: study_settings(k, (cfg["fit"]["bounds"] or {}).get(k), cfg["fit"]["fixed"]) for k in fits.models}
    bounds = "; ".join(f"{MODEL_LABELS.get(k, k)} " + ", ".join(f"{p} ∈ [{lo:g}, {hi:g}]" for p, (lo, hi) in b.items())
                       for k, (b, _) in settings.items() if b)
    held: dict[str, list[str]] = {}
    for k, (_, f) in settings.items():
        for p, v in f.items():
            held.setdefault(f"{p} = {_fmt(v)}", []).append(MODEL_LABELS.get(k, k))
    fixed = "; ".join(f"{pv} ({', '.join(ms)})" for pv, ms in held.items()) or "nothing"
    parts = ["# Age study (thesis chapter 5)", "",
             f"Data: `{study.source}` — {len(fits.subjects)} subjects × {len(fits.regions)} regions "
             f"({', '.join(fits.regions)}) × {len(fits.channels)} channels; {m.num_angles} points per curve, "
             f"θ {th.min():.0f}–{th.max():.0f}°.", "",
             f"Set-up (thesis §5.2; torchskin docs, Conventions › Faces and age): `scale` normalization (the thesis's k_model: one free positive scale "
             f"per curve, solved in closed form and not bounded to [0, 1], which only means something for "
             f"calibrated data); s = s′ ({'tied' if cfg['fit']['tie_slopes'] else 'free'}); {bounds}; fixed "
             f"{fixed}; torchskin `{cfg['fit']['method']}` (a coarse grid, then bounded "
             "Levenberg–Marquardt), every model in one batched fit over all curves.", ""]
    parts += _cohort(study) + ["![ages](age_histogram.png)", ""]
    if study.face is not None:
        parts += ["![regions](regions.png)", ""]
    parts += _fit_quality(study) + ["![one subject](subject_fits.png)", ""]
    parts += _recovery(study) + _correlations(study) + _categories(study) + _classification(study)
    parts += _conclusions(study)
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
    files["fits.csv"] = write_csv(out / "fits.csv", fits.records(), fit_cols)
    files["correlations.csv"] = write_csv(out / "correlations.csv", study.correlations, statistics.COLUMNS)
    files["classification.csv"] = write_csv(out / "classification.csv", study.classification, classification.COLUMNS)
    if study.recovery:
        files["recovery.csv"] = write_csv(out / "recovery.csv", study.recovery, RECOVERY_COLUMNS)
    cov = dict(getattr(study.curves, "covariates", {}) or {})
    files["age_histogram.png"] = figures.age_histogram(study.ages, cov.get("gender"), out / "age_histogram.png")
    files["delta_rms_histogram.png"] = figures.delta_rms_histogram(fits, out / "delta_rms_histogram.png")
    s = figure_subject(study)
    m = study.curves.measurements
    theta = np.degrees(torch.broadcast_to(m.theta_i, m.radiance.shape).detach().cpu().numpy())
    files["subject_fits.png"] = figures.subject_fits(fits, theta, s, out / "subject_fits.png", _subject_title(study, s))
    for m in fits.models:
        if fits.fitted_parameters(m):
            held = study_settings(m, (study.config["fit"]["bounds"] or {}).get(m), study.config["fit"]["fixed"])[1]
            files[f"parameters_age_{m}.png"] = figures.parameter_age(fits, study.ages, m, out / f"parameters_age_{m}.png",
                                                                     held=held)
    if study.face is not None:
        image, labels, who = study.face
        files["regions.png"] = figures.regions_on_face(image, labels, fits.regions, out / "regions.png",
                                                       f"regions of {who}")
    files["report.md"] = write_text(out / "report.md", report(study))
    return files


def figure_subject(study: Study) -> int:
    """The index of the subject the per-subject figures show (``figures.subject``: an index or an id)."""
    want = study.config["figures"]["subject"]
    if isinstance(want, str):
        if want not in study.fits.subjects:
            raise ConfigError(f"figures.subject: {want!r} is not a subject of the study")
        return study.fits.subjects.index(want)
    return int(want) % len(study.fits.subjects)


def _subject_title(study: Study, s: int) -> str:
    cov = dict(getattr(study.curves, "covariates", {}) or {})
    extra = ", ".join(f"{k} {cov[k][s]}" for k in ("gender", "skin_type", "cosmetics") if k in cov)
    return f"subject {study.fits.subjects[s]} (age {study.ages[s]:.0f}{', ' + extra if extra else ''}): " \
           "normalized data (dots) and fits (lines)"
