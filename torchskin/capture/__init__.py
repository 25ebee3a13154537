"""Capture: photometric normals, polarization, and a synthetic light stage."""
from . import normal_maps, photometry, polarization, rig
from .normal_maps import load_normal_map, normals_to_rgb, rgb_to_normals, save_normal_map
from .photometry import angular_error, photometric_stereo, render_diffuse, spherical_gradient_normals
from .rig import Capture, LightStage, Specular, render_capture

__all__ = ["photometry", "polarization", "rig", "normal_maps", "spherical_gradient_normals", "photometric_stereo",
           "render_diffuse", "angular_error", "LightStage", "Specular", "Capture", "render_capture", "load_normal_map",
           "save_normal_map", "normals_to_rgb", "rgb_to_normals"]
