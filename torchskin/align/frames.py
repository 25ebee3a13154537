"""The frames of a light-stage capture as alignment sees them (conventions: Alignment): their names, the checks at the
door, the resampling, the failure criterion and the progress bar shared by the pair and flash steps."""
from __future__ import annotations

import sys

import torch
from torch import Tensor

from torchskin.align.invariants import specular_invariant
from torchskin.align.metrics import AlignmentError
from torchskin.geometry.warp import check_image

PAIRS = (("X", "Xc"), ("Y", "Yc"), ("Z", "Zc"))
REQUIRED = ("X", "Y", "Z", "Xc", "Yc", "Zc", "C")
FLASH = ("flash_cross", "flash_co")
FLASH_MODES = ("render", "skip")
# aligned frames are resampled bicubically: bilinear resampling blurs, and a blur of the shading
# reads as misalignment in E_P wherever a gradient frame is dark
INTERPOLATION = "bicubic"
# the variational flow's options between frames of one capture, under the caller's: no blur on
# small frames (their fine shading and silhouettes are signal, not noise; on the Yale face sample
# of the alignment tables σ 0.7 raised E_align by 38 %)
CAPTURE_FLOW = {"blur": 0.0}


def capture_flow_options(method: str, flow_options: dict) -> dict:
    """``method`` and the options of every flow between two frames of one capture."""
    if method != "variational":
        return dict(method=method, **flow_options)
    given = {k: v for k, v in flow_options.items() if v is not None or k not in CAPTURE_FLOW}
    return dict(method=method, **{**CAPTURE_FLOW, **given})


def check_frames(images: dict, mask: Tensor | None, flash: str) -> tuple[dict[str, Tensor], Tensor]:
    """The frames ``(B, 3, H, W)`` by name, checked (names, shapes, dtypes, NaN, all-black), and the
    mask ``(B, 1, H, W)`` (given, or C above 5 % of its maximum)."""
    if not isinstance(images, dict):
        raise TypeError(f"images: expected a dict of frames by name, got {type(images).__name__}")
    missing = [n for n in REQUIRED if n not in images]
    if missing:
        raise ValueError(f"images: missing frame(s) {missing}; a capture needs {list(REQUIRED)} "
                         f"(and optionally {list(FLASH)})")
    unknown = [n for n in images if n not in REQUIRED + FLASH]
    if unknown:
        raise ValueError(f"images: unknown frame name(s) {unknown}; expected {list(REQUIRED + FLASH)}")
    if flash not in FLASH_MODES:
        raise ValueError(f"flash: expected one of {FLASH_MODES}, got {flash!r}")
    ref = check_image(images["C"], "images['C']", channels=3)
    out = {}
    for name, img in images.items():
        check_image(img, f"images[{name!r}]", channels=3)
        if img.shape != ref.shape or img.dtype != ref.dtype:
            raise ValueError(f"images[{name!r}]: expected C's shape {tuple(ref.shape)} and dtype {ref.dtype}, "
                             f"got {tuple(img.shape)} {img.dtype}")
        if not bool((img.abs().flatten(1).amax(1) > 0).all()):
            raise ValueError(f"images[{name!r}]: an all-black frame cannot be aligned")
        out[name] = img
    return out, _mask(ref, mask)


def _mask(ref: Tensor, mask: Tensor | None) -> Tensor:
    B, _, H, W = ref.shape
    if mask is None:
        gray = ref.mean(1, keepdim=True)
        mask = gray > 0.05 * gray.flatten(1).amax(1)[:, None, None, None]
    else:
        if not isinstance(mask, Tensor) or mask.dim() != 4 or mask.shape[1] != 1 or mask.shape[2:] != (H, W) \
                or mask.shape[0] not in (1, B):
            raise ValueError(f"mask: expected shape ({B} or 1, 1, {H}, {W}), got "
                             f"{tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__}")
        mask = mask.to(ref.device).bool().expand(B, 1, H, W)
    if not bool(mask.flatten(1).any(1).all()):
        raise ValueError("mask: empty (no pixel of the subject)")
    return mask


def failed(before: AlignmentError, after: AlignmentError, flow: Tensor, max_error: float) -> Tensor:
    """``(B,)`` True where a frame's alignment failed: a non-finite flow, E_align after above
    ``max_error``, or an E_align that alignment made worse."""
    finite = torch.isfinite(flow).flatten(1).all(1)
    return ~finite | (after.e_align > max_error) | (after.e_align > before.e_align + 0.01)


def uv_norm(img: Tensor, source: Tensor) -> Tensor:
    """``(B, 1, H, W)`` magnitude of the specular-invariant UV plane (eq 4.16) for the SUV ``source``."""
    return torch.linalg.vector_norm(specular_invariant(img, source), dim=1, keepdim=True)


def progress_bar(total: int, progress: bool | None):
    """A tqdm bar over ``total`` steps, on by default on a terminal."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="align", disable=not (sys.stderr.isatty() if progress is None else progress))
