"""The settings of a synthetic cohort (:func:`torchskin.faces.synthetic_cohort`), which are also the age
study's ``cohort`` config section: field metadata are the config's ranges (:func:`torchskin.config.check_fields`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

from ..capture.motion import KINDS as MOTIONS
from ..config import SEED, field_range

FACES = ("analytic", "yaleB02")


@dataclass(frozen=True)
class CohortOptions:
    """How a synthetic cohort is drawn and rendered.

    Attributes:
        subjects: the Table 5.1 cohort (48, or that many drawn from it).
        age_effect: ``k`` → the roughness parameter (slope) rises by ``k`` per decade; a dict
            gives ``{parameter: k}``; 0 gives a null cohort.
        size: image height in pixels.
        seed: the seed of every draw (subjects, faces, skin, motion and noise).
        model: registry name of the skin model (its parameters are planted per region and channel).
        cosmetics_smoothing: roughness × (1 − this) for subjects with cosmetics.
        face: ``"analytic"`` (the built-in face, varied per subject) or ``"yaleB02"`` (the real
            Yale B02 normals by photometric stereo; the same face for every subject, its stored
            regions the automatic ones of a Lambertian rendering, so they are no independent truth).
        read_noise, shot_noise: camera noise σ² = read² + shot·I (flash-frame units).
        flash_falloff: the flash's 1/(1 + k r²) fall-off.
        motion, motion_pixels: ``"rigid"``/``"nonrigid"`` subject motion of up to this many pixels
            between the gradient frames (:func:`torchskin.capture.move_capture`; ``C`` is the
            reference), or None. The flash frame stays registered to ``C`` and the normal map (as
            if aligned already, the thesis's extrapolation), so the curves do not depend on it.
        bits: 16 or 8 (PNG) or ``"npy"`` (float frames).
        batch: subjects rendered together (memory ∝ batch × size²).
    """

    subjects: int = field(default=48, metadata=field_range(2))
    age_effect: Union[float, dict] = 0.02
    # below 32 px no region of the synthetic face holds curves.min_pixels (20) usable pixels, so no
    # curve could be fitted; from 64 px every region does
    size: int = field(default=112, metadata=field_range(32))
    seed: int = field(default=0, metadata=SEED)
    model: str = "absorptive-exponential"
    cosmetics_smoothing: float = field(default=0.15, metadata=field_range(0.0, 1.0))
    face: str = field(default="analytic", metadata=field_range(choices=FACES))
    read_noise: float = field(default=2e-4, metadata=field_range(0.0))
    shot_noise: float = field(default=2e-6, metadata=field_range(0.0))
    flash_falloff: float = field(default=0.02, metadata=field_range(0.0))
    motion: Optional[str] = field(default="rigid", metadata=field_range(choices=(*MOTIONS, None)))
    motion_pixels: float = field(default=1.0, metadata=field_range(0.0))
    bits: Union[int, str] = field(default=16, metadata=field_range(choices=(8, 16, "npy")))
    batch: int = field(default=8, metadata=field_range(1))
