"""Input checks shared by every public function: clear errors at the door."""
from __future__ import annotations

import math

import torch
from torch import Tensor


def as_tensor(x, name: str, like: Tensor | None = None) -> Tensor:
    """Convert ``x`` to a floating tensor (matching ``like``'s dtype/device when given)."""
    if isinstance(x, Tensor):
        t = x
        if not t.is_floating_point():
            t = t.to(torch.get_default_dtype() if like is None else like.dtype)
        if like is not None:
            t = t.to(device=like.device, dtype=like.dtype)
        return t
    try:
        dtype = torch.get_default_dtype() if like is None else like.dtype
        device = None if like is None else like.device
        return torch.as_tensor(x, dtype=dtype, device=device)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise TypeError(f"{name}: expected a number or tensor, got {type(x).__name__}") from exc


def check_finite(t: Tensor, name: str) -> Tensor:
    """Refuse NaN/Inf instead of propagating them."""
    if not torch.isfinite(t).all():
        bad = int((~torch.isfinite(t)).sum())
        raise ValueError(f"{name}: expected finite values, found {bad} NaN/Inf")
    return t


def check_range(t: Tensor, name: str, lo: float | None, hi: float | None, tol: float = 1e-6) -> Tensor:
    """Refuse values outside ``[lo, hi]`` (with a small tolerance for rounding)."""
    check_finite(t, name)
    if t.numel() == 0:
        return t
    if lo is not None and bool((t < lo - tol).any()):
        raise ValueError(f"{name}: expected values >= {lo}, got min {float(t.min()):.6g}")
    if hi is not None and bool((t > hi + tol).any()):
        raise ValueError(f"{name}: expected values <= {hi}, got max {float(t.max()):.6g}")
    return t


def check_angles(t: Tensor, name: str, hi: float = math.pi / 2) -> Tensor:
    """Zenith angles in radians within ``[0, hi]``."""
    return check_range(t, name, 0.0, hi)


def check_shape(t: Tensor, name: str, ndim: int | None = None, last: tuple[int | None, ...] = ()) -> Tensor:
    """Check the number of dimensions and the trailing sizes (``None`` = any)."""
    if ndim is not None and t.dim() != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {tuple(t.shape)}")
    if last:
        tail = tuple(t.shape[-len(last):]) if t.dim() >= len(last) else ()
        ok = len(tail) == len(last) and all(e is None or e == s for e, s in zip(last, tail))
        if not ok:
            want = ", ".join("*" if e is None else str(e) for e in last)
            raise ValueError(f"{name}: expected shape (..., {want}), got {tuple(t.shape)}")
    return t


def broadcast(*named: tuple[str, Tensor]) -> tuple[Tensor, ...]:
    """Broadcast tensors together, naming them in the error when they do not fit."""
    try:
        return torch.broadcast_tensors(*(t for _, t in named))
    except RuntimeError as exc:
        shapes = ", ".join(f"{n}={tuple(t.shape)}" for n, t in named)
        raise ValueError(f"shapes do not broadcast: {shapes}") from exc


def tiny(t: Tensor) -> float:
    """A floor that keeps sqrt/division finite in the dtype of ``t``."""
    return 1e-12 if t.dtype == torch.float64 else 1e-7
