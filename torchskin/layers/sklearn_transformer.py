"""Physics parameters of radiance curves as a scikit-learn transformer (for ``Pipeline``s with ``SVC`` & co.)."""
from __future__ import annotations

import math

import numpy as np
import torch
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from ..measurements import Measurements
from ..fitting import FitSettings
from ..protocol import bin_centers
from .scattering_features import output_names, scattering_features


def curve_matrix(measurements: Measurements) -> tuple[np.ndarray, np.ndarray]:
    """Flatten curves ``(S, *curves, K)`` into a feature matrix ``(S, curves·K)`` and the angles ``(K,)``.

    For curves measured in the flash-beside-camera geometry (θ_s = θ_i, φ_s = π) at
    directions shared by all curves — e.g. ``FaceCurves.measurements`` of shape
    (subjects, regions, channels, K). Invalid points become NaN.

    Example:
        >>> m = Measurements(torch.linspace(0, 1, 4), torch.linspace(0, 1, 4), torch.full((4,), math.pi), torch.rand(5, 2, 4) + 0.1)
        >>> X, theta = curve_matrix(m)
        >>> X.shape, theta.shape
        ((5, 8), (4,))
    """
    if not isinstance(measurements, Measurements):
        raise TypeError(f"measurements: expected Measurements, got {type(measurements).__name__}")
    if not measurements.shared_angles:
        raise ValueError("measurements: expected angles shared by every curve (shape (K,)), got per-curve angles "
                         f"{tuple(measurements.theta_i.shape)}; extract the curves with "
                         "extract_curves(..., FaceCurveOptions(bin_angle='center')) to bin them at shared angles")
    K = measurements.num_angles
    ti, ts, ps = (getattr(measurements, n).reshape(-1)[-K:] if getattr(measurements, n).numel() > 1
                  else getattr(measurements, n).reshape(1).expand(K) for n in ("theta_i", "theta_s", "phi_s"))
    if not (torch.allclose(ti, ts) and torch.allclose(ps.cos(), torch.full_like(ps, -1.0))):
        raise ValueError("measurements: expected the flash-beside-camera geometry θ_s = θ_i, φ_s = π (conventions: Angles and frames)")
    y = torch.where(measurements.valid, measurements.radiance, torch.full_like(measurements.radiance, math.nan))
    S = measurements.batch_shape[0] if len(measurements.batch_shape) else 1
    return y.reshape(S, -1).detach().cpu().numpy(), ti.detach().cpu().numpy()


class ScatteringParameterTransformer(TransformerMixin, BaseEstimator):
    """Curves → fitted physics parameters, one row per sample.

    Each row of ``X`` holds a sample's curves one after another, ``K = len(theta)``
    points each (so ``n_features`` must be a multiple of K); each curve is fitted
    (the same inner solve as :class:`~torchskin.layers.ScatteringFeatures`) and
    replaced by its parameters: ``(n_samples, n_curves · P)``. NaN marks a missing
    point; a curve without signal (too few points, none positive) gets NaN parameters. Nothing is learned in ``fit`` (it records the shapes); the transform
    of a row does not depend on the other rows.

    Args:
        model: registry name of the model fitted to every curve.
        theta: the K angles (radians, flash beside the camera: θ_s = θ_i, φ_s = π);
            default the centres of ``n_features`` equal bins over 0–70° (one curve per row;
            :func:`torchskin.protocol.bin_centers`).
        parameters, normalization, method, bounds, fixed, starts, max_iter:
            the inner fit (see :class:`~torchskin.layers.ScatteringFeatures`).
        curve_names: names for the curves in :meth:`get_feature_names_out`
            (default ``curve0, curve1, …``).

    Example:
        >>> from sklearn.pipeline import make_pipeline
        >>> from sklearn.preprocessing import StandardScaler
        >>> from sklearn.svm import SVC
        >>> from torchskin.models import build_model
        >>> theta = torch.linspace(0.05, 1.2, 12, dtype=torch.float64)
        >>> truth = build_model("oren-nayar", batch_shape=(8,), dtype=torch.float64)
        >>> _ = truth.set(roughness=torch.linspace(0.2, 0.9, 8))
        >>> X = truth(theta, theta, torch.full_like(theta, math.pi)).detach().numpy()
        >>> pipe = make_pipeline(ScatteringParameterTransformer("oren-nayar", theta.numpy()), StandardScaler(), SVC())
        >>> _ = pipe.fit(X, [0, 0, 0, 0, 1, 1, 1, 1])
        >>> pipe[0].get_feature_names_out().tolist(), pipe.predict(X[[0, 7]]).tolist()
        (['curve0_roughness', 'curve0_albedo'], [0, 1])
    """

    def __init__(self, model: str = "absorptive-exponential", theta=None, parameters=None, *,
                 normalization: str = "scale", method: str = "gradient", bounds=None, fixed=None,
                 starts: int = 1, max_iter: int = 200, curve_names=None):
        self.theta = theta
        self.model = model
        self.parameters = parameters
        self.normalization = normalization
        self.method = method
        self.bounds = bounds
        self.fixed = fixed
        self.starts = starts
        self.max_iter = max_iter
        self.curve_names = curve_names

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True           # missing points of a curve
        return tags

    def _settings(self) -> FitSettings:
        return FitSettings(self.model, self.normalization, self.method, dict(self.bounds or {}),
                           dict(self.fixed or {}), self.starts, self.max_iter)

    def _angles(self, n_features: int) -> np.ndarray:
        if self.theta is None:
            return bin_centers(n_features).numpy()
        theta = np.asarray(self.theta, dtype=np.float64).reshape(-1)
        if theta.size == 0 or not np.all(np.isfinite(theta)) or theta.min() < 0 or theta.max() > math.pi / 2:
            raise ValueError("theta: expected K ≥ 1 finite angles in [0, π/2] radians")
        return theta

    def fit(self, X, y=None):
        X = validate_data(self, X, reset=True, ensure_all_finite="allow-nan", dtype=np.float64)
        theta = self._angles(X.shape[1])
        if X.shape[1] % theta.size:
            raise ValueError(f"X: expected a multiple of K = {theta.size} features (len(theta)), got {X.shape[1]}")
        self.n_curves_ = X.shape[1] // theta.size
        if self.curve_names is not None and len(self.curve_names) != self.n_curves_:
            raise ValueError(f"curve_names: expected {self.n_curves_} names, got {len(self.curve_names)}")
        self.theta_ = theta
        self.parameter_names_ = output_names(self._settings(), self.parameters)
        return self

    def transform(self, X):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, ensure_all_finite="allow-nan", dtype=np.float64)
        K = self.theta_.size
        y = torch.as_tensor(X, dtype=torch.float64).reshape(X.shape[0], self.n_curves_, K)
        theta = torch.as_tensor(self.theta_, dtype=torch.float64)
        with torch.no_grad():
            p = scattering_features(y, theta, settings=self._settings(), parameters=self.parameters)
        return p.reshape(X.shape[0], -1).cpu().numpy()

    def get_feature_names_out(self, input_features=None):
        check_is_fitted(self)
        curves = self.curve_names if self.curve_names is not None else [f"curve{i}" for i in range(self.n_curves_)]
        return np.asarray([f"{c}_{p}" for c in curves for p in self.parameter_names_], dtype=object)
