"""Reusable layers: physics parameters of radiance curves as a differentiable torch module.

The scikit-learn transformer loads on first use (PEP 562), so the torch layer needs no scikit-learn.
"""
import importlib as _importlib

from ..fitting import CurveInfo, FitSettings
from .scattering_features import ScatteringFeatures, output_names, scattering_features
from .soft_curves import SoftCurves, soft_angle_curves

_ON_DEMAND = {"ScatteringParameterTransformer": "sklearn_transformer", "curve_matrix": "sklearn_transformer"}

__all__ = ["ScatteringFeatures", "scattering_features", "FitSettings", "CurveInfo", "output_names",
           "soft_angle_curves", "SoftCurves", "ScatteringParameterTransformer", "curve_matrix"]


def __getattr__(name: str):
    if name in _ON_DEMAND:
        return getattr(_importlib.import_module(f"{__name__}.{_ON_DEMAND[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_ON_DEMAND})
