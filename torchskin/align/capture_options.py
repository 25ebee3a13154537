"""What :func:`~torchskin.align.align_capture` is told besides the frames: how the gradient pairs'
flows are found and how the flash frames are aligned, each a small frozen object with documented
defaults, checked when it is made; and the same options given by their flat names (a config's
``align_options``, a command's flags) sorted into those objects.

Example:
    >>> FlashOptions(mode="skip").direction, PairOptions().global_motion
    ((0.0, 0.0, 1.0), 'rotation-search')
    >>> sorted(from_flat({"flash": "skip", "refine": 0, "max_error": 0.3, "levels": 3}).items())[0]
    ('flash', FlashOptions(mode='skip', direction=(0.0, 0.0, 1.0), source_color=(1.0, 1.0, 1.0), joint_steps=150))
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from torchskin.align.frames import FLASH_MODES
from torchskin.errors import InputError

__all__ = ["PairOptions", "FlashOptions", "from_flat"]

# flat name → (options object, its field); the rest of a flat mapping are align_capture's own
# keywords (OWN) or options of the optical flow
_FLAT = {"method": ("pairs", "method"), "global_motion": ("pairs", "global_motion"), "refine": ("pairs", "refine"),
         "flash": ("flash", "mode"), "flash_direction": ("flash", "direction"),
         "source_color": ("flash", "source_color"), "joint_steps": ("flash", "joint_steps")}
OWN = ("mask", "checker", "stage", "max_error", "progress")


@dataclass(frozen=True)
class PairOptions:
    """How each gradient pair is aligned (:func:`~torchskin.align.align_pair`).

    Attributes:
        method: the optical flow's method (default ``"variational"``, without its small-frame blur
            unless ``blur`` is in ``flow_options``: ``CAPTURE_FLOW``).
        global_motion: the start of each complement's flow: ``"rotation-search"`` (default),
            ``"similarity"``, ``"homography"`` or None (from rest).
        refine: alternation rounds after the first pass (default 1).
        flow_options: further options of :func:`~torchskin.align.optical_flow` (default none).
    """

    method: str = "variational"
    global_motion: str | None = "rotation-search"
    refine: int = 1
    flow_options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FlashOptions:
    """How the flash frames are aligned.

    Attributes:
        mode: ``"render"`` (default: align them to a rendering of the flash view) or ``"skip"``
            (leave them out).
        direction: direction towards the flash (camera frame, z towards the camera; default
            along the view).
        source_color: the flash's color in the LEDs' color space after the color transform (the
            SUV source; white LEDs: (1, 1, 1), the default).
        joint_steps: Adam steps of the joint flash optimization (default 150; 0: flow only).
    """

    mode: str = "render"
    direction: tuple = (0.0, 0.0, 1.0)
    source_color: tuple = (1.0, 1.0, 1.0)
    joint_steps: int = 150

    def __post_init__(self):
        if self.mode not in FLASH_MODES:
            raise InputError(f"flash: expected one of {FLASH_MODES}, got {self.mode!r}")
        try:
            direction = [float(v) for v in self.direction]
        except (TypeError, ValueError):
            direction = []
        if len(direction) != 3 or not all(abs(v) < float("inf") for v in direction) or not any(direction):
            raise InputError(f"flash_direction: expected three finite numbers, not all zero, got {self.direction!r}")
        if direction[2] <= 0:
            # the camera frame has z towards the camera: such a flash lights no surface the camera sees
            raise InputError(f"flash_direction: expected a direction towards the camera's side (z > 0), got "
                             f"{tuple(direction)}")


def from_flat(options: Mapping) -> dict:
    """``align_capture``'s keywords from options by their flat names: ``method``, ``global_motion``,
    ``refine`` (→ ``pairs``), ``flash`` (the mode), ``flash_direction``, ``source_color``,
    ``joint_steps`` (→ ``flash``), align_capture's own ``mask``, ``checker``, ``stage``,
    ``max_error``, ``progress``, and any other name as an option of the optical flow."""
    grouped: dict[str, dict] = {"pairs": {}, "flash": {}}
    own, flow = {}, {}
    for name, value in options.items():
        if name in _FLAT:
            group, key = _FLAT[name]
            grouped[group][key] = value
        elif name in OWN:
            own[name] = value
        else:
            flow[name] = value
    return {**own, "pairs": PairOptions(**grouped["pairs"], flow_options=flow),
            "flash": FlashOptions(**grouped["flash"])}
