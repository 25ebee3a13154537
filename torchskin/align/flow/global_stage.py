"""The optical flow's global stage: one similarity or homography per frame pair, from ORB matches
with RANSAC, refined by OpenCV's ECC (not differentiable)."""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torchskin.align.flow.checks import check_pair
from torchskin.align.flow.opencv import to_uint8
from torchskin.geometry.warp import pixel_grid


def _global_matrix(ref: np.ndarray, mov: np.ndarray, kind: str) -> np.ndarray:
    """3 × 3 matrix taking reference pixel coordinates to moving ones (identity when it fails)."""
    import cv2

    eye = np.eye(3)
    orb = cv2.ORB_create(nfeatures=3000)
    k1, d1 = orb.detectAndCompute(ref, None)
    k2, d2 = orb.detectAndCompute(mov, None)
    M = eye
    if d1 is not None and d2 is not None and len(k1) >= 8 and len(k2) >= 8:
        matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d1, d2)
        if len(matches) >= 8:
            p1 = np.float32([k1[m.queryIdx].pt for m in matches])
            p2 = np.float32([k2[m.trainIdx].pt for m in matches])
            if kind == "similarity":
                A, inl = cv2.estimateAffinePartial2D(p1, p2, method=cv2.RANSAC, ransacReprojThreshold=3.0)
                if A is not None and inl is not None and inl.sum() >= 8:
                    M = np.vstack([A, [0, 0, 1]])
            else:
                Hm, inl = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
                if Hm is not None and inl is not None and inl.sum() >= 8:
                    M = Hm / Hm[2, 2]
    # ECC refinement (robust to gain and bias); keeps the ORB estimate when it does not converge
    motion = cv2.MOTION_AFFINE if kind == "similarity" else cv2.MOTION_HOMOGRAPHY
    warp0 = (M[:2] if kind == "similarity" else M).astype(np.float32)
    try:
        _, warp1 = cv2.findTransformECC(ref, mov, warp0.copy(), motion,
                                        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6), None, 5)
        M1 = np.vstack([warp1, [0, 0, 1]]) if kind == "similarity" else warp1 / warp1[2, 2]
        M = M1.astype(np.float64)
    except cv2.error:
        pass
    return M


def global_flow(reference: Tensor, moving: Tensor, kind: str = "similarity") -> Tensor:
    """The flow ``M x − x`` of one global transform per batch item (``"similarity"`` or
    ``"homography"``), estimated from ORB matches with RANSAC and refined by ECC (OpenCV; not
    differentiable). Identity where no transform can be estimated.

    Unreliable on illumination-invariant images (eq 4.7) of light-stage captures, whose texture is
    faint: on a rendered DiLiGenT bear (128 × 153) the end-point error was 2.4–9.4 px with no
    rotation and 1.9–47 px at 8°, and ECC diverged (102 px) on a Z pair at 256 × 306. The
    alignment (:func:`torchskin.align.align_pair`) therefore starts from its own exhaustive
    rotation and shift search instead.

    Args:
        reference, moving: ``(B, ch, H, W)``.

    Returns:
        ``(B, 2, H, W)`` with ``warp(moving, flow) ≈ reference``.
    """
    check_pair(reference, moving, None)
    if kind not in ("similarity", "homography"):
        raise ValueError(f"kind: expected 'similarity' or 'homography', got {kind!r}")
    refs, movs = to_uint8(reference, moving)
    B, _, H, W = reference.shape
    xs, ys = pixel_grid(torch.empty(1, 2, H, W, dtype=reference.dtype, device=reference.device))
    pts = torch.stack([xs, ys, torch.ones_like(xs)], 0).reshape(3, -1)
    flows = []
    for b in range(B):
        M = torch.as_tensor(_global_matrix(refs[b], movs[b], kind), dtype=reference.dtype, device=reference.device)
        q = M @ pts
        q = q[:2] / q[2:]
        flows.append((q - pts[:2]).reshape(2, H, W))
    return torch.stack(flows)
