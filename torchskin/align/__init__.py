"""Alignment of a capture (thesis §4.5, conventions: Alignment): warping, illumination-invariant images,
color transform, SUV projection, optical flow and alignment error; gradient pairs
(:mod:`~torchskin.align.pairs`), the flash step (:mod:`~torchskin.align.flash`), the chart
(:mod:`~torchskin.align.chart`), the result (:mod:`~torchskin.align.result`) and the whole
capture (:mod:`~torchskin.align.pipeline`)."""
from torchskin.geometry.warp import Warp, flow_valid_mask, warp
from torchskin.align.color import (ColorTransform, DegenerateColorsError, apply_color_transform,
                                   fit_color_transform)
from torchskin.align.flow import OpticalFlow, global_flow, optical_flow
from torchskin.align.invariants import (SUV, IlluminationInvariant, SpecularInvariant, illumination_invariant,
                                        specular_invariant, suv, suv_rotation)
from torchskin.align.metrics import (AlignmentScores, AlignmentErrorMetric, EndpointErrorMetric, alignment_error,
                                     endpoint_error)
from torchskin.align.checker import ColorChecker, ColorCheckerNotFoundError, find_color_checker
from torchskin.align.checker_file import CheckerFile, read_checker_file
from torchskin.align.frames import FLASH, INTERPOLATION, PAIRS
from torchskin.align.result import AlignedCapture
from torchskin.align.pairs import PairAlignment, align_pair
from torchskin.align.flash import FlashSettings
from torchskin.align.capture_options import FlashOptions, PairOptions
from torchskin.align.pipeline import align_capture

__all__ = ["Warp", "flow_valid_mask", "warp", "ColorTransform", "DegenerateColorsError", "apply_color_transform",
           "fit_color_transform", "OpticalFlow", "global_flow", "optical_flow", "SUV", "IlluminationInvariant",
           "SpecularInvariant", "illumination_invariant", "specular_invariant", "suv", "suv_rotation",
           "AlignmentScores", "AlignmentErrorMetric", "EndpointErrorMetric", "alignment_error", "endpoint_error",
           "ColorChecker", "ColorCheckerNotFoundError", "find_color_checker", "CheckerFile", "read_checker_file",
           "FLASH", "INTERPOLATION", "PAIRS", "AlignedCapture", "PairAlignment", "align_pair", "FlashSettings",
           "FlashOptions", "PairOptions", "align_capture"]
