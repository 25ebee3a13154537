"""The optical flow's entry point: checks, the optional start (global stage or a given flow), the
local method, and the composition of the two."""
from __future__ import annotations

from torch import Tensor, nn

from torchskin.align.flow.checks import check_method, check_pair
from torchskin.align.flow.global_stage import global_flow
from torchskin.align.flow.opencv import opencv_flow
from torchskin.align.flow.solver import variational_flow
from torchskin.geometry.warp import check_flow, compose_flows, warp


def optical_flow(reference: Tensor, moving: Tensor, method: str = "variational", global_motion: str | None = None,
                 init: Tensor | None = None, mask: Tensor | None = None, **options) -> Tensor:
    """Dense flow with ``warp(moving, flow) ≈ reference`` (pixels; channel 0 = x right, 1 = y down).

    Args:
        reference: ``(B, ch, H, W)`` the frame to align to, finite, at least 8 × 8, not constant.
        moving: ``(B, ch, H, W)`` the frame that moved (same shape and dtype).
        method: ``"variational"`` (ours, torch, any device and dtype; option
            ``preset="same-light"|"relit"|"gradient"``, default same-light: see :func:`variational_flow`)
            or an OpenCV backend
            ``"dis"`` (option ``preset="ultrafast"|"fast"|"medium"``, default medium),
            ``"deepflow"``, ``"tvl1"``, ``"farneback"`` (CPU, 8-bit gray internally).
        global_motion: ``None``, ``"similarity"`` or ``"homography"``: estimate one global
            transform first (:func:`global_flow`) and start from it as from ``init``; needed for
            large rotations.
        init: ``(B, 2, H, W)`` a starting flow (any method; give either ``init`` or
            ``global_motion``). The moving frame is warped by it, the residual flow of that frame
            is estimated from rest (variational: with ``alpha_size=None`` unless given) and
            composed with it, so a good start is kept.
        mask: ``(B or 1, 1, H, W)`` where the data term counts (variational only; the smoothness
            term fills in the flow elsewhere). Pixels whose ``x + flow`` leaves the image never
            count in the data term either.
        **options: solver options (see :func:`variational_flow` and :class:`VariationalOptions`).

    Returns:
        ``(B, 2, H, W)`` flow in the inputs' dtype and device, without ``requires_grad``.

    Raises:
        ValueError: mismatched shapes or dtypes, NaN/Inf pixels, constant (e.g. all-black)
            frames, unknown method or options.

    Example:
        >>> import torch
        >>> g = torch.Generator().manual_seed(0)
        >>> moving = torch.nn.functional.interpolate(torch.rand(1, 3, 32, 32, generator=g), size=(64, 64),
        ...                                          mode="bicubic")
        >>> truth = torch.zeros(1, 2, 64, 64); truth[:, 0] = 1.5
        >>> ref = warp(moving, truth)                       # the scene moved 1.5 px to the left
        >>> flow = optical_flow(ref, moving)
        >>> (flow - truth)[:, :, 8:-8, 8:-8].norm(dim=1).mean() < 0.1
        tensor(True)
    """
    mask = check_pair(reference, moving, mask)
    check_method(method, global_motion, init=init, mask=mask)
    reference, moving = reference.detach(), moving.detach()
    if init is not None:
        check_flow(init, reference, "init")
        start = init.detach().to(reference.dtype)
    elif global_motion is not None:
        start = global_flow(reference, moving, global_motion)
    else:
        return _local_flow(reference, moving, method, mask, options)
    # the residual of the pre-warped frame from rest, composed with the start: a solver started
    # at a flow re-estimates it on its coarse levels and can lose it, the pre-warp cannot. The
    # residual of a given start is small and smooth: the full smoothness weight, not the one
    # lowered for large motion in small frames (alpha_size), keeps the noise out of it
    if method == "variational" and init is not None:
        options = {"alpha_size": None, **options}
    return compose_flows(start, _local_flow(reference, warp(moving, start), method, mask, options))


def _local_flow(reference: Tensor, moving: Tensor, method: str, mask: Tensor | None, options: dict) -> Tensor:
    if method == "variational":
        return variational_flow(reference, moving, mask=mask, **options)
    return opencv_flow(reference, moving, method, dict(options))


class OpticalFlow(nn.Module):
    """Module form of :func:`optical_flow` with fixed method and options; ``forward`` returns
    the flow and ``warp(moving, flow)`` (the latter differentiable in ``moving``)."""

    def __init__(self, method: str = "variational", global_motion: str | None = None, **options):
        super().__init__()
        self.method, self.global_motion, self.options = method, global_motion, options

    def forward(self, reference: Tensor, moving: Tensor, mask: Tensor | None = None) -> tuple[Tensor, Tensor]:
        flow = optical_flow(reference, moving, self.method, self.global_motion, mask=mask, **self.options)
        return flow, warp(moving, flow)
