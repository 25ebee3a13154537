"""Capture: photometric normals, polarization, and a synthetic light stage."""
from . import dop_fit, dop_statistics, photometry, polarization, rig
from .photometry import angular_error, photometric_stereo, render_diffuse, spherical_gradient_normals
from .rig import Capture, LightStage, Specular, render_capture

__all__ = ["photometry", "polarization", "dop_fit", "dop_statistics", "rig", "spherical_gradient_normals",
           "photometric_stereo", "render_diffuse", "angular_error", "LightStage", "Specular", "Capture",
           "render_capture"]
