"""Skin parameter maps: a scattering model fitted to every pixel of a multi-light capture.

Floor: above capture, the fitting engine and the studies (it takes the face study's fit settings),
beside sweep (its Ray backend starts Ray as the sweeps do).
"""
from .curves import CurveOptions, PixelCurves, capture_normals, pixel_angles, pixel_curves, sample_weights
from .fit import MapOptions, fit_maps, resolve
from .result import STATUS, ParameterMaps

__all__ = ["CurveOptions", "PixelCurves", "capture_normals", "pixel_angles", "pixel_curves", "sample_weights",
           "MapOptions", "fit_maps", "resolve", "STATUS", "ParameterMaps"]
