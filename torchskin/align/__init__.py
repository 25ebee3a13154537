"""Alignment of a capture (thesis §4.5, SPEC §8): warping, illumination-invariant images,
colour transform, SUV projection, optical flow and alignment error."""
from torchskin.align.warp import Warp, flow_valid_mask, warp
from torchskin.align.colour import ColourTransform, apply_colour_transform, fit_colour_transform
from torchskin.align.flow import OpticalFlow, global_flow, optical_flow
from torchskin.align.invariants import (SUV, IlluminationInvariant, SpecularInvariant, illumination_invariant,
                                        specular_invariant, suv, suv_rotation)
from torchskin.align.metrics import (AlignmentError, AlignmentErrorMetric, EndpointError, alignment_error,
                                     endpoint_error)
