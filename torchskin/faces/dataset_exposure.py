"""Bringing a subject's frames to one exposure from their EXIF tags (``dataset.yaml``'s ``exposure``).

A frame's pixels scale with time · ISO / f². Frames are scaled to ``flash_cross``'s exposure
(``exposure: normalize``, the default) or frames of differing exposure are refused (``refuse``).
Either way the tags that matter must be on every frame: a tag that some frame carries and
another lacks leaves the two frames' exposures unknown to each other, and is refused; a tag no
frame carries is taken to be the same on all (a lens that writes no FNumber).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

from ..data.images import EXPOSURE_TAGS, FrameError, read_exposure_tags
from ..errors import DatasetError

EXPOSURE_MODES = ("normalize", "refuse")
_UNITS = {"time": "{:g} s", "iso": "ISO {:g}", "f_number": "f/{:g}"}


def _describe(tags: Mapping[str, float]) -> str:
    return " ".join(_UNITS[k].format(v) for k, v in tags.items())


def _value(tags: Mapping[str, float]) -> float:
    return tags.get("time", 1.0) * tags.get("iso", 1.0) / tags.get("f_number", 1.0) ** 2


def exposure_factors(subject: str, files: Mapping[str, Path], mode: str = "normalize") -> dict[str, float]:
    """Image frame name → the factor that brings its pixels to ``flash_cross``'s exposure (empty
    when no frame carries an exposure tag).

    Args:
        files: the subject's image frames (name → path; not its maps), ``flash_cross`` among them.
        mode: ``"normalize"`` or ``"refuse"`` (frames of differing exposure are an error).

    Raises:
        DatasetError: a frame without a tag another frame carries; under ``"refuse"`` differing
            exposures; a frame whose header declares too many pixels.
    """
    tags = {}
    for name, path in files.items():
        try:
            tags[name] = read_exposure_tags(path)
        except FrameError as exc:
            raise DatasetError(exc.problem, subject, path) from None
    used = [t for t in EXPOSURE_TAGS if any(t in v for v in tags.values())]
    if not used:
        return {}
    lacking = {n: [t for t in used if t not in v] for n, v in tags.items()}
    lacking = {n: missing for n, missing in lacking.items() if missing}
    if lacking:
        listed = "; ".join(f"{n} has no {', '.join(missing)} tag" for n, missing in lacking.items())
        tagged = [n for n in tags if n not in lacking]
        raise DatasetError(f"frames of mixed EXIF exposure tags ({listed}; {', '.join(tagged) or 'other frames'} "
                           f"carry them): their exposures cannot be compared; tag every frame, or none",
                           subject, files[next(iter(lacking))])
    ref = tags["flash_cross"]
    factors = {n: _value(ref) / _value(v) for n, v in tags.items()}
    differ = [n for n, f in factors.items() if abs(f - 1) > 1e-6]
    if differ and mode == "refuse":
        listed = ", ".join(f"{n} {_describe(tags[n])}" for n in differ)
        raise DatasetError(f"frames of differing EXIF exposure ({listed}; flash_cross: {_describe(ref)}) and "
                           "dataset.yaml says exposure: refuse", subject, files[differ[0]])
    return factors
