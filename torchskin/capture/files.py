"""A capture on disk: a folder of frames ``X, Y, Z, Xc, Yc, Zc, C, flash_cross[, flash_co]`` (PNG,
TIFF, JPEG, RAW or ``.npy``, read by :func:`torchskin.data.images.read_image`) and the light stage
named by a word or a file of LED directions."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ..data.images import RAW_SUFFIXES, read_exposure, read_image
from ..errors import InputError
from .stage import FRAMES, GRADIENTS, LightStage

SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".npy") + RAW_SUFFIXES


def load_stage(spec: str) -> LightStage | None:
    """The light stage named by ``spec``: ``"none"`` (None), ``"dome"`` (the thesis's 40-LED dome),
    ``"ideal"`` (continuous full-sphere gradients), or a ``.npy``/text file of LED directions
    ``(N ≥ 3, 3)`` in the camera frame (lengths are normalized; each LED stands for an equal share of
    the half sphere).

    Example:
        >>> load_stage("dome").led_directions.shape, load_stage("none")
        (torch.Size([40, 3]), None)
    """
    if spec == "none":
        return None
    if spec == "dome":
        return LightStage.dome()
    if spec == "ideal":
        return LightStage.ideal()
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"stage: expected 'none', 'dome', 'ideal' or a file of LED directions, got {spec!r}")
    try:
        dirs = np.load(path) if path.suffix.lower() == ".npy" else np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"stage: {path} is not a readable array of LED directions ({exc})") from None
    dirs = torch.as_tensor(np.asarray(dirs, dtype=np.float64))
    if dirs.dim() != 2 or dirs.shape[1] != 3 or dirs.shape[0] < 3:
        raise InputError(f"stage: {path}: expected LED directions of shape (N ≥ 3, 3), got {tuple(dirs.shape)}")
    if not bool(torch.isfinite(dirs).all()):
        raise InputError(f"stage: {path}: NaN or infinite LED direction(s) in row(s) "
                         f"{torch.nonzero(~torch.isfinite(dirs).all(1)).flatten().tolist()}")
    norms = torch.linalg.vector_norm(dirs, dim=1, keepdim=True)
    if bool((norms < 1e-9).any()):
        raise InputError(f"stage: {path}: a zero-length LED direction")
    if not bool((dirs[:, 2] > 0).any()):
        raise InputError(f"stage: {path}: every LED faces away from the camera (z ≤ 0; the camera frame has z "
                         "towards the camera): they light no visible surface")
    # each LED stands for an equal share of the half sphere; the scale cancels in the flash's fitted scale
    return LightStage(dirs / norms, 2 * math.pi / dirs.shape[0])


def find_frame(folder: Path, name: str) -> Path | None:
    """The file of frame ``name`` in ``folder`` (one of :data:`SUFFIXES`), None when there is none;
    a frame stored twice (``Yc.png`` beside ``Yc.npy``) is an error."""
    found = [folder / f"{name}{s}" for s in SUFFIXES if (folder / f"{name}{s}").is_file()]
    if len(found) > 1:
        raise InputError(f"capture: {folder}: frame {name!r} is stored twice ({', '.join(p.name for p in found)})")
    return found[0] if found else None


class CaptureFrames(dict):
    """The frames of a capture by name (a dict of ``(1, 3, H, W)`` tensors), with
    ``exposure_factors``: frame name → the factor its pixels were scaled by to bring it to the
    reference frame's EXIF exposure (empty when no frame carries exposure tags)."""

    def __init__(self, frames: dict, exposure_factors: dict[str, float]):
        super().__init__(frames)
        self.exposure_factors = dict(exposure_factors)


def exposure_factors(files: dict[str, Path]) -> dict[str, float]:
    """Frame name → the factor that brings it to the EXIF exposure (time · ISO / f²) of
    ``flash_cross``, else of ``C``; empty when no frame is tagged.

    Raises:
        InputError: some frames carry the exposure tags and others do not (their exposures cannot
            be put on one scale).
    """
    exposures = {name: read_exposure(path) for name, path in files.items()}
    tagged = [n for n, e in exposures.items() if e is not None]
    if not tagged:
        return {}
    untagged = [n for n, e in exposures.items() if e is None]
    if untagged:
        folder = next(iter(files.values())).parent
        raise InputError(f"capture: {folder}: frame(s) {', '.join(tagged)} carry EXIF exposure tags (time, ISO, "
                         f"f-number) and {', '.join(untagged)} do not: expected the tags on every frame or on none")
    ref = exposures["flash_cross" if "flash_cross" in exposures else "C"]
    return {name: ref.value / e.value for name, e in exposures.items()}


def load_capture(folder, dtype: torch.dtype = torch.float64) -> CaptureFrames:
    """The frames of a capture folder as ``(1, 3, H, W)`` tensors of linear light by name (RGB; ``.npy``
    frames are ``(H, W, 3)`` floats; images are decoded by their bit depth, 8-bit files as sRGB, 16-bit
    ones as linear, :func:`torchskin.data.images.read_image`). Frames with EXIF exposure tags are
    scaled to one exposure, as :func:`torchskin.faces.load_dataset` does (:func:`exposure_factors`;
    the factors are the result's ``exposure_factors``).

    Raises:
        FileNotFoundError: no such folder, or a gradient frame missing.
        FrameError: an unreadable frame, or one that is not RGB.
        InputError: frames of different sizes, or EXIF exposure tags on some frames only.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"capture: {folder} is not a folder")
    files = {name: path for name in FRAMES if (path := find_frame(folder, name)) is not None}
    missing = [n for n in GRADIENTS if n not in files]
    if missing:
        raise FileNotFoundError(f"capture: {folder} lacks frame(s) {missing} (as {'/'.join(SUFFIXES)})")
    factors = exposure_factors(files)
    frames = {name: read_image(path, dtype, channels=(3,)).unsqueeze(0) for name, path in files.items()}
    H, W = frames["C"].shape[-2:]
    for name, frame in frames.items():
        if frame.shape[-2:] != (H, W):
            raise InputError(f"capture: {files[name]}: {frame.shape[-2]} × {frame.shape[-1]} pixels, expected "
                             f"C's {H} × {W} ({files['C'].name})")
    return CaptureFrames({n: f * factors[n] for n, f in frames.items()} if factors else frames, factors)
