"""Capture: photometric normals, polarization, and a synthetic light stage."""
from . import colour_chart, normal_maps, photometry, polarization, rig, sphere_points
from .normal_maps import load_normal_map, normals_to_rgb, rgb_to_normals, save_normal_map
from .photometry import angular_error, photometric_stereo, render_diffuse, spherical_gradient_normals
from .rig import Capture, LightStage, flash_falloff_map, render_capture, sensor_noise

__all__ = ["photometry", "polarization", "rig", "colour_chart", "sphere_points", "normal_maps",
           "spherical_gradient_normals", "photometric_stereo", "render_diffuse", "angular_error", "LightStage",
           "Capture", "flash_falloff_map", "sensor_noise", "render_capture", "load_normal_map", "save_normal_map",
           "normals_to_rgb", "rgb_to_normals"]
