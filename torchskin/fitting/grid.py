"""Exhaustive grid search over every curve at once, in memory-bounded chunks.

For curves sharing their directions the loss of every grid point against every
curve comes from two matrix products (Σ w·d·p and Σ w·p²), so the cost is that
of evaluating the model once per grid point, not once per (point, curve). For
the layered models only (slope, sub_slope, n) need the model itself: the
radiance is linear in the basis [S, S·u, S·v, F] with coefficients
(β, −βa, βa², 1 − β) (u = cos²θ_i + cos²θ_s, v = cos²θ_i cos²θ_s), so β and the
absorption a cost one small matrix product per (slope, n) — the thesis's
5.05 M-point grid becomes 500 model evaluations.
"""
from __future__ import annotations

import warnings

import torch
from torch import Tensor

from .._checks import tiny
from ..models.directions import Directions
from ..models.ragheb_hancock import RaghebHancock, layered_terms
from .objective import Objective, masked_max


class TopK:
    """The S lowest losses per curve seen so far, with their parameter vectors."""

    def __init__(self, C: int, S: int, P: int, dtype, device):
        self.loss = torch.full((C, S), torch.inf, dtype=dtype, device=device)
        self.values = torch.zeros((C, S, P), dtype=dtype, device=device)

    def update(self, loss: Tensor, values: Tensor) -> None:
        """``loss`` (G, C) for candidate parameter rows ``values`` (G, P)."""
        loss = torch.nan_to_num(loss.T, nan=torch.inf)                     # (C, G)
        S = self.loss.shape[1]
        k = min(S, loss.shape[1])
        cand_loss, idx = torch.topk(loss, k, dim=1, largest=False)
        cand_vals = values[idx]                                           # (C, k, P)
        all_loss = torch.cat([self.loss, cand_loss], 1)
        all_vals = torch.cat([self.values, cand_vals], 1)
        self.loss, keep = torch.topk(all_loss, S, dim=1, largest=False)
        self.values = torch.gather(all_vals, 1, keep.unsqueeze(-1).expand(-1, -1, all_vals.shape[-1]))


class _SharedLoss:
    """Loss of grid predictions ``P (G, K)`` against all curves (shared directions)."""

    def __init__(self, obj: Objective):
        self.obj = obj
        self.WD = (obj.W * obj.D).T.contiguous()                          # (K, C)
        self.Wt = obj.W.T.contiguous()
        self.DWD = (obj.W * obj.D * obj.D).sum(-1)                        # (C,)
        masks, self.group = torch.unique(obj.valid, dim=0, return_inverse=True)
        self.masks = masks                                                # (U, K)

    def _max(self, P: Tensor) -> Tensor:
        """Masked max of each prediction row for each curve's mask → (G, C)."""
        full, arg = P.max(-1)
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
        mode = self.obj.normalization
        if mode == "none":
            return self.DWD - 2 * pwd + pwp
        if mode == "scale":
            k = (pwd / pwp.clamp_min(tiny(P))).clamp_min(0.0)
            return self.DWD - 2 * k * pwd + k * k * pwp
        m = self._max(P).clamp_min(tiny(P))
        return self.DWD - 2 * pwd / m + pwp / (m * m)


def _per_curve_loss(obj: Objective, P: Tensor) -> Tensor:
    """Loss of predictions ``(G, C, K)`` when every curve has its own directions."""
    valid = obj.valid
    if obj.normalization == "max":
        P = P / masked_max(P, valid).clamp_min(tiny(P))
    elif obj.normalization == "scale":
        k = (obj.W * obj.D * P).sum(-1, keepdim=True) / (obj.W * P * P).sum(-1, keepdim=True).clamp_min(tiny(P))
        P = k.clamp_min(0.0) * P
    r = obj.D - P
    return (obj.W * r * r).sum(-1)


def _progress(total: int, show: bool, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not show, desc=desc, leave=False)


def grid_search(obj: Objective, axes: dict[str, Tensor], keep: int = 1, max_memory: float = 256e6,
                progress: bool = False) -> tuple[TopK, bool]:
    """Evaluate every combination of ``axes`` for every curve.

    Returns the ``keep`` best grid points per curve and whether the search was
    interrupted (Ctrl-C stops it early and keeps the best found so far).
    """
    names = list(axes)
    top = TopK(obj.C, keep, len(names), obj.dtype, obj.device)
    layered = isinstance(obj.model, RaghebHancock) and obj.shared and "beta" in axes
    interrupted = False
    try:
        if layered:
            _layered_grid(obj, axes, top, max_memory, progress)
        else:
            _generic_grid(obj, axes, top, max_memory, progress)
    except KeyboardInterrupt:
        warnings.warn("grid search interrupted: returning the best grid points found so far", stacklevel=2)
        interrupted = True
    return top, interrupted


def _shared_fixed(obj: Objective) -> dict[str, Tensor]:
    """The fixed values as scalars; a shared-direction grid needs them equal across curves."""
    for v in obj.fixed.values():
        if bool((v != v[:1]).any()):
            raise ValueError("fixed values that differ between curves need per-curve grids; "
                             "fit the curves separately or use method='gradient'")
    return {k: v[0, 0] for k, v in obj.fixed.items()}


def _cartesian(axes: list[Tensor]) -> Tensor:
    if not axes:
        return torch.zeros((1, 0))
    return torch.cartesian_prod(*axes).reshape(-1, len(axes))


def _generic_grid(obj: Objective, axes: dict[str, Tensor], top: TopK, max_memory: float, progress: bool):
    names = list(axes)
    combos = _cartesian(list(axes.values())).to(obj.dtype)
    per_point = obj.K * 8 * (4 if obj.shared else 4 * obj.C)
    chunk = max(1, int(max_memory // per_point))
    shared_loss = _SharedLoss(obj) if obj.shared else None
    if obj.shared:
        scalars = _shared_fixed(obj)
    else:
        dirs = Directions(*[t.reshape(1, obj.C, obj.K) for t in obj.dirs])
    with _progress(combos.shape[0], progress, "grid") as bar:
        for start in range(0, combos.shape[0], chunk):
            vals = combos[start:start + chunk].to(obj.device)
            G = vals.shape[0]
            x = {n: vals[:, i] for i, n in enumerate(names)}
            if obj.shared:
                fixed = {k: v.expand(G) for k, v in scalars.items()}
                params = {k: v.unsqueeze(-1) for k, v in obj.model.complete({**fixed, **x}).items()}
                P = obj.model.evaluate(params, obj.dirs).expand(G, obj.K)
                loss = shared_loss(P)
            else:
                fixed = {k: v.reshape(1, obj.C) for k, v in obj.fixed.items()}
                full = obj.model.complete({**{k: v.expand(G, obj.C) for k, v in fixed.items()},
                                           **{k: v.unsqueeze(-1).expand(G, obj.C) for k, v in x.items()}})
                P = obj.model.evaluate({k: v.unsqueeze(-1) for k, v in full.items()}, dirs)
                loss = _per_curve_loss(obj, P)
            top.update(loss, vals)
            bar.update(G)


def _layered_grid(obj: Objective, axes: dict[str, Tensor], top: TopK, max_memory: float, progress: bool):
    names = list(axes)
    model = obj.model
    fixed = _shared_fixed(obj)
    outer_names = [n for n in ("slope", "sub_slope", "n") if n in axes]
    inner_names = [n for n in ("beta", "absorption") if n in axes]
    outer = _cartesian([axes[n] for n in outer_names]).to(obj.dtype).to(obj.device)
    inner = _cartesian([axes[n] for n in inner_names]).to(obj.dtype).to(obj.device)
    has_abs = "absorption" in model.parameter_names()
    beta = inner[:, inner_names.index("beta")]
    if "absorption" in inner_names:
        a = inner[:, inner_names.index("absorption")]
    else:
        a = fixed.get("absorption", torch.zeros((), dtype=obj.dtype, device=obj.device)).expand_as(beta) \
            if has_abs else torch.zeros_like(beta)
    coef = torch.stack([beta, -beta * a, beta * a * a, 1 - beta], -1)      # (I, 4)
    n_inner = inner.shape[0]
    chunk = max(1, int(max_memory // (n_inner * obj.K * 8 * 4)))
    loss_fn = _SharedLoss(obj)
    d = obj.dirs
    with _progress(outer.shape[0] * n_inner, progress, "grid") as bar:
        for start in range(0, outer.shape[0], chunk):
            o = outer[start:start + chunk]
            O = o.shape[0]
            vals = {n: o[:, i] for i, n in enumerate(outer_names)}
            vals = {**{k: v.expand(O) for k, v in fixed.items() if k in ("slope", "sub_slope", "n")}, **vals}
            p = model.complete(vals)
            t = layered_terms(d, p["slope"].unsqueeze(-1), p["sub_slope"].unsqueeze(-1), p["n"].unsqueeze(-1),
                              model.correlation)
            u = t.cos2_i + t.cos2_s
            v = t.cos2_i * t.cos2_s
            basis = torch.stack([t.subsurface, t.subsurface * u, t.subsurface * v,
                                 t.surface.expand_as(t.subsurface)], 1)   # (O, 4, K)
            P = torch.einsum("ij,ojk->oik", coef, basis).reshape(O * n_inner, obj.K)
            loss = loss_fn(P)
            cand = torch.cat([o.repeat_interleave(n_inner, 0), inner.repeat(O, 1)], 1)
            order = [(outer_names + inner_names).index(n) for n in names]
            top.update(loss, cand[:, order])
            bar.update(O * n_inner)
