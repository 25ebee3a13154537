"""Which fitted parameters the data determine: a fit's own standard error against the spread of
the parameter across the cohort.

A parameter is identifiable when the median of its fit standard errors (over the curves fitted
``ok``) is below its spread across the cohort (the standard deviation of its fitted values over
every subject, region and channel): the curves then tell the samples apart by more than each
fit's own uncertainty. The one rule decides the classification features, the marks of the
correlation tables and which parameters the recovery check
(:func:`~torchskin.studies.age.recovery.recovery`) holds to a tolerance.
"""
from __future__ import annotations

import numpy as np

from .fits import CohortFits


def identifiability(fits: CohortFits, model: str) -> dict[str, dict]:
    """``{parameter: {"median_stderr", "spread", "identifiable", "reason"}}`` for every fitted parameter.

    ``reason`` is empty for an identifiable parameter, else says why it is not (held fixed is not
    a case here: only fitted parameters are listed).

    Example:
        >>> import torch
        >>> from torchskin.fitting import fit
        >>> from torchskin.measurements import Measurements
        >>> from torchskin.models import build_model
        >>> th = torch.linspace(0.1, 1.2, 12, dtype=torch.float64)
        >>> m = build_model("oren-nayar", batch_shape=(3, 1, 1), roughness=torch.tensor([0.2, 0.5, 0.8]
        ...                 ).reshape(3, 1, 1), dtype=torch.float64)
        >>> data = Measurements(th, th, torch.zeros_like(th), m(th, th, torch.zeros_like(th)).detach())
        >>> res = fit("oren-nayar", data, normalization="scale")
        >>> info = identifiability(CohortFits({"oren-nayar": res}, ("a", "b", "c"), ("f",), ("R",)), "oren-nayar")
        >>> info["roughness"]["identifiable"]
        True
    """
    res = fits.results[model]
    ok = np.asarray(res.status) == "ok"
    out = {}
    for p in fits.fitted_parameters(model):
        values = fits.values(model, p)
        errors = res.stderr[p].detach().cpu().double().numpy()[ok]
        errors = errors[~np.isnan(errors)]
        median = float(np.median(errors)) if errors.size else float("nan")
        finite = values[np.isfinite(values)]
        spread = float(np.std(finite, ddof=1)) if finite.size >= 2 else float("nan")
        if not np.isfinite(spread) or spread == 0:
            reason = "the same value in every fit (not fitted apart)"
        elif not np.isfinite(median):
            reason = "no finite fit stderr"
        elif median >= spread:
            reason = f"median fit stderr {median:.3g} ≥ spread across the cohort {spread:.3g}"
        else:
            reason = ""
        out[p] = {"median_stderr": median, "spread": spread, "identifiable": not reason, "reason": reason}
    return out
