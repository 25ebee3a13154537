"""Synthetic subject motion for a rendered capture, with ground-truth flows in the warp
convention (``warp(moving, flow) ≈ reference``) so that estimated flows compare like with like."""
from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F
from torch import Tensor

from torchskin.geometry.warp import check_image, pixel_grid, warp
from torchskin.capture.rig import Capture, sensor_noise
from torchskin.capture.stage import flash_falloff_map

KINDS = ("rigid", "nonrigid")


def _rigid(angle: Tensor, shift: Tensor, H: int, W: int, dtype) -> Tensor:
    """Flow ``(B, 2, H, W)`` of a rotation by ``angle (B,)`` (radians, clockwise on screen with y down)
    about the image center followed by a shift ``(B, 2)``: f(x) = R(x − c) + c + t − x."""
    xs, ys = pixel_grid(torch.zeros(1, 2, H, W, dtype=dtype))
    return _rigid_at(angle, shift, xs - (W - 1) / 2, ys - (H - 1) / 2)


def _rigid_at(angle: Tensor, shift: Tensor, x0: Tensor, y0: Tensor) -> Tensor:
    """:func:`_rigid`'s flow ``(B, 2, *x0.shape)`` at the pixels ``x0``, ``y0`` (relative to the center)."""
    c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    fx = c * x0 - s * y0 - x0 + shift[:, 0, None, None]
    fy = s * x0 + c * y0 - y0 + shift[:, 1, None, None]
    return torch.stack((fx, fy), 1)


def _corners(H: int, W: int, dtype) -> tuple[Tensor, Tensor]:
    """The four corner pixels ``(1, 4)`` relative to the center, computed as :func:`_rigid` computes them."""
    xs = torch.tensor([[0.0, W - 1, 0.0, W - 1]], dtype=dtype)
    ys = torch.tensor([[0.0, 0.0, H - 1, H - 1]], dtype=dtype)
    return xs - (W - 1) / 2, ys - (H - 1) / 2


def _largest(flow: Tensor) -> Tensor:
    return torch.linalg.vector_norm(flow, dim=1).flatten(1).amax(1)


def motion_flow(kind: str, magnitude: float, batch: int, height: int, width: int, generator: torch.Generator,
                dtype=torch.float64) -> Tensor:
    """A random smooth flow ``(batch, 2, height, width)`` whose largest displacement is ``magnitude`` px.

    ``"rigid"``: a rotation about the image center and a shift (both random, the rotation
    moving the image corners by up to about as much as the shift); ``"nonrigid"``: a bicubic
    interpolation of random displacements on a 4 × 4 grid.

    Example:
        >>> f = motion_flow("rigid", 3.0, 2, 16, 20, torch.Generator().manual_seed(0))
        >>> tuple(f.shape), round(float(f.norm(dim=1).amax()), 6)
        ((2, 2, 16, 20), 3.0)
    """
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    if magnitude < 0:
        raise ValueError(f"magnitude: expected ≥ 0 pixels, got {magnitude}")
    if magnitude == 0:
        return torch.zeros(batch, 2, height, width, dtype=dtype)
    if kind == "rigid":
        shift = torch.rand(batch, 2, generator=generator, dtype=dtype) * 2 - 1
        angle = (torch.rand(batch, generator=generator, dtype=dtype) * 2 - 1) / (0.5 * math.hypot(height, width))
        # scale rotation and shift together until the largest displacement is the magnitude; |f| is
        # the norm of an affine map of x, convex, so its largest value on the image is at a corner pixel
        corners = _corners(height, width, dtype)
        scale = torch.full((batch,), float(magnitude), dtype=dtype)
        for _ in range(50):
            checked = scale
            largest = _largest(_rigid_at(angle * checked, shift * checked[:, None], *corners))
            if bool(((largest - magnitude).abs() < 1e-9 * max(1.0, magnitude)).all()):
                break
            scale = checked * magnitude / largest
        return _rigid(angle * checked, shift * checked[:, None], height, width, dtype)
    coarse = torch.rand(batch, 2, 4, 4, generator=generator, dtype=dtype) * 2 - 1
    flow = F.interpolate(coarse, size=(height, width), mode="bicubic", align_corners=True)
    return flow * (magnitude / _largest(flow))[:, None, None, None]


def invert_flow(flow: Tensor, iterations: int = 40) -> Tensor:
    """The flow g with ``warp(warp(img, g), flow) ≈ img``: g(y) = −flow(y + g(y)), by fixed-point
    iteration (converges for smooth flows whose Jacobian stays below 1; exact for a shift).

    Example:
        >>> f = torch.zeros(1, 2, 4, 4); f[:, 0] = 1.5
        >>> bool(torch.allclose(invert_flow(f), -f))
        True
    """
    check_image(flow, "flow", channels=2)
    g = -flow
    for _ in range(iterations):
        g = -warp(flow, g, check=False)               # finite in, finite out: checked once, above
    return g


def _move_under_falloff(img: Tensor, inverse: Tensor, falloff, capture: Capture, chart: Tensor | None) -> Tensor:
    """A flash frame ``img = M (I · fall) + b`` (b over the lit pixels,
    :func:`~torchskin.capture.render_capture`) moved to ``M (warp(I) · fall) + b``: the fall-off is a
    scalar per pixel, so it commutes with M."""
    _, ch, H, W = img.shape
    fall = flash_falloff_map(H, W, falloff, img.dtype, img.device)
    transform = capture.truth.get("flash_transform")
    offset = torch.zeros(ch, dtype=img.dtype, device=img.device) if transform is None else \
        torch.as_tensor(transform[1], dtype=img.dtype, device=img.device)
    lit = capture.mask.to(img.dtype)
    if chart is not None:
        lit = torch.maximum(lit, chart.to(img.dtype))
    shift = offset[None, :, None, None]
    return warp((img - shift * lit) / fall, inverse, mode="bicubic") * fall + shift * warp(lit, inverse, mode="bicubic")


def move_capture(capture: Capture, kind: str = "rigid", magnitude: float | tuple[float, float] = 2.0,
                 seed: int = 0, frames=None, angle: float | None = None, read_noise: float = 0.0,
                 shot_noise: float = 0.0) -> Capture:
    """Move every frame of a capture but ``C`` (the reference) and record the ground truth.

    The subject moves between frames: the point at x in ``C`` is at x + flow(x) in a moved
    frame, so ``warp(moved, flow) ≈ frame at rest`` (:func:`torchskin.align.warp`, border
    padding) and ``capture.flow[name]`` holds that flow (warp convention, pixels, channel 0 = x
    right, 1 = y down). The mask stays in ``C``'s frame. Noise: render the capture without
    noise and give ``read_noise``/``shot_noise`` here, so the moved frames carry fresh noise
    (warping noise would smooth it). A rendered color chart (``truth["checker"]``) stays where
    it is: it stands on the rig, not on the subject. So does the flash's fall-off
    (``truth["flash_falloff"]``): the flash sits on the camera, so a moved flash frame is the
    subject moved under the rest fall-off map, not the lit frame moved with it.

    Args:
        capture: a :class:`~torchskin.capture.Capture` (e.g. from ``render_capture``); not modified.
        kind: ``"rigid"`` (rotation about the center + shift) or ``"nonrigid"`` (smooth field).
        magnitude: largest displacement per frame in pixels, or ``(lo, hi)``: each frame's
            drawn uniformly in that range.
        seed: all randomness (flows, noise).
        frames: names to move (default every frame but ``C``).
        angle: with ``kind="rigid"``, a fixed rotation in degrees (clockwise on screen) about
            the image center and no shift, instead of a random motion of ``magnitude``.
        read_noise, shot_noise: sensor noise added to every frame after the motion.

    Returns:
        A new :class:`Capture`; ``truth["motion"]`` records the arguments.

    Example:
        >>> from torchskin.capture import LightStage, render_capture
        >>> n = torch.zeros(1, 3, 24, 24, dtype=torch.float64); n[:, 2] = 1
        >>> cap = render_capture(LightStage.ideal(), n, torch.rand(1, 3, 24, 24, dtype=torch.float64))
        >>> moved = move_capture(cap, "rigid", magnitude=2.0)
        >>> float(moved.flow["C"].abs().max()), round(float(moved.flow["X"].norm(dim=1).max()), 6)
        (0.0, 2.0)
    """
    frames, (lo, hi) = _check_motion(capture, kind, magnitude, frames, angle)
    g = torch.Generator().manual_seed(seed)
    images, flows = dict(capture.images), {k: v.clone() for k, v in capture.flow.items()}
    labels = capture.truth.get("checker")
    chart = None if labels is None else (labels != -1)
    for name in frames:
        img = capture.images[name]
        B, _, H, W = img.shape
        if angle is not None:
            a = torch.full((B,), math.radians(angle), dtype=img.dtype)
            flow = _rigid(a, torch.zeros(B, 2, dtype=img.dtype), H, W, img.dtype)
        else:
            m = lo + (hi - lo) * float(torch.rand((), generator=g, dtype=torch.float64))
            flow = motion_flow(kind, m, B, H, W, g, img.dtype)
        flow = flow.to(img.device)
        images[name], flows[name] = _moved_frame(capture, name, flow, chart), flow
    images = sensor_noise(images, read_noise, shot_noise, g)
    truth = dict(capture.truth)
    truth["motion"] = {"kind": kind, "magnitude": magnitude, "seed": seed, "frames": frames, "angle": angle,
                       "read_noise": read_noise, "shot_noise": shot_noise}
    return dataclasses.replace(capture, images=images, flow=flows, truth=truth)


def _check_motion(capture, kind: str, magnitude, frames, angle) -> tuple[tuple[str, ...], tuple[float, float]]:
    """The names of the frames to move and the range of their displacements, checked."""
    if not isinstance(capture, Capture):
        raise TypeError(f"capture: expected a Capture, got {type(capture).__name__}")
    frames = tuple(n for n in capture.images if n != "C") if frames is None else tuple(frames)
    missing = [n for n in frames if n not in capture.images]
    if missing:
        raise KeyError(f"frames: {missing} not in the capture (it has {sorted(capture.images)})")
    lo, hi = (magnitude, magnitude) if isinstance(magnitude, (int, float)) else map(float, magnitude)
    if not 0 <= lo <= hi:
        raise ValueError(f"magnitude: expected pixels ≥ 0 or a range (lo ≤ hi), got {magnitude}")
    if angle is not None and kind != "rigid" and frames:
        raise ValueError(f"angle: a fixed rotation needs kind='rigid', got {kind!r}")
    return frames, (lo, hi)


def _moved_frame(capture: Capture, name: str, flow: Tensor, chart: Tensor | None) -> Tensor:
    """The frame ``name`` moved along ``flow`` (flash frames under the rest fall-off); a chart stays still."""
    img = capture.images[name]
    inverse = invert_flow(flow)
    falloff = capture.truth.get("flash_falloff", 0.0)
    if name.startswith("flash") and (isinstance(falloff, Tensor) or falloff != 0):
        moved = _move_under_falloff(img, inverse, falloff, capture, chart)
    else:
        moved = warp(img, inverse, mode="bicubic")
    if chart is not None:
        moved = torch.where(chart.to(img.device), img, moved)
    return moved
