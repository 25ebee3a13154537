"""Dense optical flow between two frames, in the warp convention of :mod:`torchskin.geometry.warp`.

``flow = optical_flow(reference, moving)`` satisfies ``warp(moving, flow) ≈ reference``.

``method="variational"`` is our own coarse-to-fine solver in torch (Brox et al. 2004 energy with
the practices of Sun et al. 2010): a Charbonnier data term on brightness *and* gradient
constancy, Charbonnier smoothness (edge-aware on frames below 256 px), linearised per warp and
solved by lagged-weight red-black SOR, with a 5 × 5 median filter of the flow after each level.
OpenCV has no differentiable, device-agnostic solver and kornia has none at all, hence the own
solver; kornia gives the pieces (``build_pyramid``, ``spatial_gradient``, ``remap``,
``median_blur``). Its options are :class:`VariationalOptions`. An optional global stage
(similarity or homography from ORB matches with RANSAC, refined by OpenCV's ECC) runs first, so
that large rotations (40°) are recovered.

The OpenCV backends (``"dis"``, ``"deepflow"``, ``"tvl1"``, ``"farneback"``) run on 8-bit gray
versions of the frames (channel mean, both frames scaled by the same range) and return the same
convention. They are not differentiable.

Gradients: the flow itself is estimated without autograd (an iterative solver with medians and
RANSAC; the returned tensor never has ``requires_grad``). What is differentiable is the final
warp: ``warp(moving, flow)`` carries gradients to ``moving`` and to ``flow`` (so a flow can be
refined by gradient descent from this estimate, as the flash alignment does).

Modules: :mod:`~torchskin.align.flow.checks` (the checks at the door),
:mod:`~torchskin.align.flow.global_stage` (:func:`global_flow`),
:mod:`~torchskin.align.flow.options` (:class:`VariationalOptions`, the presets and the defaults
by frame size), :mod:`~torchskin.align.flow.solver` (:func:`variational_flow`),
:mod:`~torchskin.align.flow.opencv` (the OpenCV backends), :mod:`~torchskin.align.flow.api`
(:func:`optical_flow`, :class:`OpticalFlow`) and :mod:`~torchskin.align.flow.warped_photos` (pairs of
real photographs warped by a known flow, some lit by a gradient, that measure it).
"""
from torchskin.align.flow.api import OpticalFlow, optical_flow
from torchskin.align.flow.checks import GLOBAL_MOTIONS, METHODS
from torchskin.align.flow.global_stage import global_flow
from torchskin.align.flow.opencv import DIS_PRESETS
from torchskin.align.flow.options import (BY_FRAME_SIZE, SMALL_FRAME, VARIATIONAL_DEFAULTS, VARIATIONAL_PRESETS,
                                          VariationalOptions)
from torchskin.align.flow.solver import PYRAMID_BLUR, variational_flow

__all__ = ["BY_FRAME_SIZE", "DIS_PRESETS", "GLOBAL_MOTIONS", "METHODS", "OpticalFlow", "PYRAMID_BLUR", "SMALL_FRAME",
           "VARIATIONAL_DEFAULTS", "VARIATIONAL_PRESETS", "VariationalOptions", "global_flow", "optical_flow",
           "variational_flow"]
