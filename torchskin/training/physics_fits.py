"""The joint module's physics fits: their settings from the module's options (the model's study policy
where none is given), the curves as :class:`~torchskin.measurements.Measurements`, and which curves a fit
can reach."""
from __future__ import annotations

from torch import Tensor

from ..fitting import FitSettings
from ..fitting.coverage import no_signal
from ..measurements import Measurements
from ..models.registry import build_model, study_policy


def fit_options(model: str, normalization: str, method: str, bounds: dict | None, fixed: dict | None) -> dict:
    """The keyword arguments of :func:`torchskin.fitting.fit` for ``model``'s physics fits: ``bounds``
    (default the model's study ranges) of its free parameters not ``fixed`` (default its held study
    values), one start."""
    policy = study_policy(model)
    fixed = dict(policy.fixed if fixed is None else fixed)
    free = build_model(model).free_names()
    bounds = {k: v for k, v in (bounds or policy.bounds).items() if k in free and k not in fixed}
    return {"normalization": normalization, "method": method, "bounds": bounds, "fixed": fixed,
            "starts": 1, "random_starts": 0}


def measurements(tensors: dict[str, Tensor]) -> Measurements:
    """The curves of a data module's ``tensors`` (angles, radiance, weight ``(B, R, C, K)``)."""
    return Measurements(tensors["theta_i"], tensors["theta_s"], tensors["phi_s"], tensors["radiance"],
                        tensors["weight"])


def curves_with_data(model: str, tensors: dict[str, Tensor], options: dict) -> Tensor:
    """``(B, R, C)`` bool: the curves of ``tensors`` that carry the points a fit of ``model`` with
    ``options`` (:func:`fit_options`) needs (the fit's own rule, :func:`~torchskin.fitting.coverage.no_signal`)."""
    data = measurements(tensors)
    obj = FitSettings(model, options["normalization"], bounds=options["bounds"], fixed=options["fixed"]).objective(data)
    return ~no_signal(obj, len(obj.space.names)).reshape(data.batch_shape)
