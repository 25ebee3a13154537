"""How :func:`torchskin.faces.extract_curves` turns face regions into curves; also the age study's ``curves``
config section: field metadata are the config's ranges (:func:`torchskin.config.check_fields`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional, Union

from ..config import SEED, check_options, field_range
from ..protocol import BIN_WIDTH_DEG, MAX_ANGLE_DEG

MODES = ("bins", "pixels")
WEIGHTS = ("counts", "stderr", "none")
BIN_ANGLES = ("mean", "center")


@dataclass(frozen=True)
class FaceCurveOptions:
    """The options of :func:`~torchskin.faces.extract_curves`.

    Attributes:
        bin_width_deg, max_angle_deg: bins of θ from 0 to ``max_angle_deg`` (the thesis drops > 70°).
        mode: ``"bins"`` (bin means) or ``"pixels"`` (``pixels`` pixels sampled per region, seeded by ``seed``).
        min_pixels: a region with fewer usable pixels gets no curve (listed in ``skipped``).
        min_bin_count: bins with fewer pixels are left empty.
        weights: ``"counts"`` (pixels per bin, scaled to mean 1 per curve), ``"stderr"``
            (1 / stderr², scaled likewise) or ``"none"`` (1 for every point with data).
        bin_angle: a bin's angle — ``"mean"`` (the mean θ of its pixels, per curve: angles
            ``(S, 4, 1, K)``) or ``"center"`` (the bin center, shared by every curve: angles ``(K,)``,
            which a fit's grid search evaluates once for all curves; off by up to half a bin).
        align: align each subject's frames onto ``C`` first (:func:`~torchskin.faces.align_subject`) —
            ``"auto"`` (default): when its normals must be computed from the gradient frames (no stored
            normal map), ``True``: always (stored normals are kept, the flash frame is still aligned),
            ``False``: never (frames taken as registered). Alignment costs seconds per subject.
        align_options: options for :func:`torchskin.align.align_capture` (e.g. ``{"flash": "skip"}``).
    """

    bin_width_deg: float = field(default=BIN_WIDTH_DEG, metadata=field_range(0.1, 45.0))
    max_angle_deg: float = field(default=MAX_ANGLE_DEG, metadata=field_range(1.0, 90.0))
    mode: str = field(default="bins", metadata=field_range(choices=MODES))
    pixels: int = field(default=1000, metadata=field_range(1))
    min_pixels: int = field(default=20, metadata=field_range(1))
    min_bin_count: int = field(default=3, metadata=field_range(1))
    weights: str = field(default="counts", metadata=field_range(choices=WEIGHTS))
    bin_angle: str = field(default="mean", metadata=field_range(choices=BIN_ANGLES))
    align: Union[bool, str] = field(default="auto", metadata=field_range(choices=("auto", True, False)))
    align_options: Optional[dict] = None
    seed: int = field(default=0, metadata=SEED)

    def check(self) -> None:
        """Refuse (ValueError naming the option and its value) options :func:`extract_curves` cannot use:
        a value of the wrong type or outside its field's range (the config's), and the combinations
        that do not go together."""
        check_options(self)
        if self.mode == "bins" and self.bin_width_deg > self.max_angle_deg:
            raise ValueError(f"bin_width_deg: expected a value ≤ max_angle_deg ({self.max_angle_deg}), "
                             f"got {self.bin_width_deg}")
        if self.mode == "pixels" and self.bin_angle != "mean":
            raise ValueError("bin_angle: 'center' needs mode='bins'")
        if self.align_options is not None and not isinstance(self.align_options, Mapping):
            raise ValueError("align_options: expected a mapping of align_capture options, "
                             f"got {type(self.align_options).__name__}")
