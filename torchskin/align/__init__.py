"""Alignment of a capture (thesis §4.5, SPEC §8): warping, illumination-invariant images,
colour transform, SUV projection, optical flow and alignment error."""
from torchskin.align.warp import Warp, flow_valid_mask, warp
