"""The loss every fit and training step minimizes: normalized, masked, weighted residuals (conventions: Fit metrics).

A curve's measurements ``data (..., K)`` are compared with a model's
``prediction (..., K)`` after one of three normalizations:

- ``"max"`` (thesis ch. 3): data and prediction each divided by their own
  maximum over the curve's valid points;
- ``"scale"`` (ch. 5): the prediction times the non-negative scale k that
  minimizes Σ w (d − k p)², in closed form;
- ``"none"``: calibrated data, compared as they are.

Every finite point with non-zero weight takes part (zero and small negative
radiance are noisy measurements of dark directions, not missing data);
``valid`` masks the rest. Divisions are guarded by a test on the divisor, never
by a floor, so a fit does not depend on the data's unit. All functions are
differentiable in ``prediction`` and broadcast their arguments.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

MODES = ("max", "scale", "none")


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"normalization: expected one of {MODES}, got {mode!r}")
    return mode


def _prepare(prediction: Tensor, data: Tensor, valid: Tensor | None, weight: Tensor | None):
    if not isinstance(prediction, Tensor) or not isinstance(data, Tensor):
        raise TypeError("prediction, data: expected tensors")
    if prediction.shape[-1:] != data.shape[-1:]:
        raise ValueError(f"prediction {tuple(prediction.shape)} and data {tuple(data.shape)}: expected the same "
                         f"number of points K in the last dimension")
    if valid is None:
        valid = torch.isfinite(data)
        if weight is not None:
            valid = valid & (weight > 0)
    elif valid.dtype != torch.bool:
        raise TypeError(f"valid: expected a bool mask, got {valid.dtype}")
    w = torch.ones_like(data) if weight is None else weight.to(data.dtype)
    w = torch.where(valid, w, torch.zeros_like(w))
    d = torch.where(valid, data, torch.zeros_like(data))
    return d, valid, w


def masked_max(x: Tensor, valid: Tensor) -> Tensor:
    """Max over the last dim among ``valid`` entries (keepdim; −inf where none is valid)."""
    return torch.where(valid, x, torch.full_like(x, -torch.inf)).amax(-1, keepdim=True)


def positive_or_one(divisor: Tensor) -> Tensor:
    """The divisor where positive, else 1: a guard on a division by a test, not a floor (a curve
    without positive values stays as it is).

    Example:
        >>> positive_or_one(torch.tensor([2.0, 0.0, -1.0]))
        tensor([2., 1., 1.])
    """
    return torch.where(divisor > 0, divisor, torch.ones_like(divisor))


def least_squares_scale(dp: Tensor, pp: Tensor) -> Tensor:
    """The scale k = max(0, Σ w d p / Σ w p²) of ``"scale"`` from its two sums (Σ w p² ≤ 0 divides by 1).

    Example:
        >>> least_squares_scale(torch.tensor([6.0, -1.0, 2.0]), torch.tensor([2.0, 1.0, 0.0]))
        tensor([3., 0., 2.])
    """
    return (dp / positive_or_one(pp)).clamp_min(0.0)


def normalize_data(data: Tensor, valid: Tensor | None = None, mode: str = "max") -> Tensor:
    """Data zeroed at invalid points and, for ``"max"``, divided by their maximum over the valid ones.

    Example:
        >>> normalize_data(torch.tensor([2e-9, -1e-9, float("nan"), 4e-9]))
        tensor([ 0.5000, -0.2500,  0.0000,  1.0000])
    """
    d, valid, _ = _prepare(data, data, valid, None)
    if _check_mode(mode) == "max":
        d = d / positive_or_one(masked_max(d, valid))
    return d


def normalize(prediction: Tensor, data: Tensor, valid: Tensor | None = None, weight: Tensor | None = None,
              mode: str = "max") -> Tensor:
    """The prediction ``(..., K)`` in the frame of :func:`normalize_data` ``(data)``.

    ``"max"`` divides it by its own maximum over the valid points, ``"scale"``
    multiplies it by k = max(0, Σ w d p / Σ w p²), ``"none"`` leaves it.

    Example:
        >>> p = torch.tensor([1.0, 2.0, 4.0]); d = torch.tensor([3.0, 6.0, 12.0])
        >>> normalize(p, d, mode="max"), normalize(p, d, mode="scale")
        (tensor([0.2500, 0.5000, 1.0000]), tensor([ 3.,  6., 12.]))
    """
    _check_mode(mode)
    d, valid, w = _prepare(prediction, data, valid, weight)
    if mode == "max":
        return prediction / positive_or_one(masked_max(prediction, valid))
    if mode == "scale":
        p = prediction                              # w is 0 at invalid points
        return least_squares_scale((w * d * p).sum(-1, keepdim=True), (w * p * p).sum(-1, keepdim=True)) * prediction
    return prediction


def residuals(prediction: Tensor, data: Tensor, valid: Tensor | None = None, weight: Tensor | None = None,
              mode: str = "max") -> Tensor:
    """Weighted residuals √w · (normalized data − normalized prediction), zero at invalid points.

    Shapes broadcast; ``valid`` defaults to the finite data points with
    non-zero weight, ``weight`` to ones.

    Example:
        >>> d = torch.tensor([[1.0, 2.0, 4.0]]); p = torch.tensor([[1.0, 2.0, 2.0]])
        >>> residuals(p, d, mode="max")
        tensor([[-0.2500, -0.5000,  0.0000]])
    """
    d, valid, w = _prepare(prediction, data, valid, weight)
    if mode == "max":
        d = d / positive_or_one(masked_max(d, valid))
    fitted = normalize(prediction, d, valid, w, mode)
    r = torch.sqrt(w) * (d - fitted)
    return torch.where(valid, r, torch.zeros_like(r))


def sse(prediction: Tensor, data: Tensor, valid: Tensor | None = None, weight: Tensor | None = None,
        mode: str = "max") -> Tensor:
    """Σ over the last dim of the squared :func:`residuals`: one loss per curve ``(...)``.

    Example:
        >>> d = torch.tensor([1.0, 2.0, 4.0]); p = torch.tensor([0.5, 1.0, 2.0])
        >>> float(sse(p, d, mode="max")), float(sse(p, d, mode="scale")), float(sse(p, d, mode="none"))
        (0.0, 0.0, 5.25)
    """
    r = residuals(prediction, data, valid, weight, mode)
    return (r * r).sum(-1)


def expanded_sse(dwd: Tensor, pwd: Tensor, pwp: Tensor, peak: Tensor | None, mode: str) -> Tensor:
    """The same loss from the moments Σwd², Σwdp, Σwp² (and the prediction's masked max for ``"max"``).

    Grids evaluate these moments with matrix products for many (prediction,
    curve) pairs at once instead of forming every residual; ``dwd`` is of the
    normalized data.
    """
    if mode == "none":
        return dwd - 2 * pwd + pwp
    if mode == "scale":
        k = least_squares_scale(pwd, pwp)
        return dwd - 2 * k * pwd + k * k * pwp
    m = positive_or_one(peak)
    return dwd - 2 * pwd / m + pwp / (m * m)


@torch.no_grad()
def expanded_sse_no_grad(dwd: Tensor, pwd: Tensor, pwp: Tensor, peak: Tensor | None, mode: str) -> Tensor:
    """:func:`expanded_sse` for tensors outside autograd (the grids'), to the bit: the same operations on
    the same operands, written into two buffers instead of a fresh tensor each (on a grid's millions of
    (point, curve) pairs the allocations cost as much as the arithmetic)."""
    if mode == "none":
        return expanded_sse(dwd, pwd, pwp, peak, mode)
    if mode == "scale":
        k = torch.div(pwd, torch.where(pwp > 0, pwp, 1.0)).clamp_min_(0.0)
        out = torch.mul(k, 2).mul_(pwd).neg_().add_(dwd)          # dwd − 2 k pwd
        return out.add_(k.mul_(k).mul_(pwp))
    m = positive_or_one(peak)
    out = torch.mul(pwd, 2).div_(m).neg_().add_(dwd)              # dwd − 2 pwd / m
    return out.add_(torch.div(pwp, m * m))


class PairwiseSSE:
    """:func:`sse` of every prediction row ``(G, K)`` against every curve ``(C, K)`` → ``(G, C)``.

    For curves that share their directions: two matrix products (Σ w d p and
    Σ w p²) instead of G·C residual vectors. Build it once per batch of curves.

    Example:
        >>> d = torch.rand(3, 5, dtype=torch.float64) + 0.1; p = torch.rand(4, 5, dtype=torch.float64)
        >>> loss = PairwiseSSE(d, torch.ones_like(d, dtype=torch.bool), None, "max")(p)
        >>> torch.allclose(loss, sse(p[:, None], d[None], mode="max"))
        True
    """

    def __init__(self, data: Tensor, valid: Tensor, weight: Tensor | None, mode: str):
        self.mode = _check_mode(mode)
        d, valid, w = _prepare(data, data, valid, weight)
        if mode == "max":
            d = d / positive_or_one(masked_max(d, valid))
        self.WD = (w * d).T.contiguous()                                  # (K, C)
        self.Wt = w.T.contiguous()
        self.DWD = (w * d * d).sum(-1)                                    # (C,)
        self.masks, self.group = torch.unique(valid, dim=0, return_inverse=True)   # (U, K), (C,)

    def peak(self, P: Tensor) -> Tensor:
        """Masked max of each prediction row for each curve's mask → (G, C), or (G, 1) when every curve
        has the same mask (it broadcasts: the loss's operations on it are those of the (G, C) form)."""
        full, arg = P.max(-1)
        if self.masks.shape[0] == 1 and bool(self.masks.all()):
            return full.unsqueeze(-1)
        per_mask = []
        for m in self.masks:
            mx = full.clone()
            bad = ~m[arg]                           # the unmasked argmax is an invalid point: redo those rows
            if bool(bad.any()):
                mx[bad] = masked_max(P[bad], m).squeeze(-1)
            per_mask.append(mx)
        return torch.stack(per_mask, 1)[:, self.group]

    def __call__(self, P: Tensor) -> Tensor:
        pwd = P @ self.WD
        pwp = (P * P) @ self.Wt
        return expanded_sse(self.DWD, pwd, pwp, self.peak(P) if self.mode == "max" else None, self.mode)


class CurveLoss(nn.Module):
    """:func:`sse` as a module, reduced over the curves (``"mean"``, ``"sum"`` or ``"none"``).

    Example:
        >>> loss = CurveLoss("scale")
        >>> d = torch.tensor([[1.0, 2.0, 4.0]]); p = torch.tensor([[0.1, 0.2, 0.4]], requires_grad=True)
        >>> out = loss(p, d); out.backward()
        >>> float(out.detach()), p.grad.shape
        (0.0, torch.Size([1, 3]))
    """

    def __init__(self, mode: str = "max", reduction: str = "mean"):
        super().__init__()
        self.mode = _check_mode(mode)
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction: expected 'mean', 'sum' or 'none', got {reduction!r}")
        self.reduction = reduction

    def forward(self, prediction: Tensor, data: Tensor, valid: Tensor | None = None,
                weight: Tensor | None = None) -> Tensor:
        out = sse(prediction, data, valid, weight, self.mode)
        if self.reduction == "mean":
            return out.mean()
        if self.reduction == "sum":
            return out.sum()
        return out

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}, reduction={self.reduction!r}"
