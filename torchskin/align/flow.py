"""Dense optical flow between two frames, in the warp convention of :mod:`torchskin.geometry.warp`.

``flow = optical_flow(reference, moving)`` satisfies ``warp(moving, flow) ≈ reference``.

``method="variational"`` is our own coarse-to-fine solver in torch (Brox et al. 2004 energy with
the practices of Sun et al. 2010): a Charbonnier data term on brightness *and* gradient
constancy, Charbonnier smoothness (edge-aware on frames below 256 px), linearised per warp and
solved by lagged-weight red-black SOR, with a 5 × 5 median filter of the flow after each level.
OpenCV has no differentiable, device-agnostic solver and kornia has none at all, hence the own
solver; kornia gives the pieces (``build_pyramid``, ``spatial_gradient``, ``remap``,
``median_blur``). An optional global stage (similarity or homography from ORB matches with
RANSAC, refined by OpenCV's ECC) runs first, so that large rotations (40°) are recovered.

The OpenCV backends (``"dis"``, ``"deepflow"``, ``"tvl1"``, ``"farneback"``) run on 8-bit gray
versions of the frames (channel mean, both frames scaled by the same range) and return the same
convention. They are not differentiable.

Gradients: the flow itself is estimated without autograd (an iterative solver with medians and
RANSAC; the returned tensor never has ``requires_grad``). What is differentiable is the final
warp: ``warp(moving, flow)`` carries gradients to ``moving`` and to ``flow`` (so a flow can be
refined by gradient descent from this estimate, as the flash alignment does).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import median_blur, spatial_gradient
from kornia.geometry.transform import build_pyramid, remap
from torch import Tensor, nn

from torchskin._checks import tiny
from torchskin.geometry.warp import MODES, check_flow, check_image, pixel_grid, warp

METHODS = ("variational", "dis", "deepflow", "tvl1", "farneback")
GLOBAL_MOTIONS = (None, "similarity", "homography")
# names of OpenCV's DIS presets (OpenCV is imported only by the functions that use it)
DIS_PRESETS = {"ultrafast": "DISOPTICAL_FLOW_PRESET_ULTRAFAST", "fast": "DISOPTICAL_FLOW_PRESET_FAST",
               "medium": "DISOPTICAL_FLOW_PRESET_MEDIUM"}


def _check_pair(reference: Tensor, moving: Tensor, mask: Tensor | None) -> Tensor | None:
    check_image(reference, "reference")
    check_image(moving, "moving")
    if moving.shape != reference.shape:
        raise ValueError(f"moving: expected the reference's shape {tuple(reference.shape)}, "
                         f"got {tuple(moving.shape)}")
    if moving.dtype != reference.dtype:
        raise ValueError(f"moving: expected dtype {reference.dtype} like reference, got {moving.dtype}")
    B, _, H, W = reference.shape
    if min(H, W) < 8:
        raise ValueError(f"reference: expected frames of at least 8 × 8 pixels, got {H} × {W}")
    for name, img in (("reference", reference), ("moving", moving)):
        flat = img.flatten(1)
        dead = (flat.amax(1) - flat.amin(1)) <= tiny(img) * flat.abs().amax(1).clamp_min(1)
        if bool(dead.any()):
            raise ValueError(f"{name}: batch item(s) {dead.nonzero().flatten().tolist()} are constant "
                             "(e.g. an all-black frame): no texture, the flow is undefined")
    if mask is None:
        return None
    if not isinstance(mask, Tensor) or mask.dim() != 4 or mask.shape[1] != 1 or \
            mask.shape[2:] != reference.shape[2:] or mask.shape[0] not in (1, B):
        raise ValueError(f"mask: expected shape ({B} or 1, 1, {H}, {W}), "
                         f"got {tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__}")
    return mask.to(reference.device).bool().expand(B, 1, H, W)


# --------------------------------------------------------------------------- global stage (OpenCV)

def _to_uint8(reference: Tensor, moving: Tensor) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Channel-mean gray images, each pair scaled by its common 0.5–99.5 % range, as uint8."""
    refs, movs = [], []
    for b in range(reference.shape[0]):
        a = reference[b].mean(0).detach().cpu().double().numpy()
        m = moving[b].mean(0).detach().cpu().double().numpy()
        lo, hi = np.percentile(np.concatenate([a.ravel(), m.ravel()]), [0.5, 99.5])
        hi = hi if hi > lo else lo + 1.0
        refs.append(np.clip((a - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8))
        movs.append(np.clip((m - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8))
    return refs, movs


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
    _check_pair(reference, moving, None)
    if kind not in ("similarity", "homography"):
        raise ValueError(f"kind: expected 'similarity' or 'homography', got {kind!r}")
    refs, movs = _to_uint8(reference, moving)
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


# --------------------------------------------------------------------------- variational solver

def _charbonnier_weight(s2: Tensor, eps: float) -> Tensor:
    """ψ'(s²) of the Charbonnier penalty ψ(s²) = ε² sqrt(1 + s²/ε²), scaled to ψ'(0) = 1, so
    that small residuals are penalised quadratically whatever ε (ε only sets where the
    penalty turns linear; a zero starting flow does not freeze the smoothness weight)."""
    return torch.rsqrt(1 + s2 / (eps * eps))


def _blur(img: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur (±3σ, replicated border). Not kornia's ``gaussian_blur2d``: that
    rebuilds its kernel on every call, which on the small levels of a pyramid costs as much as
    the convolution itself."""
    r = int(round(3 * sigma))
    x = torch.arange(-r, r + 1, dtype=img.dtype, device=img.device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = (k / k.sum()).repeat(img.shape[1], 1, 1, 1)
    out = F.conv2d(F.pad(img, (r, r, 0, 0), mode="replicate"), k, groups=img.shape[1])
    return F.conv2d(F.pad(out, (0, 0, r, r), mode="replicate"), k.transpose(-1, -2), groups=img.shape[1])


def _normalize(img: Tensor, sigma: float, floor: float) -> Tensor:
    """Local contrast normalization (I − Gσ*I) / sqrt(Gσ*(I − Gσ*I)² + (floor·s)²), s the frame's
    standard deviation of I − Gσ*I: removes smooth changes of shading and gain between differently
    lit frames, keeps texture. The floor keeps flat regions (untextured skin) from being raised to
    full contrast, which would turn their sensor noise and JPEG blocks into texture."""
    d = img - _blur(img, sigma)
    scale = d.flatten(1).std(1).clamp_min(tiny(img))[:, None, None, None]
    return d / torch.sqrt(_blur(d * d, sigma) + (floor * scale) ** 2)


def _derivatives(img: Tensor) -> tuple[Tensor, Tensor]:
    g = spatial_gradient(img, mode="diff", normalized=False)                 # (B, ch, 2, H, W)
    return g[:, :, 0], g[:, :, 1]


def _neighbours(f: Tensor, wx: Tensor, wy: Tensor) -> Tensor:
    """Σ_q w_pq f_q over the 4-neighborhood (zero-flux image border)."""
    out = torch.zeros_like(f)
    out[..., :-1].addcmul_(wx, f[..., 1:])
    out[..., 1:].addcmul_(wx, f[..., :-1])
    out[..., :-1, :].addcmul_(wy, f[..., 1:, :])
    out[..., 1:, :].addcmul_(wy, f[..., :-1, :])
    return out


def _smoothness_weights(flow: Tensor, edge: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    gx = flow[..., 1:] - flow[..., :-1]
    gy = flow[..., 1:, :] - flow[..., :-1, :]
    mag = F.pad(gx.pow(2).sum(1, keepdim=True), (0, 1)) + F.pad(gy.pow(2).sum(1, keepdim=True), (0, 0, 0, 1))
    w = _charbonnier_weight(mag, eps) * edge
    return 0.5 * (w[..., 1:] + w[..., :-1]), 0.5 * (w[..., 1:, :] + w[..., :-1, :])


def _level_flow(ref: Tensor, mov: Tensor, flow: Tensor, valid: Tensor | None, opt: dict, sweeps: int,
                warps: int) -> Tensor:
    """Refine ``flow`` on one pyramid level: ``warps`` linearisations, each solved by ``outer``
    lagged-weight updates of ``sweeps`` red-black SOR sweeps, then a median filter."""
    alpha, gamma, eps = opt["alpha"], opt["gamma"], opt["eps"]
    H, W = ref.shape[-2:]
    rx, ry = _derivatives(ref)
    # second derivatives of the reference stand in for the warped frame's (equal near
    # convergence): once per level instead of two gradient passes per warp
    rxx, rxy = _derivatives(rx)
    _, ryy = _derivatives(ry)
    grad_ref = torch.sqrt(rx.pow(2).sum(1, keepdim=True) + ry.pow(2).sum(1, keepdim=True))
    edge = torch.exp(-opt["edge"] * grad_ref)
    # the products that do not change within a level (or a warp, below) are formed once
    G11, G12, G22 = gamma * (rxx * rxx + rxy * rxy), gamma * (rxx * rxy + rxy * ryy), gamma * (rxy * rxy + ryy * ryy)
    # warp() and flow_valid_mask() inlined on one pixel grid per level: their checks of the
    # (already checked) frames and of the solver's own flow cost a tenth of a small frame's time
    xs, ys = pixel_grid(flow)
    red = ((xs + ys) % 2 == 0)[None, None].to(ref.dtype)
    omega = opt["omega"]
    for k in range(warps):
        x, y = xs + flow[:, 0], ys + flow[:, 1]
        mw = remap(mov, x, y, mode=opt["interpolation"], padding_mode="border", align_corners=True)
        inside = ((x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)).unsqueeze(1)
        if valid is not None:
            inside = inside & valid
        inside = inside.to(ref.dtype)
        mx, my = _derivatives(mw)
        Ix, Iy, Iz = 0.5 * (mx + rx), 0.5 * (my + ry), mw - ref
        Ixz, Iyz = mx - rx, my - ry
        P11, P12, P22, q1, q2 = Ix * Ix, Ix * Iy, Iy * Iy, Ix * Iz, Iy * Iz
        h1, h2 = gamma * (rxx * Ixz + rxy * Iyz), gamma * (rxy * Ixz + ryy * Iyz)
        u0 = flow
        UV = flow.clone()
        for _ in range(opt["outer"]):
            du, dv = (UV - u0).unbind(1)
            du, dv = du[:, None], dv[:, None]
            wd = _charbonnier_weight(torch.addcmul(Iz, Ix, du).addcmul_(Iy, dv).square_(), eps) * inside
            wg = _charbonnier_weight(torch.addcmul(Ixz, rxx, du).addcmul_(rxy, dv).square_() +
                                     torch.addcmul(Iyz, rxy, du).addcmul_(ryy, dv).square_(), eps) * inside
            A11, A12, A22, b1, b2 = (torch.addcmul(wd * P, wg, G).sum(1, keepdim=True)
                                     for P, G in ((P11, G11), (P12, G12), (P22, G22), (q1, h1), (q2, h2)))
            wx, wy = _smoothness_weights(UV, edge, opt["eps_smooth"])
            wx, wy = alpha * wx, alpha * wy
            D = _neighbours(torch.ones_like(edge), wx, wy)
            # constant parts of the per-pixel update U = (A11 u0 − A12 (V − v0) − b1 + α N(U)) / (A11 + α D)
            c1 = A11 * u0[:, :1] + A12 * u0[:, 1:] - b1
            c2 = A22 * u0[:, 1:] + A12 * u0[:, :1] - b2
            d1, d2 = A11 + D, A22 + D
            # SOR step U ← U + ω (c − A12 V + N − d U) / d on one color, in place; the color mask
            # is folded into the step sizes (no select and concatenation per half-sweep)
            steps = [(omega * m / d1, omega * m / d2) for m in (red, 1 - red)]
            U, V = UV[:, :1], UV[:, 1:]
            for _ in range(sweeps):
                for s1, s2 in steps:
                    N = _neighbours(UV, wx, wy)
                    U.addcmul_(s1, torch.addcmul(c1, A12, V, value=-1).add_(N[:, :1]).addcmul_(d1, U, value=-1))
                    V.addcmul_(s2, torch.addcmul(c2, A12, U, value=-1).add_(N[:, 1:]).addcmul_(d2, V, value=-1))
        # the median of Sun et al. after each level's last warp only: after every warp it costs a
        # fifth of a small frame's time and changed the bench's EPE by < 0.001 px
        if opt["median"] > 1 and k == warps - 1:
            UV = median_blur(UV, opt["median"])
        flow = UV
    return flow


def _level_sizes(H: int, W: int, opt: dict) -> tuple[float, list[tuple[int, int]]]:
    """The pyramid's scale factor and its levels' sizes, finest first (``scale`` and ``min_size``
    from ``opt``, resolved by :func:`_by_frame_size`)."""
    scale, min_size = opt["scale"], opt["min_size"]
    if not 0.3 <= scale <= 0.95:
        raise ValueError(f"scale: expected a pyramid scale factor in [0.3, 0.95], got {scale!r}")
    sizes = [(H, W)]
    while min(H, W) * scale ** len(sizes) >= min_size:
        sizes.append((round(H * scale ** len(sizes)), round(W * scale ** len(sizes))))
    return scale, sizes


def _pyramid(img: Tensor, sizes: list[tuple[int, int]], scale: float) -> list[Tensor]:
    """Levels of ``sizes`` (finest first), each blurred against aliasing and resampled from the
    previous. Dyadic (``scale`` 0.5): kornia's ``build_pyramid``, which has no other factor."""
    if scale == 0.5:
        return build_pyramid(img, len(sizes))
    sigma = PYRAMID_BLUR * (1 / scale ** 2 - 1) ** 0.5
    out = [img]
    for size in sizes[1:]:
        out.append(F.interpolate(_blur(out[-1], sigma), size=size, mode="bilinear", align_corners=False))
    return out


def _resize_flow(flow: Tensor, size: tuple[int, int]) -> Tensor:
    """Resample a flow to ``size`` (pyramid convention: pixel areas, ``align_corners=False``)."""
    h, w = flow.shape[-2:]
    out = F.interpolate(flow, size=size, mode="bilinear", align_corners=False)
    return out * torch.tensor([size[1] / w, size[0] / h], dtype=flow.dtype, device=flow.device)[None, :, None, None]


# None: chosen by the frame's size (BY_FRAME_SIZE)
VARIATIONAL_DEFAULTS = dict(alpha=None, alpha_size=512, gamma=1.0, eps=0.05, eps_smooth=0.2, edge=None, warps=None,
                            outer=2, iterations=None, omega=1.95, median=5, scale=None, min_size=None, sigma=4.0,
                            normalize=True, floor=0.5, interpolation="bilinear", blur=None)
# Frames whose short side is below SMALL_FRAME px: their levels are cheap (the cost is per level,
# not per pixel) and the motion is large for the frame, so a finer pyramid (scale, coarsest short
# side) pays, and a blur of the frames before it keeps texture finer than its levels can hold
# (the scan lines of some Yale B frames, sensor noise) from aliasing into a false motion. From
# SMALL_FRAME up the dyadic pyramid keeps the cost down, and its coarser levels take a smoother
# flow, one more warp per level and no edge-aware weights. Measured in experiments/bench_align.py.
SMALL_FRAME = 256
BY_FRAME_SIZE = {"small": dict(scale=0.8, min_size=32, alpha=4.0, edge=0.1, warps=2, iterations=1, blur=0.7),
                 "large": dict(scale=0.5, min_size=24, alpha=6.0, edge=0.0, warps=3, iterations=2, blur=0.0)}
# anti-aliasing blur of a finer pyramid: σ = PYRAMID_BLUR·sqrt(1/scale² − 1) px of the finer level
# (periodic texture, e.g. the scan lines of some Yale B frames, aliases into a false moving
# pattern with less)
PYRAMID_BLUR = 0.9
# Frames under one lighting (the default) want contrast normalized over a wide window, with a floor
# so that flat skin's noise and JPEG blocks are not raised to texture, and a smooth flow; frames
# under two different lights want shading removed at a finer scale, gradient constancy weighted
# up and less smoothing. Their errors against DeepFlow, DIS and TV-L1 are on the results page
# (experiments/bench_align.py and experiments/bench_relit_yale.py write them).
VARIATIONAL_PRESETS = {"same-light": {}, "relit": dict(sigma=2.0, gamma=2.0, alpha=3.0, floor=0.05, alpha_size=None,
                                                       edge=0.1, warps=2, iterations=2, omega=1.8, blur=0.0,
                                                       **{k: BY_FRAME_SIZE["large"][k] for k in ("scale", "min_size")})}


def _by_frame_size(opt: dict, H: int, W: int) -> dict:
    """``opt`` with its None options set for an ``H × W`` frame from ``BY_FRAME_SIZE``."""
    auto = BY_FRAME_SIZE["small" if min(H, W) < SMALL_FRAME else "large"]
    return {k: auto[k] if v is None and k in auto else v for k, v in opt.items()}


def variational_flow(reference: Tensor, moving: Tensor, mask: Tensor | None = None, **options) -> Tensor:
    """The ``"variational"`` method of :func:`optical_flow` from rest (same arguments; no start, no
    global stage).

    Options (defaults in ``VARIATIONAL_DEFAULTS``; those that are None there are chosen by the
    frame's short side, ``BY_FRAME_SIZE``: below 256 px ``alpha=4, edge=0.1, warps=2,
    iterations=1, blur=0.7``, a pyramid of scale 0.8 down to 32 px; otherwise ``alpha=6, edge=0,
    warps=3, iterations=2``, no blur, a dyadic pyramid down to 24 px): ``alpha`` smoothness
    weight, ``gamma`` gradient-constancy weight, ``eps`` / ``eps_smooth`` Charbonnier ε of data
    and smoothness, ``edge`` edge-awareness (weight exp(−edge·|∇I_ref|)), ``warps`` per level (for 512-px frames;
    ×√2 per halving of the frame), ``outer`` lagged weight updates per warp, ``iterations`` SOR
    sweeps per update (on a 512-px level; ×2 per halving of the level), ``omega`` SOR relaxation,
    ``interpolation`` of the warp inside the solver, ``blur`` σ in px of a Gaussian blur of both
    frames before the pyramid (0: off), ``median`` filter size (1: off), ``scale`` the pyramid's
    scale factor and ``min_size`` its coarsest level's short side, ``alpha_size``: frames whose
    short side is below it
    get ``alpha × side / alpha_size`` (None: off), ``sigma`` and
    ``normalize``: local contrast normalization of every level (removes smooth shading changes),
    ``floor``: its contrast floor, a fraction of the frame's contrast (keeps the noise of flat,
    untextured regions from being amplified to texture).
    ``preset``: ``"same-light"`` (default: both frames under one lighting) or ``"relit"``
    (frames under different lights, e.g. two photographs of a face lit from two directions:
    ``sigma=2, gamma=2, alpha=3, floor=0.05, edge=0.1, warps=2, iterations=2, omega=1.8``, a
    dyadic pyramid, no ``alpha_size`` and no blur, whatever the frame's size); options given
    beside it override it.
    """
    options = dict(options)
    preset = options.pop("preset", "same-light")
    if preset not in VARIATIONAL_PRESETS:
        raise ValueError(f"preset: expected one of {sorted(VARIATIONAL_PRESETS)} for the variational method, "
                         f"got {preset!r}")
    unknown = set(options) - set(VARIATIONAL_DEFAULTS)
    if unknown:
        raise ValueError(f"options: unknown variational option(s) {sorted(unknown)}; "
                         f"expected some of {sorted(VARIATIONAL_DEFAULTS)} or preset")
    B, _, H, W = reference.shape
    opt = _by_frame_size({**VARIATIONAL_DEFAULTS, **VARIATIONAL_PRESETS[preset], **options}, H, W)
    blur = opt["blur"]
    if isinstance(blur, bool) or not isinstance(blur, (int, float)) or not 0 <= blur < min(H, W):
        raise ValueError(f"blur: expected a Gaussian σ in px, 0 (off) ≤ σ < the frame's short side {min(H, W)}, "
                         f"got {blur!r}")
    if opt["interpolation"] not in MODES:
        raise ValueError(f"interpolation: expected one of {MODES}, got {opt['interpolation']!r}")
    scale, sizes = _level_sizes(H, W, opt)
    levels = len(sizes) - 1
    if opt["alpha_size"]:
        # a smooth motion of a given size in pixels has larger gradients per pixel in a smaller frame
        opt["alpha"] = opt["alpha"] * min(1.0, min(H, W) / opt["alpha_size"])
    # a finer pyramid starts each level closer to its solution: no extra warps for a small frame,
    # fewer extra sweeps on small levels
    warps = opt["warps"] * (min(max(1, round((512 / min(H, W)) ** 0.5)), 4) if scale == 0.5 else 1)
    sweeps_cap = 16 if scale == 0.5 else 4
    with torch.no_grad():
        if blur > 0:
            reference, moving = _blur(torch.cat([reference, moving]), blur).split(B)
        refs = _pyramid(reference, sizes, scale)
        movs = _pyramid(moving, sizes, scale)
        masks = [None] * (levels + 1) if mask is None else \
            [F.interpolate(mask.to(reference.dtype), size=r.shape[-2:], mode="area") > 0.5 for r in refs]
        flow = torch.zeros(B, 2, *refs[-1].shape[-2:], dtype=reference.dtype, device=reference.device)
        for lvl in range(levels, -1, -1):
            ref, mov = refs[lvl], movs[lvl]
            if flow.shape[-2:] != ref.shape[-2:]:
                flow = _resize_flow(flow, ref.shape[-2:])
            if opt["normalize"]:
                ref, mov = _normalize(torch.cat([ref, mov]), opt["sigma"], opt["floor"]).split(B)
            # small levels are cheap and need more work to converge: below 512 px the sweeps grow ×2
            # per halving of the level (at most ×16), and small frames get more warps on every level
            # (×√2 per halving of the frame, at most ×4; not per level: the many small operations of
            # the coarse levels cost more in overhead than in arithmetic)
            sweeps = opt["iterations"] * min(max(1, round(512 / min(ref.shape[-2:]))), sweeps_cap)
            flow = _level_flow(ref, mov, flow, masks[lvl], opt, sweeps, warps)
    return flow


# --------------------------------------------------------------------------- OpenCV backends

def _opencv_flow(reference: Tensor, moving: Tensor, method: str, options: dict) -> Tensor:
    import cv2

    refs, movs = _to_uint8(reference, moving)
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


# --------------------------------------------------------------------------- public entry point

def optical_flow(reference: Tensor, moving: Tensor, method: str = "variational", global_motion: str | None = None,
                 init: Tensor | None = None, mask: Tensor | None = None, **options) -> Tensor:
    """Dense flow with ``warp(moving, flow) ≈ reference`` (pixels; channel 0 = x right, 1 = y down).

    Args:
        reference: ``(B, ch, H, W)`` the frame to align to, finite, at least 8 × 8, not constant.
        moving: ``(B, ch, H, W)`` the frame that moved (same shape and dtype).
        method: ``"variational"`` (ours, torch, any device and dtype; option
            ``preset="same-light"|"relit"``, default same-light: see :func:`variational_flow`)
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
        **options: solver options (see :func:`variational_flow`).

    Returns:
        ``(B, 2, H, W)`` flow in the inputs' dtype and device, without ``requires_grad``.

    Raises:
        ValueError: mismatched shapes or dtypes, NaN/Inf pixels, constant (e.g. all-black)
            frames, unknown method or options.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> moving = torch.nn.functional.interpolate(torch.rand(1, 3, 32, 32, generator=g), size=(64, 64),
        ...                                          mode="bicubic")
        >>> truth = torch.zeros(1, 2, 64, 64); truth[:, 0] = 1.5
        >>> ref = warp(moving, truth)                       # the scene moved 1.5 px to the left
        >>> flow = optical_flow(ref, moving)
        >>> (flow - truth)[:, :, 8:-8, 8:-8].norm(dim=1).mean() < 0.1
        tensor(True)
    """
    mask = _check_pair(reference, moving, mask)
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if global_motion not in GLOBAL_MOTIONS:
        raise ValueError(f"global_motion: expected one of {GLOBAL_MOTIONS}, got {global_motion!r}")
    if init is not None and global_motion is not None:
        raise ValueError("init: give either init or global_motion, not both")
    if method != "variational" and mask is not None:
        raise ValueError(f"mask: only the variational method takes it, not {method!r}")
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
    return _compose(start, _local_flow(reference, warp(moving, start), method, mask, options))


def _local_flow(reference: Tensor, moving: Tensor, method: str, mask: Tensor | None, options: dict) -> Tensor:
    if method == "variational":
        return variational_flow(reference, moving, mask=mask, **options)
    return _opencv_flow(reference, moving, method, dict(options))


def _compose(first: Tensor, second: Tensor) -> Tensor:
    """Flow of ``warp(warp(m, first), second)``: ``second(x) + first(x + second(x))``."""
    return second + warp(first, second)


class OpticalFlow(nn.Module):
    """Module form of :func:`optical_flow` with fixed method and options; ``forward`` returns
    the flow and ``warp(moving, flow)`` (the latter differentiable in ``moving``)."""

    def __init__(self, method: str = "variational", global_motion: str | None = None, **options):
        super().__init__()
        self.method, self.global_motion, self.options = method, global_motion, options

    def forward(self, reference: Tensor, moving: Tensor, mask: Tensor | None = None) -> tuple[Tensor, Tensor]:
        flow = optical_flow(reference, moving, self.method, self.global_motion, mask=mask, **self.options)
        return flow, warp(moving, flow)
