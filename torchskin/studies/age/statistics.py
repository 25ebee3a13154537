"""Parameter–age correlations: Pearson r and two-tailed p per model, parameter and channel, for the
whole cohort and by category (thesis Tables 5.2–5.8).

A sample is one (subject, region) curve of one channel, as in the thesis (48 subjects × 4
regions = 192 samples). The regions of one subject are not independent, so p here treats
them as if they were — as the thesis did; the classification's honest protocol does not.
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np
from scipy import stats

from ...correlation import pearson
from ...models import study_policy
from ...protocol import SIGNIFICANCE
from .fits import CohortFits
from .results import CorrelationRow, Correlations, SubjectCorrelation

CATEGORIES = ("all", "gender", "section", "skin_type", "cosmetics")
__all__ = ["CATEGORIES", "COLUMNS", "SIGNIFICANCE", "correlations", "p_from_r"]
COLUMNS = tuple(f.name for f in fields(CorrelationRow))


def _subsets(category: str, regions: tuple[str, ...], covariates: dict, n_subjects: int):
    """(value, subject mask, region mask) for every value of ``category``."""
    every_s, every_r = np.ones(n_subjects, bool), np.ones(len(regions), bool)
    if category == "all":
        return [("all", every_s, every_r)]
    if category == "section":
        out = [(r, every_s, np.array([q == r for q in regions])) for r in regions]
        if "left_cheek" in regions and "right_cheek" in regions:
            out.append(("cheeks", every_s, np.array([q in ("left_cheek", "right_cheek") for q in regions])))
        return out
    if category not in covariates:
        return []
    col = [str(v) for v in covariates[category]]
    if len(col) != n_subjects:
        raise ValueError(f"covariates[{category!r}]: expected {n_subjects} values (one per subject), got {len(col)}")
    return [(v, np.array([c == v for c in col]), every_r) for v in sorted(set(col))]


def correlations(fits: CohortFits, ages, covariates: dict | None = None, categories=CATEGORIES,
                 parameters: dict | None = None) -> Correlations:
    """Pearson r of every fitted parameter with age, per model, channel and category value.

    Args:
        fits: the cohort's fits.
        ages: one age per subject.
        covariates: per-subject lists by name (``gender``, ``skin_type``, ``cosmetics``…);
            a category whose covariate is absent is left out.
        categories: any of :data:`CATEGORIES`; ``section`` splits by region (plus ``cheeks``,
            both cheeks together, as Table 5.8).
        parameters: ``{model: [names]}`` (default: every parameter each fit determined).

    Returns:
        one row per model, parameter, channel and category value (category ``all`` with value
        ``all`` for the whole cohort), in that order, r and p NaN where too few curves vary; and
        per model its roughness's correlation over subjects (:func:`subject_correlations`).
    """
    ages = np.asarray(ages, dtype=float).ravel()
    n_subjects = len(fits.subjects)
    if ages.size != n_subjects:
        raise ValueError(f"ages: expected {n_subjects} values (one per subject), got {ages.size}")
    bad = [c for c in categories if c not in CATEGORIES]
    if bad:
        raise ValueError(f"categories: unknown {bad}; expected some of {CATEGORIES}")
    covariates = covariates or {}
    age_grid = np.broadcast_to(ages[:, None], (n_subjects, len(fits.regions)))
    rows = []
    for model in fits.models:
        names = (parameters or {}).get(model, fits.fitted_parameters(model))
        for p in names:
            values = fits.values(model, p)
            for c, channel in enumerate(fits.channels):
                v = values[:, :, c]
                for category in categories:
                    for value, s_mask, r_mask in _subsets(category, fits.regions, covariates, n_subjects):
                        sel = s_mask[:, None] & r_mask[None, :]
                        x, y = v[sel], age_grid[sel]
                        r, pv = pearson(y, x)
                        rows.append(CorrelationRow(model, p, channel, category, value, int(np.isfinite(x).sum()),
                                                   r, pv))
    return Correlations(rows, subject_correlations(fits, ages))


def subject_correlations(fits: CohortFits, ages: np.ndarray) -> dict[str, SubjectCorrelation]:
    """Per model with a fitted roughness: its r with ``ages`` (one per subject) over subjects, each
    subject's regions and channels averaged first; a model whose r is undefined is left out."""
    out = {}
    for model in fits.models:
        p = study_policy(model).roughness
        if p not in fits.fitted_parameters(model):
            continue
        v = np.nanmean(fits.values(model, p), axis=(1, 2))
        r, pv = pearson(ages, v)
        if np.isfinite(r):
            out[model] = SubjectCorrelation(model, p, int(np.isfinite(v).sum()), r, pv)
    return out


def p_from_r(r: float, n: int) -> float:
    """Two-tailed p of a Pearson r over n pairs (Student's t with n − 2 degrees of freedom).

    Used to read a significance pattern off the thesis's tables, which print r only.

    Example:
        >>> round(p_from_r(0.2146, 192), 4)
        0.0028
    """
    if n < 3 or not np.isfinite(r) or abs(r) >= 1:
        return float("nan") if not np.isfinite(r) or n < 3 else 0.0
    t = r * np.sqrt((n - 2) / (1 - r * r))
    return float(2 * stats.t.sf(abs(t), n - 2))
