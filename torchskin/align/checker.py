"""Find a colour checker in a photograph and measure its patches (input to eqs 4.9–4.13).

Detection is OpenCV's ``cv2.mcc`` (opencv-contrib, the classical detector: no network, works
offline), which finds the chart's patches under perspective and orders them against the
chart's reference colours. The patch means are then taken from the caller's floating image
(not OpenCV's 8-bit copy), over the inner half of each detected patch.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor

from torchskin.align.warp import check_image

# grids cv2.mcc knows, by (rows, cols)
CHARTS = {(4, 6): cv2.mcc.MCC24, (3, 6): cv2.mcc.VINYL18, (10, 14): cv2.mcc.SG140}


class NoColourCheckerFound(ValueError):
    """Raised when no colour checker of the requested grid is visible in the image."""


@dataclass(frozen=True)
class ColourChecker:
    """A detected chart: ``means (rows·cols, ch)`` patch means in reading order (row by row,
    the chart's first patch first, e.g. 'dark skin' … 'black' for the 24-patch chart),
    ``centres (rows·cols, 2)`` patch centres in pixels (x, y), ``corners (4, 2)`` of the chart."""

    means: Tensor
    centres: Tensor
    corners: Tensor


def _to_bgr8(img: Tensor) -> np.ndarray:
    """Linear RGB → 8-bit sRGB BGR for the detector (scaled so the 99.5th percentile is white)."""
    a = img.detach().cpu().double().permute(1, 2, 0).numpy()
    hi = float(np.percentile(a, 99.5))
    a = np.clip(a / (hi if hi > 0 else 1.0), 0, 1)
    srgb = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
    return np.ascontiguousarray((srgb[..., ::-1] * 255 + 0.5).astype(np.uint8))


def find_colour_checker(img: Tensor, rows: int = 4, cols: int = 6) -> ColourChecker:
    """Locate a ``rows × cols`` colour checker in one photograph and return its patch means.

    Args:
        img: ``(1, 3, H, W)`` or ``(3, H, W)`` linear RGB (any scale), finite.
        rows, cols: the chart's grid: 4 × 6 (the 24-patch ColorChecker), 3 × 6 (Vinyl 18)
            or 10 × 14 (ColorChecker SG).

    Returns:
        :class:`ColourChecker`.

    Raises:
        NoColourCheckerFound: no such chart in the image.
        ValueError: not an RGB image, NaN pixels, or a grid cv2.mcc does not know.
    """
    if isinstance(img, Tensor) and img.dim() == 3:
        img = img[None]
    check_image(img, "img")
    if img.shape[0] != 1 or img.shape[1] != 3:
        raise ValueError(f"img: expected one RGB photograph (1, 3, H, W), got {tuple(img.shape)}")
    if (rows, cols) not in CHARTS:
        raise ValueError(f"rows, cols: expected one of the charts {sorted(CHARTS)}, got ({rows}, {cols})")
    bgr = _to_bgr8(img[0])
    detector = cv2.mcc.CCheckerDetector_create()
    detector.setColorChartType(CHARTS[(rows, cols)])
    if not detector.process(bgr, 1):
        raise NoColourCheckerFound(f"no colour checker found: no {rows} × {cols} chart in the "
                                   f"{img.shape[-2]} × {img.shape[-1]} image")
    chart = detector.getBestColorChecker()
    quads = np.asarray(chart.getColorCharts(), dtype=np.float64).reshape(-1, 4, 2)
    if quads.shape[0] != rows * cols:
        raise NoColourCheckerFound(f"no colour checker found: the detector returned {quads.shape[0]} "
                                   f"patches, not {rows * cols}")
    H, W = img.shape[-2:]
    means, centres = [], []
    for quad in quads:
        centre = quad.mean(0)
        inner = centre + 0.5 * (quad - centre)                      # the inner half, clear of edges
        sel = np.zeros((H, W), np.uint8)
        cv2.fillConvexPoly(sel, np.round(inner).astype(np.int32), 1)
        if not sel.any():
            raise NoColourCheckerFound("no colour checker found: a detected patch covers no pixel")
        m = torch.from_numpy(sel.astype(bool)).to(img.device)
        means.append(img[0][:, m].mean(1))
        centres.append(centre)
    as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=img.dtype, device=img.device)
    return ColourChecker(torch.stack(means), as_t(centres), as_t(chart.getBox()))
