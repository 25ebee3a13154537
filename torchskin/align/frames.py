"""The frames of a light-stage capture as alignment sees them (conventions: Alignment): their names, the checks at the
door, the resampling, the failure criterion and the progress bar shared by the pair and flash steps."""
from __future__ import annotations

import sys

import torch
from torch import Tensor

from torchskin._checks import tiny
from torchskin.align.invariants import specular_invariant
from torchskin.align.metrics import AlignmentScores
from torchskin.capture.stage import FLASH, GRADIENTS
from torchskin.errors import InputError
from torchskin.geometry.warp import check_image, check_mask

PAIRS = (("X", "Xc"), ("Y", "Yc"), ("Z", "Zc"))
REQUIRED = GRADIENTS
FLASH_MODES = ("render", "skip")
# aligned frames are resampled bicubically: bilinear resampling blurs, and a blur of the shading
# reads as misalignment in E_P wherever a gradient frame is dark
INTERPOLATION = "bicubic"
# the variational flow's options between frames of one capture, under the caller's: no blur on
# small frames (their fine shading and silhouettes are signal, not noise; on the Yale face sample
# of the alignment tables σ 0.7 raised E_align by 38 %)
CAPTURE_FLOW = {"blur": 0.0}
# the optical flow's smallest frame
MIN_SIZE = 8


def capture_flow_options(method: str, flow_options: dict) -> dict:
    """``method`` and the options of every flow between two frames of one capture: for the variational
    method, its preset for frames lit by a gradient and ``CAPTURE_FLOW``, under the caller's options."""
    if method != "variational":
        return dict(method=method, **flow_options)
    given = {k: v for k, v in flow_options.items() if v is not None or k not in CAPTURE_FLOW}
    return dict(method=method, **{"preset": "gradient", **CAPTURE_FLOW, **given})


def check_frames(images: dict, mask: Tensor | None, flash: str) -> tuple[dict[str, Tensor], Tensor]:
    """The frames ``(B, 3, H, W)`` by name, checked (names, shapes, dtypes, NaN, constant frames, gray
    frames), and the mask ``(B, 1, H, W)`` (given, or C above 5 % of its maximum).

    Raises:
        InputError: missing, unknown or mismatched frames, NaN pixels, a constant (e.g. all-black)
            frame, a gray C, frames under 8 × 8 pixels, a bad or empty mask, an unknown ``flash``.
    """
    if not isinstance(images, dict):
        raise TypeError(f"images: expected a dict of frames by name, got {type(images).__name__}")
    missing = [n for n in REQUIRED if n not in images]
    if missing:
        raise InputError(f"images: missing frame(s) {missing}; a capture needs {list(REQUIRED)} "
                         f"(and optionally {list(FLASH)})")
    unknown = [n for n in images if n not in REQUIRED + FLASH]
    if unknown:
        raise InputError(f"images: unknown frame name(s) {unknown}; expected {list(REQUIRED + FLASH)}")
    if flash not in FLASH_MODES:
        raise InputError(f"flash: expected one of {FLASH_MODES}, got {flash!r}")
    ref = _checked_image(images["C"], "C")
    if min(ref.shape[-2:]) < MIN_SIZE:
        raise InputError(f"images['C']: expected frames of at least {MIN_SIZE} × {MIN_SIZE} pixels, got "
                         f"{ref.shape[-2]} × {ref.shape[-1]}")
    out = {}
    for name, img in images.items():
        img = _checked_image(img, name)
        if img.shape != ref.shape or img.dtype != ref.dtype:
            raise InputError(f"images[{name!r}]: expected C's shape {tuple(ref.shape)} and dtype {ref.dtype}, "
                             f"got {tuple(img.shape)} {img.dtype}")
        _check_texture(img, name)
        out[name] = img
    spread = (ref.amax(1) - ref.amin(1)).flatten(1).amax(1)
    if bool((spread <= tiny(ref) * ref.abs().flatten(1).amax(1)).any()):
        raise InputError("images['C']: a gray frame (R = G = B in every pixel): the complements are aligned "
                         "through illumination-invariant images (eq 4.7), which need color; expected RGB frames")
    return out, _mask(ref, mask)


def _checked_image(img, name: str) -> Tensor:
    try:
        return check_image(img, f"images[{name!r}]", channels=3)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _check_texture(img: Tensor, name: str) -> None:
    """Refuse a frame whose batch items are constant (all-black ones included): nothing to align."""
    flat = img.flatten(1)
    top, low = flat.amax(1), flat.amin(1)
    dead = (top - low) <= tiny(img) * flat.abs().amax(1).clamp_min(1)
    if not bool(dead.any()):
        return
    item = int(dead.nonzero()[0])
    which = f" (batch item {item})" if img.shape[0] > 1 else ""
    if float(flat[item].abs().amax()) == 0:
        raise InputError(f"images[{name!r}]: an all-black frame{which} cannot be aligned")
    raise InputError(f"images[{name!r}]: a constant frame{which} (every pixel {float(top[item]):.4g}) cannot be "
                     "aligned: expected a photograph of the subject")


def _mask(ref: Tensor, mask: Tensor | None) -> Tensor:
    if mask is None:
        gray = ref.mean(1, keepdim=True)
        mask = gray > 0.05 * gray.flatten(1).amax(1)[:, None, None, None]
    else:
        try:
            mask = check_mask(mask, ref, like=" like C")
        except ValueError as exc:
            raise InputError(str(exc)) from None
    if not bool(mask.flatten(1).any(1).all()):
        raise InputError("mask: empty (no pixel of the subject)")
    if not bool((mask & (ref.mean(1, keepdim=True) > 0)).flatten(1).any(1).all()):
        raise InputError("mask: no pixel of the subject is lit in C (the mask covers only black pixels)")
    return mask


def failed(before: AlignmentScores, after: AlignmentScores, flow: Tensor, max_error: float) -> Tensor:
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
