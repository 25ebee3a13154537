"""Optics primitives: Fresnel reflection, Snell refraction, degree of polarization."""
from .dop import diffuse_dop, diffuse_dop_closed_form, mixed_dop, specular_dop
from .fresnel import fresnel, fresnel_amplitudes, fresnel_reflectances, snell

__all__ = [
    "fresnel", "fresnel_amplitudes", "fresnel_reflectances", "snell",
    "specular_dop", "diffuse_dop", "diffuse_dop_closed_form", "mixed_dop",
]
