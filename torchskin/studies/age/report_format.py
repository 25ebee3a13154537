"""What the age study's report tables share: an r with its significance, a parameter marked when
the data do not identify it or the recovery check fails it, and the legends of those marks."""
from __future__ import annotations

import numpy as np

from ...models import study_policy
from . import statistics
from .study import Study

LEGEND = ("† not identifiable from these curves: the median fit stderr is not below the parameter's spread "
          "across the cohort, so its r reflects trade-offs with the other parameters, not a finding. "
          "– : no value (no thesis number for this cell, or a parameter held fixed or constant in every fit).")
NOT_RECOVERED = ("‡ identifiable, but the fit of the planted model does not recover it within its tolerance "
                 "(Recovery above): its r carries the fit's bias.")


def r_cell(r: float, p: float) -> str:
    """r with its significance: **bold** and a star when p < :data:`~torchskin.studies.age.statistics.SIGNIFICANCE`."""
    if not np.isfinite(r):
        return "–"
    return f"**{r:+.3f}**\\*" if np.isfinite(p) and p < statistics.SIGNIFICANCE else f"{r:+.3f}"


def roughness(model: str) -> str | None:
    """The model's roughness parameter, None for a model without one (Lambert)."""
    return study_policy(model).roughness


def not_recovered(study: Study, model: str) -> set[str]:
    """The parameters of ``model`` that the recovery check holds to a tolerance and that fail it."""
    if study.recovery is None or model != study.recovery.model:
        return set()
    return {r.parameter for r in study.recovery.rows if r.passed is False}


def marked(study: Study, model: str, parameter: str) -> str:
    """``parameter``, with a † when the data do not identify it (see :data:`LEGEND`), a ‡ when
    the recovery check fails it (:data:`NOT_RECOVERED`)."""
    if not study.identifiability[model][parameter]["identifiable"]:
        return f"{parameter} †"
    return f"{parameter} ‡" if parameter in not_recovered(study, model) else parameter
