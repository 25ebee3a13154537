"""Scattering geometry: the Beckmann frame and converters from measurement frames."""
from .angles import beckmann_angles, direction, from_relative_azimuth, from_sample_frame, is_specular, wrap_azimuth

__all__ = ["beckmann_angles", "direction", "from_sample_frame", "from_relative_azimuth", "is_specular", "wrap_azimuth"]
