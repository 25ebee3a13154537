"""The OpenCV backends of the optical flow (``"dis"``, ``"deepflow"``, ``"tvl1"``, ``"farneback"``):
8-bit gray versions of the frames in, the flow in the warp convention out. Not differentiable;
OpenCV is imported only by the functions that use it."""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

# names of OpenCV's DIS presets
DIS_PRESETS = {"ultrafast": "DISOPTICAL_FLOW_PRESET_ULTRAFAST", "fast": "DISOPTICAL_FLOW_PRESET_FAST",
               "medium": "DISOPTICAL_FLOW_PRESET_MEDIUM"}


def to_uint8(reference: Tensor, moving: Tensor) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Channel-mean gray ``(H, W)`` images of ``(B, ch, H, W)`` frames, each pair scaled by its
    common 0.5–99.5 % range, as uint8 (one per batch item)."""
    refs, movs = [], []
    for b in range(reference.shape[0]):
        a = reference[b].mean(0).detach().cpu().double().numpy()
        m = moving[b].mean(0).detach().cpu().double().numpy()
        lo, hi = np.percentile(np.concatenate([a.ravel(), m.ravel()]), [0.5, 99.5])
        hi = hi if hi > lo else lo + 1.0
        refs.append(np.clip((a - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8))
        movs.append(np.clip((m - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8))
    return refs, movs


def opencv_flow(reference: Tensor, moving: Tensor, method: str, options: dict) -> Tensor:
    """``(B, 2, H, W)`` flow of OpenCV's ``method`` between ``(B, ch, H, W)`` frames; ``options``
    (consumed): ``preset`` for ``"dis"``, nothing for the others."""
    import cv2

    refs, movs = to_uint8(reference, moving)
    if method == "dis":
        preset = options.pop("preset", "medium")
        if preset not in DIS_PRESETS:
            raise ValueError(f"preset: expected one of {sorted(DIS_PRESETS)}, got {preset!r}")
        algo = cv2.DISOpticalFlow_create(getattr(cv2, DIS_PRESETS[preset]))
    elif method == "deepflow":
        algo = cv2.optflow.createOptFlow_DeepFlow()
    elif method == "tvl1":
        algo = cv2.optflow.DualTVL1OpticalFlow_create()
    else:
        algo = None
    if options:
        raise ValueError(f"options: {sorted(options)} not understood by method {method!r}")
    flows = []
    for a, m in zip(refs, movs):
        if algo is None:
            f = cv2.calcOpticalFlowFarneback(a, m, None, 0.5, 5, 15, 5, 7, 1.5, 0)
        else:
            f = algo.calc(a, m, None)
        flows.append(torch.from_numpy(np.ascontiguousarray(f.transpose(2, 0, 1))))
    return torch.stack(flows).to(device=reference.device, dtype=reference.dtype)
