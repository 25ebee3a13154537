"""The checks at the door of the optical flow: the frame pair, its mask, the method and its start."""
from __future__ import annotations

from torch import Tensor

from torchskin._checks import tiny
from torchskin.geometry.warp import check_image, check_mask

METHODS = ("variational", "dis", "deepflow", "tvl1", "farneback")
GLOBAL_MOTIONS = (None, "similarity", "homography")


def check_pair(reference: Tensor, moving: Tensor, mask: Tensor | None) -> Tensor | None:
    """Refuse frames ``(B, ch, H, W)`` of different shapes or dtypes, under 8 × 8 pixels or constant;
    return the mask as a bool ``(B, 1, H, W)`` (None when not given)."""
    check_image(reference, "reference")
    check_image(moving, "moving")
    if moving.shape != reference.shape:
        raise ValueError(f"moving: expected the reference's shape {tuple(reference.shape)}, "
                         f"got {tuple(moving.shape)}")
    if moving.dtype != reference.dtype:
        raise ValueError(f"moving: expected dtype {reference.dtype} like reference, got {moving.dtype}")
    H, W = reference.shape[-2:]
    if min(H, W) < 8:
        raise ValueError(f"reference: expected frames of at least 8 × 8 pixels, got {H} × {W}")
    for name, img in (("reference", reference), ("moving", moving)):
        flat = img.flatten(1)
        dead = (flat.amax(1) - flat.amin(1)) <= tiny(img) * flat.abs().amax(1).clamp_min(1)
        if bool(dead.any()):
            raise ValueError(f"{name}: batch item(s) {dead.nonzero().flatten().tolist()} are constant "
                             "(e.g. an all-black frame): no texture, the flow is undefined")
    return None if mask is None else check_mask(mask, reference)


def check_method(method: str, global_motion: str | None, *, init: Tensor | None, mask: Tensor | None) -> None:
    """Refuse an unknown ``method`` or ``global_motion``, both a start flow ``init`` and a global
    stage, and a mask for a method that cannot use one."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if global_motion not in GLOBAL_MOTIONS:
        raise ValueError(f"global_motion: expected one of {GLOBAL_MOTIONS}, got {global_motion!r}")
    if init is not None and global_motion is not None:
        raise ValueError("init: give either init or global_motion, not both")
    if method != "variational" and mask is not None:
        raise ValueError(f"mask: only the variational method takes it, not {method!r}")
