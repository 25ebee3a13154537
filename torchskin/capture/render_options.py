"""What :func:`~torchskin.capture.render_capture` is given besides the subject: the materials that
shade it, the flash that lights the flash frames and the sensor's noise, each a small frozen
object with documented defaults, checked when it is made.

Example:
    >>> Flash(exposure=math.pi).exposure == math.pi, SensorNoise().read
    (True, 0.0)
    >>> Flash(exposure=0)
    Traceback (most recent call last):
    ...
    ValueError: flash_exposure: expected a finite number > 0, got 0
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from torch import Tensor

from ..models.base import ScatteringModel

__all__ = ["Materials", "Flash", "SensorNoise", "check_noise"]


def check_noise(read_noise: float, shot_noise: float) -> None:
    """Refuse a negative noise level."""
    if read_noise < 0 or shot_noise < 0:
        raise ValueError(f"read_noise, shot_noise: expected ≥ 0, got {read_noise}, {shot_noise}")


@dataclass(frozen=True)
class Materials:
    """The subject's reflectance.

    Attributes:
        model: scattering model for the diffuse (cross-polarized) shading; None (default):
            Lambertian (albedo 1). Parameters: ``batch_shape ()`` everywhere, ``(R,)`` with
            ``regions (B, H, W)`` labels, or ``(B, H, W)`` per pixel. A list of models of one
            kind, one per channel of the albedo, shades each channel with its own parameters,
            the angles computed once for all (the same images as rendering each channel apart).
        regions: ``(B, H, W)`` labels indexing the model's ``(R,)`` parameters; None: none.
        specular: the lobe added to the co-polarized flash image: a scattering model of
            ``batch_shape ()`` or a registry name (default ``"beckmann-specular"`` at its
            defaults: albedo 0.08, roughness 0.3, n 1.38); None for none.
    """

    model: ScatteringModel | Sequence[ScatteringModel] | None = None
    regions: Tensor | None = None
    specular: ScatteringModel | str | None = "beckmann-specular"


@dataclass(frozen=True)
class Flash:
    """The flash frames' light.

    Attributes:
        transform: ``(M (3, 3), b (3,))``: flash images become M·I + b (the LED-to-flash color
            difference; eq 4.9 recovers T = M⁻¹, c = −M⁻¹b); None (default): none.
        falloff: flash intensity × 1/(1 + k r²) (:func:`~torchskin.capture.flash_falloff_map`),
            a number or ``(B,)`` per subject; None (default): the stage's ``flash_falloff``.
        exposure: the flash frames' exposure (flash power × shutter) relative to the LED
            frames' (default 1). At 1 a white Lambertian surface facing the flash reads 1/π
            while it reads 1 in C (the flash is one light, C the whole sphere); π exposes the
            flash frame like C, as a photographer would, and so at π times the signal over the
            read noise.
    """

    transform: tuple[Tensor, Tensor] | None = None
    falloff: float | Tensor | None = None
    exposure: float = 1.0

    def __post_init__(self):
        try:
            exposure = float(self.exposure)
        except (TypeError, ValueError):
            exposure = math.nan
        if isinstance(self.exposure, (bool, str)) or not (math.isfinite(exposure) and exposure > 0):
            raise ValueError(f"flash_exposure: expected a finite number > 0, got {self.exposure!r}")
        object.__setattr__(self, "exposure", exposure)


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian sensor noise σ² = read² + shot·I (:func:`~torchskin.capture.sensor_noise`).

    Attributes:
        read: the read noise σ (default 0: none).
        shot: the shot noise's gain (default 0: none).
        seed: the noise's random seed (default 0).
    """

    read: float = 0.0
    shot: float = 0.0
    seed: int = 0

    def __post_init__(self):
        check_noise(self.read, self.shot)
