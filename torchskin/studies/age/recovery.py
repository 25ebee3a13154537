"""A synthetic cohort's planted parameters (``truth.csv``) and how well a fit recovers them."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .fits import CohortFits
from .identifiability import identifiability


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


def recovery(fits: CohortFits, truth: list[dict], model: str, parameters=("slope", "beta", "absorption"),
             relative_tolerance: dict | None = None, absolute_tolerance: dict | None = None) -> list[dict]:
    """How well ``model``'s fit recovers the planted parameters of ``truth`` (rows of ``truth.csv``).

    Only the parameters the data identify are held to their tolerance (default: 5 % median
    relative error for slope, 0.05 median absolute error for β and a). Identifiable is decided
    by the rule that chooses the classification features and marks the correlation tables:
    :func:`~torchskin.studies.age.identifiability.identifiability` (the median fit stderr below
    the parameter's spread across the cohort).

    Returns:
        one dict per parameter: ``parameter, n, median_relative_error, median_absolute_error,
        median_stderr, spread, identifiable, tolerance, tolerance_kind, passed`` (``passed`` is
        None when not identifiable).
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
        est, true = [], []
        fitted = res.params[p].detach().cpu().double().numpy()
        for row in truth:
            key = (row["subject"], row["region"], row["channel"])
            if key not in index or p not in row or row[p] == "":
                continue
            i = index[key]
            if res.status[i] != "ok":
                continue
            est.append(fitted[i])
            true.append(float(row[p]))
        if not true:
            raise ValueError(f"truth: no rows match the fitted subjects/regions/channels for {p!r}")
        est, true = np.asarray(est), np.asarray(true)
        abs_err = np.abs(est - true)
        rel_err = abs_err / np.maximum(np.abs(true), 1e-12)
        info = ident.get(p, {"median_stderr": float("nan"), "spread": 0.0, "identifiable": False})
        if p in relative_tolerance:
            tol, achieved, kind = relative_tolerance[p], float(np.median(rel_err)), "relative"
        else:
            tol, achieved, kind = absolute_tolerance.get(p, 0.05), float(np.median(abs_err)), "absolute"
        out.append({"parameter": p, "n": int(true.size), "median_relative_error": float(np.median(rel_err)),
                    "median_absolute_error": float(np.median(abs_err)), "median_stderr": info["median_stderr"],
                    "spread": info["spread"], "identifiable": info["identifiable"], "tolerance": tol,
                    "tolerance_kind": kind, "passed": (achieved <= tol) if info["identifiable"] else None})
    return out
