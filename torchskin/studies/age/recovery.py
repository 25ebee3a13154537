"""A synthetic cohort's planted parameters (``truth.csv``) and how well a fit recovers them."""
from __future__ import annotations

import csv
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...correlation import pearson
from ...fitting.profile import Interval, profile_intervals
from ...measurements import Measurements
from ...models import study_policy
from ...protocol import DEFAULT_FEATURES
from .fits import CohortFits
from .identifiability import identifiability

# the least share of planted values that 95 % intervals must hold for the fit to state its uncertainty:
# a Gaussian error whose stated size is 1.5× too small falls within its 95 % interval 81 % of the time
MIN_COVERAGE = 0.80


@dataclass(frozen=True)
class RecoveryRow:
    """How well the fit recovers one planted parameter over the ``n`` curves fitted ``ok`` that the
    truth has: median errors, the fit's median stderr and the parameter's spread across the cohort,
    the errors over the stderr (median, and the share within ±1.96 stderr) and over the profile
    intervals (the share of planted values inside them, and the median |error| over their half-width
    / 1.96; NaN without intervals), the tolerance it is held to without intervals (``relative`` or
    ``absolute``), and the verdict (None when the data do not identify it)."""

    parameter: str
    n: int
    median_relative_error: float
    median_absolute_error: float
    median_stderr: float
    spread: float
    identifiable: bool
    error_over_stderr: float
    stderr_coverage: float
    interval_coverage: float
    error_over_interval: float
    tolerance: float
    tolerance_kind: str
    passed: bool | None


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


def planted_intervals(measurements: Measurements, fits: CohortFits, model: str, fixed: dict, parameters, *,
                      tie_slopes: bool = True, level: float = 0.95) -> dict[str, Interval]:
    """The profile-likelihood intervals (:func:`~torchskin.fitting.profile.profile_intervals`) of
    ``model``'s cohort fit for ``parameters`` (those it fitted), under the fit's held values
    ``fixed`` and slope tie."""
    res = fits.results[model]
    return profile_intervals(model, measurements, res, fixed=fixed, level=level,
                             parameters=[p for p in parameters if p in res.free], tie_slopes=tie_slopes)


def recovery(fits: CohortFits, truth: list[dict], model: str, parameters=DEFAULT_FEATURES,
             relative_tolerance: dict | None = None, absolute_tolerance: dict | None = None,
             intervals: dict[str, Interval] | None = None, ident: dict[str, dict] | None = None) -> list[RecoveryRow]:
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
    absolute error for β and a). ``ident``: ``identifiability(fits, model)`` when already known.

    Returns:
        one :class:`RecoveryRow` per parameter.
    """
    relative_tolerance = {"slope": 0.05, **(relative_tolerance or {})}
    absolute_tolerance = {"beta": 0.05, "absorption": 0.05, **(absolute_tolerance or {})}
    res = fits.results[model]
    index = _curve_index(fits)
    ident = identifiability(fits, model) if ident is None else ident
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
        out.append(RecoveryRow(
            parameter=p, n=int(true.size), median_relative_error=float(np.median(rel_err)),
            median_absolute_error=float(np.median(abs_err)), median_stderr=info["median_stderr"],
            spread=info["spread"], identifiable=info["identifiable"], error_over_stderr=float(np.median(abs_err / se)),
            stderr_coverage=float(np.mean(abs_err <= 1.96 * se)), interval_coverage=inside,
            error_over_interval=float(np.median(abs_err / half)) if p in (intervals or {}) else float("nan"),
            tolerance=tol, tolerance_kind=kind, passed=passed if info["identifiable"] else None))
    return out


@dataclass(frozen=True)
class PlantedCorrelation:
    """The roughness ``parameter``'s r with age as planted (truth) and as fitted, over the same curves:
    per channel ``{channel: (planted r, fitted r)}``, and per subject (its regions and channels averaged)."""

    parameter: str
    channels: dict[str, tuple[float, float]]
    subject: tuple[float, float]


@dataclass(frozen=True)
class RecoveryCheck:
    """The recovery check of a synthetic cohort: :func:`recovery`'s ``rows`` for the planted ``model``,
    and its roughness's :class:`PlantedCorrelation` with age (None when it has no roughness)."""

    model: str
    rows: tuple[RecoveryRow, ...]
    planted_r: PlantedCorrelation | None

    def records(self) -> list[dict]:
        """The rows of ``recovery.csv``."""
        return [dataclasses.asdict(r) for r in self.rows]


def planted_correlation(fits: CohortFits, truth: list[dict], model: str, ages: np.ndarray) -> PlantedCorrelation | None:
    """The planted and fitted r of ``model``'s roughness with ``ages`` (one per subject) over the
    curves ``model`` fitted ``ok`` (None when it has no roughness or ``truth`` plants none)."""
    p = study_policy(model).roughness
    if p not in truth[0]:
        return None
    index = _curve_index(fits)
    fitted = fits.values(model, p)
    planted = np.full(fitted.shape, np.nan)
    for row in truth:
        key = (row["subject"], row["region"], row["channel"])
        if key in index:
            planted[index[key]] = float(row[p])
    planted[~np.isfinite(fitted)] = np.nan
    a = np.repeat(ages, len(fits.regions))
    channels = {c: (pearson(a, planted[:, :, k].ravel())[0], pearson(a, fitted[:, :, k].ravel())[0])
                for k, c in enumerate(fits.channels)}
    with np.errstate(all="ignore"):
        subject = (pearson(ages, np.nanmean(planted, axis=(1, 2)))[0], pearson(ages, np.nanmean(fitted, axis=(1, 2)))[0])
    return PlantedCorrelation(p, channels, subject)


def _curve_index(fits: CohortFits) -> dict[tuple[str, str, str], tuple[int, int, int]]:
    """``{(subject, region, channel): (i, j, k)}``: where each curve of ``truth.csv`` sits in the fits' batch."""
    return {(s, r, c): (i, j, k) for i, s in enumerate(fits.subjects) for j, r in enumerate(fits.regions)
            for k, c in enumerate(fits.channels)}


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
