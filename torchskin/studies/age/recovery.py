"""A synthetic cohort's planted parameters (``truth.csv``) and how well a fit recovers them."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ...fitting.profile import Interval, profile_intervals
from ...measurements import Measurements
from ...protocol import DEFAULT_FEATURES
from .fits import CohortFitOptions, CohortFits, study_settings
from .identifiability import identifiability

# the least share of planted values that 95 % intervals must hold for the fit to state its uncertainty:
# a Gaussian error whose stated size is 1.5× too small falls within its 95 % interval 81 % of the time
MIN_COVERAGE = 0.80


def read_truth(path) -> list[dict]:
    """The rows of a cohort's ``truth.csv`` (``subject, region, channel`` and one column per parameter)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"truth: {path} not found")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    missing = {"subject", "region", "channel"} - set(rows[0] if rows else {})
    if missing:
        raise ValueError(f"{path}: expected columns subject, region, channel; missing {sorted(missing)}")
    return rows


def planted_intervals(measurements: Measurements, fits: CohortFits, model: str, fit_config: CohortFitOptions,
                      parameters, level: float = 0.95) -> dict[str, Interval]:
    """The profile-likelihood intervals (:func:`~torchskin.fitting.profile.profile_intervals`) of
    ``model``'s cohort fit for ``parameters`` (those it fitted), under the study's fit settings
    ``fit_config`` (the config's ``fit`` section)."""
    res = fits.results[model]
    _, fixed = study_settings(model, (fit_config.bounds or {}).get(model), fit_config.fixed)
    return profile_intervals(model, measurements, res, fixed=fixed, level=level,
                             parameters=[p for p in parameters if p in res.free],
                             tie_slopes=fit_config.tie_slopes)


def recovery(fits: CohortFits, truth: list[dict], model: str, parameters=DEFAULT_FEATURES,
             relative_tolerance: dict | None = None, absolute_tolerance: dict | None = None,
             intervals: dict[str, Interval] | None = None) -> list[dict]:
    """How well ``model``'s fit recovers the planted parameters of ``truth`` (rows of ``truth.csv``),
    and whether the fit's stated uncertainty holds.

    For every parameter: the median error, and how the errors compare with the fit's Gauss–Newton
    standard errors (the median of |error| / stderr, ≈ 0.67 for a calibrated Gaussian error, and
    the share within ±1.96 stderr) and with ``intervals`` (:func:`planted_intervals`: the share of
    planted values inside them, and the median |error| over their half-width / 1.96).

    Only the parameters the data identify are judged. Identifiable is decided by the rule that
    chooses the classification features and marks the correlation tables:
    :func:`~torchskin.studies.age.identifiability.identifiability` (the median fit stderr below the
    parameter's spread across the cohort). With ``intervals``, a parameter passes when they hold at
    least :data:`MIN_COVERAGE` of the planted values: it comes back within its stated uncertainty.
    Without, it is held to a tolerance (default: 5 % median relative error for slope, 0.05 median
    absolute error for β and a).

    Returns:
        one dict per parameter: ``parameter, n, median_relative_error, median_absolute_error,
        median_stderr, spread, identifiable, error_over_stderr, stderr_coverage,
        interval_coverage, error_over_interval, tolerance, tolerance_kind, passed``
        (``passed`` is None when not identifiable; the interval columns NaN without ``intervals``).
    """
    relative_tolerance = {"slope": 0.05, **(relative_tolerance or {})}
    absolute_tolerance = {"beta": 0.05, "absorption": 0.05, **(absolute_tolerance or {})}
    res = fits.results[model]
    index = {(s, r, c): (i, j, k) for i, s in enumerate(fits.subjects) for j, r in enumerate(fits.regions)
             for k, c in enumerate(fits.channels)}
    ident = identifiability(fits, model)
    out = []
    for p in parameters:
        if p not in res.params:
            raise KeyError(f"parameters: {model} has no parameter {p!r}")
        est, true, se, lower, upper = _matched(res, truth, index, p, (intervals or {}).get(p))
        abs_err = np.abs(est - true)
        rel_err = abs_err / np.maximum(np.abs(true), 1e-12)
        info = ident.get(p, {"median_stderr": float("nan"), "spread": 0.0, "identifiable": False})
        if p in relative_tolerance:
            tol, achieved, kind = relative_tolerance[p], float(np.median(rel_err)), "relative"
        else:
            tol, achieved, kind = absolute_tolerance.get(p, 0.05), float(np.median(abs_err)), "absolute"
        inside = float(np.mean((true >= lower) & (true <= upper))) if p in (intervals or {}) else float("nan")
        half = (upper - lower) / 2 / 1.96
        passed = inside >= MIN_COVERAGE if p in (intervals or {}) else achieved <= tol
        out.append({"parameter": p, "n": int(true.size), "median_relative_error": float(np.median(rel_err)),
                    "median_absolute_error": float(np.median(abs_err)), "median_stderr": info["median_stderr"],
                    "spread": info["spread"], "identifiable": info["identifiable"],
                    "error_over_stderr": float(np.median(abs_err / se)), "stderr_coverage": float(np.mean(abs_err <= 1.96 * se)),
                    "interval_coverage": inside,
                    "error_over_interval": float(np.median(abs_err / half)) if p in (intervals or {}) else float("nan"),
                    "tolerance": tol, "tolerance_kind": kind, "passed": passed if info["identifiable"] else None})
    return out


def _matched(res, truth: list[dict], index: dict, p: str, interval: Interval | None):
    """The fitted value, planted value, stderr and interval ends of ``p`` for every curve fitted ``ok``
    that ``truth`` has a row for, as arrays (interval ends NaN without ``interval``)."""
    def flat(t):
        return t.detach().cpu().double().numpy()

    fitted, errors = flat(res.params[p]), flat(res.stderr[p])
    lo = flat(interval.lower) if interval is not None else np.full(fitted.shape, np.nan)
    hi = flat(interval.upper) if interval is not None else np.full(fitted.shape, np.nan)
    picked = []
    for row in truth:
        key = (row["subject"], row["region"], row["channel"])
        if key not in index or p not in row or row[p] == "" or res.status[index[key]] != "ok":
            continue
        i = index[key]
        picked.append((fitted[i], float(row[p]), errors[i], lo[i], hi[i]))
    if not picked:
        raise ValueError(f"truth: no rows match the fitted subjects/regions/channels for {p!r}")
    return tuple(np.asarray(col) for col in zip(*picked))
