"""A 24-patch color checker (the Macbeth ColorChecker's published sRGB values) as a flat,
matte chart that the synthetic light stage can place in a corner of the frame."""
from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError

# X-Rite's published 8-bit sRGB values of the 24 ColorChecker patches, row by row
# (dark skin … black), as printed on the chart's data sheet.
MACBETH_SRGB = (
    (115, 82, 68), (194, 150, 130), (98, 122, 157), (87, 108, 67), (133, 128, 177), (103, 189, 170),
    (214, 126, 44), (80, 91, 166), (193, 90, 99), (94, 60, 108), (157, 188, 64), (224, 163, 46),
    (56, 61, 150), (70, 148, 73), (175, 54, 60), (231, 199, 31), (187, 86, 149), (8, 133, 161),
    (243, 243, 242), (200, 200, 200), (160, 160, 160), (122, 122, 121), (85, 85, 85), (52, 52, 52),
)
ROWS, COLS = 4, 6
CORNERS = ("top-left", "top-right", "bottom-left", "bottom-right")


def macbeth_reflectance(dtype=torch.float64) -> Tensor:
    """Linear RGB reflectances ``(24, 3)`` of the patches (sRGB values through the sRGB transfer curve).

    Example:
        >>> r = macbeth_reflectance()
        >>> tuple(r.shape), round(float(r[18, 0]), 3)   # the white patch
        ((24, 3), 0.896)
    """
    v = torch.tensor(MACBETH_SRGB, dtype=dtype) / 255
    return torch.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def chart_labels(height: int, width: int, corner: str = "top-left", patch: int | None = None,
                 gap: int | None = None, margin: int = 2) -> Tensor:
    """Patch index per pixel ``(height, width)`` (long; −1 off the chart) for a 4 × 6 chart in ``corner``.

    ``patch`` (pixels per patch side) defaults to about 1/40 of the image's shorter side
    (at least 3), ``gap`` (black border between patches) to a third of it.

    Example:
        >>> lab = chart_labels(64, 64, "top-left", patch=3, gap=1)
        >>> int(lab.max()), int((lab == 0).sum()), int(lab[0, 0])
        (23, 9, -1)
    """
    if corner not in CORNERS:
        raise ValueError(f"corner: expected one of {CORNERS}, got {corner!r}")
    patch = patch or max(3, min(height, width) // 40)
    gap = max(1, patch // 3) if gap is None else gap
    ch, cw = ROWS * patch + (ROWS + 1) * gap, COLS * patch + (COLS + 1) * gap
    if ch + 2 * margin > height or cw + 2 * margin > width:
        raise ValueError(f"patch: a chart of {patch}-pixel patches ({ch} × {cw}) does not fit a "
                         f"{height} × {width} image")
    top = margin if corner.startswith("top") else height - margin - ch
    left = margin if corner.endswith("left") else width - margin - cw
    labels = torch.full((height, width), -1, dtype=torch.long)
    for r in range(ROWS):
        for c in range(COLS):
            y = top + gap + r * (patch + gap)
            x = left + gap + c * (patch + gap)
            labels[y:y + patch, x:x + patch] = r * COLS + c
    labels[top:top + ch, left:left + cw] = torch.where(labels[top:top + ch, left:left + cw] < 0,
                                                       -2, labels[top:top + ch, left:left + cw])
    return labels


def patch_means(image: Tensor, labels: Tensor) -> Tensor:
    """Mean color ``(B, N, ch)`` of each patch of ``image (B, ch, H, W)`` under ``labels (H, W)``
    (patch indices 0 … N − 1, negative off the chart; N = 24 for :func:`chart_labels`).

    Example:
        >>> lab = chart_labels(40, 40, patch=3, gap=1)
        >>> img = torch.ones(1, 3, 40, 40) * 0.5
        >>> tuple(patch_means(img, lab).shape), tuple(patch_means(img, lab.clamp_max(3)).shape)
        ((1, 24, 3), (1, 4, 3))
    """
    if labels.shape != image.shape[-2:]:
        raise InputError(f"labels: expected shape {tuple(image.shape[-2:])}, got {tuple(labels.shape)}")
    count = int(labels.max()) + 1 if labels.numel() else 0
    if count < 1:
        raise InputError("labels: no patch (every label is negative)")
    out = []
    for k in range(count):
        sel = (labels == k).to(image.device)
        if not bool(sel.any()):
            raise InputError(f"labels: patch {k} has no pixel (expected patches 0 … {count - 1})")
        out.append(image[..., sel].mean(-1))
    return torch.stack(out, 1)
