"""Fitting scattering models to measured radiance: grid search, Levenberg–Marquardt refinement, solves to a
tolerance, uncertainty."""
from . import losses
from .api import fit
from .converge import CurveInfo
from .metrics import chi2_per_dof, delta_rms, rmse
from .losses import CurveLoss
from .profile import Interval, profile_intervals
from .result import FitResult
from .settings import FitSettings
from .space import COARSE_GRID, THESIS_BOUNDS, THESIS_GRID, SearchSpace

__all__ = ["fit", "FitSettings", "CurveInfo", "losses", "CurveLoss", "FitResult", "delta_rms", "rmse", "chi2_per_dof",
           "THESIS_BOUNDS", "THESIS_GRID", "COARSE_GRID", "SearchSpace",
           "profile_intervals", "Interval"]
