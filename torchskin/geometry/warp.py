"""Backward warping of images by a dense flow: ``warp(img, flow)(x) = img(x + flow(x))``.

Convention used by every part of ``torchskin.align``: flows are ``(B, 2, H, W)`` in pixels,
channel 0 is the x displacement (to the right, along W), channel 1 the y displacement (down,
along H); pixel centers sit at integer coordinates ``0 … W-1`` / ``0 … H-1``. A flow estimated by
:func:`torchskin.align.optical_flow` satisfies ``warp(moving, flow) ≈ reference``.
"""
from __future__ import annotations

import torch
from kornia.geometry.transform import remap
from torch import Tensor, nn

from torchskin._checks import check_finite

PADDING = ("border", "zeros", "reflection")
MODES = ("bilinear", "nearest", "bicubic")


def check_image(img: Tensor, name: str, channels: int | None = None) -> Tensor:
    """Refuse anything but a finite floating ``(B, ch, H, W)`` tensor (``ch == channels`` if given)."""
    if not isinstance(img, Tensor):
        raise TypeError(f"{name}: expected a tensor (B, ch, H, W), got {type(img).__name__}")
    if img.dim() != 4:
        raise ValueError(f"{name}: expected shape (B, ch, H, W), got {tuple(img.shape)}")
    if not img.is_floating_point():
        raise TypeError(f"{name}: expected a floating tensor, got {img.dtype}")
    if channels is not None and img.shape[1] != channels:
        raise ValueError(f"{name}: expected {channels} channels (B, {channels}, H, W), "
                         f"got {img.shape[1]} in shape {tuple(img.shape)}")
    return check_finite(img, name)


def check_flow(flow: Tensor, img: Tensor, name: str = "flow") -> Tensor:
    """``flow`` must be a finite ``(B, 2, H, W)`` tensor matching ``img``'s batch and size."""
    check_image(flow, name, channels=2)
    B, _, H, W = img.shape
    if flow.shape[0] != B or flow.shape[2:] != img.shape[2:]:
        raise ValueError(f"{name}: expected shape ({B}, 2, {H}, {W}) to match the image, "
                         f"got {tuple(flow.shape)}")
    return flow


def check_mask(mask, img: Tensor, name: str = "mask", *, like: str = "", nonempty: bool = False) -> Tensor:
    """``mask``, a ``(B or 1, 1, H, W)`` tensor matching ``img`` ``(B, ch, H, W)``, as a bool
    ``(B, 1, H, W)`` on ``img``'s device; ``nonempty`` refuses a batch item with no pixel set.
    ``like`` is added to the expected shape in the error (e.g. ``" like C"``)."""
    B, _, H, W = img.shape
    if not isinstance(mask, Tensor) or mask.dim() != 4 or mask.shape[1] != 1 or \
            mask.shape[2:] != img.shape[2:] or mask.shape[0] not in (1, B):
        batch = "1" if B == 1 else f"{B} or 1"
        raise ValueError(f"{name}: expected shape ({batch}, 1, {H}, {W}){like}, "
                         f"got {tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__}")
    mask = mask.to(device=img.device).bool().expand(B, 1, H, W)
    empty = ~mask.flatten(1).any(1)
    if nonempty and bool(empty.any()):
        raise ValueError(f"{name}: empty for batch item(s) {empty.nonzero().flatten().tolist()}")
    return mask


def pixel_grid(flow: Tensor) -> tuple[Tensor, Tensor]:
    """Pixel coordinates ``(xs, ys)``, each ``(H, W)``, in ``flow``'s dtype and device."""
    H, W = flow.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(H, dtype=flow.dtype, device=flow.device),
                            torch.arange(W, dtype=flow.dtype, device=flow.device), indexing="ij")
    return xs, ys


def warp(img: Tensor, flow: Tensor, padding: str = "border", mode: str = "bilinear", *, check: bool = True) -> Tensor:
    """Sample ``img`` at ``x + flow(x)``: ``out(x) = img(x + flow(x))``.

    Differentiable in ``img`` and ``flow`` (bilinear interpolation: the gradient in ``flow`` is
    the local image slope, piecewise constant between pixel centers). Where ``x + flow(x)`` leaves
    the image, ``padding`` decides the value: ``"border"`` (default) repeats the nearest edge
    pixel, ``"zeros"`` gives 0, ``"reflection"`` mirrors; :func:`flow_valid_mask` tells which
    output pixels were sampled inside the image. The input is never modified.

    Args:
        img: ``(B, ch, H, W)`` floating, finite.
        flow: ``(B, 2, H, W)`` pixels, channel 0 = x (right), 1 = y (down); ``img``'s dtype.
        padding: ``"border" | "zeros" | "reflection"``.
        mode: interpolation, ``"bilinear" | "nearest" | "bicubic"``.
        check: ``False`` skips the checks of ``img`` and ``flow`` (for a loop that warps its own
            output, its inputs checked once before it).

    Returns:
        ``(B, ch, H, W)`` warped image.

    Example:
        >>> img = torch.arange(12.).reshape(1, 1, 3, 4)
        >>> flow = torch.zeros(1, 2, 3, 4); flow[:, 0] = 1.0   # sample one pixel to the right
        >>> warp(img, flow)[0, 0]
        tensor([[ 1.,  2.,  3.,  3.],
                [ 5.,  6.,  7.,  7.],
                [ 9., 10., 11., 11.]])
    """
    if check:
        _check_warp(img, flow, padding, mode)
    xs, ys = pixel_grid(flow)
    return remap(img, xs + flow[:, 0], ys + flow[:, 1], mode=mode, padding_mode=padding,
                 align_corners=True)


def _check_warp(img: Tensor, flow: Tensor, padding: str, mode: str) -> None:
    check_image(img, "img")
    check_flow(flow, img)
    if flow.dtype != img.dtype or flow.device != img.device:
        raise ValueError(f"flow: expected dtype {img.dtype} on {img.device} like img, "
                         f"got {flow.dtype} on {flow.device}")
    if padding not in PADDING:
        raise ValueError(f"padding: expected one of {PADDING}, got {padding!r}")
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")


def flow_valid_mask(flow: Tensor) -> Tensor:
    """``(B, 1, H, W)`` bool: True where ``x + flow(x)`` lies inside the image (within the
    outermost pixel centers), i.e. where :func:`warp` used real samples rather than padding.

    Example:
        >>> flow = torch.zeros(1, 2, 2, 3); flow[:, 0] = 1.5
        >>> flow_valid_mask(flow)[0, 0]
        tensor([[ True, False, False],
                [ True, False, False]])
    """
    check_image(flow, "flow", channels=2)
    H, W = flow.shape[-2:]
    xs, ys = pixel_grid(flow)
    x, y = xs + flow[:, 0], ys + flow[:, 1]
    return ((x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)).unsqueeze(1)


class Warp(nn.Module):
    """Module form of :func:`warp`.

    Example:
        >>> img = torch.rand(2, 3, 8, 8)
        >>> Warp()(img, torch.zeros(2, 2, 8, 8)).allclose(img, atol=1e-6)
        True
    """

    def __init__(self, padding: str = "border", mode: str = "bilinear"):
        super().__init__()
        self.padding, self.mode = padding, mode

    def forward(self, img: Tensor, flow: Tensor) -> Tensor:
        return warp(img, flow, padding=self.padding, mode=self.mode)


def compose_flows(first: Tensor, second: Tensor) -> Tensor:
    """The flow ``(B, 2, H, W)`` of ``warp(warp(m, first), second)``: ``second(x) + first(x + second(x))``.

    Example:
        >>> a, b = torch.full((1, 2, 4, 4), 1.0), torch.full((1, 2, 4, 4), 0.5)
        >>> compose_flows(a, b)[0, :, 1, 1].tolist()
        [1.5, 1.5]
    """
    return second + warp(first, second)
