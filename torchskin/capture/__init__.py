"""Capture: photometric normals, polarization, and a synthetic light stage."""
from . import (color_chart, dop_fit, dop_statistics, photometry, polarization, render_options, rig, shading,
               sphere_points, stage, stage_normals)
from .photometry import angular_error, photometric_stereo, render_diffuse, spherical_gradient_normals
from .render_options import Flash, Materials, SensorNoise
from .rig import Capture, render_capture, sensor_noise
from .stage import LightStage, flash_falloff_map
from .stage_normals import stage_gradient_normals
from .motion import invert_flow, motion_flow, move_capture

__all__ = ["photometry", "polarization", "dop_fit", "dop_statistics", "rig", "shading", "stage", "color_chart",
           "sphere_points", "stage_normals", "spherical_gradient_normals", "stage_gradient_normals", "photometric_stereo",
           "render_diffuse", "angular_error", "LightStage", "Capture", "flash_falloff_map", "sensor_noise",
           "render_capture", "Materials", "Flash", "SensorNoise", "render_options", "invert_flow", "motion_flow",
           "move_capture"]
