"""Exhaustive grid search over every curve at once, in memory-bounded chunks.

Models may declare :attr:`~torchskin.models.base.ScatteringModel.linear_parameters`,
which enter the radiance only through the coefficients of a basis
(``linear_basis``/``linear_coefficients``: radiance = Σ_b c_b · basis_b). The grid
evaluates the basis once per point of the other ("outer") parameters and gets
the loss of every combination of the linear ("inner") ones from the moments
Σ w d·basis_b and Σ w basis_b·basis_e — for the layered models β and the
absorption a cost a small matrix product per (slope, n), so the thesis's
5.05 M-point grid becomes 500 model evaluations. Only ``max`` normalization
needs each combination's prediction itself, for its peak.

Curves sharing their directions share the basis (one evaluation for all);
curves with their own directions get their own basis, at C times the cost of
the model evaluations but the same moment algebra; their ``max``-normalized
peaks are taken only where a lower bound of the loss cannot rule a combination
out (see :func:`grid_search`).
"""
from __future__ import annotations

import warnings

import torch
from torch import Tensor

from . import losses
from .objective import Objective


class TopK:
    """The S lowest losses per curve seen so far, with their parameter vectors (ascending)."""

    def __init__(self, C: int, S: int, P: int, dtype, device):
        self.loss = torch.full((C, S), torch.inf, dtype=dtype, device=device)
        self.values = torch.zeros((C, S, P), dtype=dtype, device=device)

    def update(self, loss: Tensor, values: Tensor) -> None:
        """``loss`` (G, C) for candidate parameter rows ``values`` (G, P) that every curve shares."""
        loss = torch.nan_to_num(loss.T, nan=torch.inf)                     # (C, G)
        cand_loss, idx = torch.topk(loss, min(self.loss.shape[1], loss.shape[1]), dim=1, largest=False)
        self.merge(cand_loss, values[idx])

    def merge(self, loss: Tensor, values: Tensor) -> None:
        """``loss`` (C, N) for each curve's own candidates ``values`` (C, N, P)."""
        all_loss = torch.cat([self.loss, torch.nan_to_num(loss, nan=torch.inf)], 1)
        all_vals = torch.cat([self.values, values], 1)
        ranked, keep = torch.topk(all_loss, self.loss.shape[1], dim=1, largest=False)
        self.loss = ranked
        self.values = torch.gather(all_vals, 1, keep.unsqueeze(-1).expand(-1, -1, all_vals.shape[-1]))

    @property
    def found(self) -> Tensor:
        """``(C,)``: True where at least one grid point was evaluated."""
        return torch.isfinite(self.loss[:, 0])


def _progress(total: int, show: bool, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not show, desc=desc, leave=False)


def shared_fixed(obj: Objective) -> dict[str, Tensor]:
    """The fixed values as scalars; a shared-direction grid needs them equal across curves."""
    for v in obj.fixed.values():
        if bool((v != v[:1]).any()):
            raise ValueError("fixed values that differ between curves need per-curve grids; "
                             "fit the curves separately or use method='gradient'")
    return {k: v[0, 0] for k, v in obj.fixed.items()}


def _cartesian(axes: list[Tensor], dtype, device) -> Tensor:
    if not axes:
        return torch.zeros((1, 0), dtype=dtype, device=device)
    return torch.cartesian_prod(*axes).reshape(-1, len(axes)).to(dtype=dtype, device=device)


def grid_search(obj: Objective, axes: dict[str, Tensor], keep: int = 1, max_memory: float = 256e6, *,
                progress: bool = False) -> tuple[TopK, bool]:
    """Evaluate every combination of ``axes`` for every curve.

    Returns the ``keep`` best grid points per curve and whether the search was
    interrupted (Ctrl-C stops it early and keeps the best found so far; see
    :attr:`TopK.found` for the curves it reached).

    With their own directions and ``max`` normalization the curves' peaks would
    cost a prediction per (combination, curve). Instead each curve's
    combinations are ranked by a lower bound of their loss from the moments
    alone (see ``_PerCurveGrid._bound``) and their exact losses taken in that
    order until the bound exceeds the ``keep``-th best exact loss found: the
    result is that of the exhaustive search.
    """
    names = list(axes)
    model = obj.model
    inner_names = [n for n in names if n in model.linear_parameters]
    outer_names = [n for n in names if n not in inner_names]
    outer = _cartesian([axes[n] for n in outer_names], obj.dtype, obj.device)
    inner = _cartesian([axes[n] for n in inner_names], obj.dtype, obj.device)
    order = [(outer_names + inner_names).index(n) for n in names]
    I = inner.shape[0]
    fixed = shared_fixed(obj) if obj.shared else {k: v.reshape(1, obj.C) for k, v in obj.fixed.items()}
    search = _SharedGrid(obj, fixed) if obj.shared else _PerCurveGrid(obj, fixed)
    coef = search.coefficients(dict(zip(inner_names, inner.unbind(-1))))
    budget = max_memory / obj.D.element_size()                          # in tensor elements
    chunk = max(1, int(budget // search.bytes_per_outer(I, coef.shape[-1])))
    top = TopK(obj.C, keep, len(names), obj.dtype, obj.device)
    interrupted = False
    try:
        with _progress(outer.shape[0] * I, progress, "grid") as bar:
            for start in range(0, outer.shape[0], chunk):
                o = outer[start:start + chunk]
                cand = torch.cat([o.repeat_interleave(I, 0), inner.repeat(o.shape[0], 1)], 1)[:, order]
                search.search(top, dict(zip(outer_names, o.unbind(-1))), coef, cand, budget)   # cand (O·I, P)
                bar.update(o.shape[0] * I)
    except KeyboardInterrupt:
        warnings.warn("grid search interrupted: returning the best grid points found so far", stacklevel=2)
        interrupted = True
    return top, interrupted


class _SharedGrid:
    """Curves with one set of directions: one basis ``(O, B, K)`` for all of them."""

    def __init__(self, obj: Objective, fixed: dict[str, Tensor]):
        self.obj, self.fixed = obj, fixed
        self.pairwise = losses.PairwiseSSE(obj.D, obj.valid, obj.W, obj.normalization)

    def coefficients(self, inner: dict[str, Tensor]) -> Tensor:
        I = next(iter(inner.values())).shape[0] if inner else 1
        p = {**{k: v.expand(I) for k, v in self.fixed.items()}, **inner}
        return self.obj.model.linear_coefficients(p).expand(I, -1)      # (I, B)

    def bytes_per_outer(self, I: int, B: int) -> int:
        return (B + B * B + 2 * I) * self.obj.K + (B + B * B + 4 * I) * self.obj.C

    def search(self, top: TopK, outer: dict[str, Tensor], coef: Tensor, cand: Tensor, budget: float) -> None:
        """Merge the losses of the outer points ``outer`` (O,) × the inner ``coef`` (I, B) into ``top``."""
        obj, model, pw = self.obj, self.obj.model, self.pairwise
        O = next(iter(outer.values())).shape[0] if outer else 1
        p = model.complete({**{k: v.expand(O) for k, v in self.fixed.items()}, **outer})
        basis = model.linear_basis({k: v.unsqueeze(-1) for k, v in p.items()}, obj.dirs)
        basis = basis.expand(O, -1, obj.K)                              # (O, B, K)
        B, I = basis.shape[1], coef.shape[0]
        bd = basis @ pw.WD                                              # (O, B, C)
        gram = (basis.unsqueeze(2) * basis.unsqueeze(1)).reshape(O, B * B, obj.K) @ pw.Wt   # (O, BB, C)
        pwd = torch.einsum("ib,obc->oic", coef, bd)
        cc = (coef.unsqueeze(-1) * coef.unsqueeze(-2)).reshape(I, B * B)
        pwp = torch.einsum("if,ofc->oic", cc, gram)
        peak = None
        if obj.normalization == "max":
            P = torch.einsum("ib,obk->oik", coef, basis).reshape(O * I, obj.K)
            peak = pw.peak(P).reshape(O, I, -1)
        loss = losses.expanded_sse_no_grad(pw.DWD, pwd, pwp, peak, obj.normalization)
        top.update(loss.reshape(O * I, obj.C), cand)


class _PerCurveGrid:
    """Curves with their own directions: a basis ``(O, C, B, K)`` per curve."""

    def __init__(self, obj: Objective, fixed: dict[str, Tensor]):
        self.obj, self.fixed = obj, fixed
        self.dirs = obj.dirs.map(lambda t: t.reshape(1, obj.C, obj.K))
        self.WD = obj.W * obj.D
        self.DWD = (self.WD * obj.D).sum(-1)
        # the bound and the exact loss come from the same moments by different roundings
        self.slack = 100 * torch.finfo(obj.dtype).eps * self.DWD
        self.masked = not bool(obj.valid.all())
        self.data_peak = torch.where(obj.valid, obj.D, torch.full_like(obj.D, -torch.inf)).argmax(-1).reshape(1, -1, 1)

    def coefficients(self, inner: dict[str, Tensor]) -> Tensor:
        I = next(iter(inner.values())).shape[0] if inner else 1
        p = {**self.fixed, **{k: v.unsqueeze(-1) for k, v in inner.items()}}
        c = self.obj.model.linear_coefficients(p)
        c = c.reshape(1, 1, -1) if c.dim() == 1 else c
        return c.expand(I, self.obj.C, c.shape[-1])                     # (I, C, B)

    def bytes_per_outer(self, I: int, B: int) -> int:
        # the basis, its moments, the bound and its sorted copy with indices; the exact peaks are bounded apart
        return self.obj.C * ((2 * B + 2) * self.obj.K + B + B * B + 7 * I)

    def _moments(self, outer: dict[str, Tensor], coef: Tensor):
        """Basis ``(O, C, B, K)``, Σ w d p and Σ w p² ``(O, I, C)``."""
        obj, model = self.obj, self.obj.model
        C, K = obj.C, obj.K
        p = model.complete({**self.fixed, **{k: v.reshape(-1, 1) for k, v in outer.items()}})
        O = next(iter(outer.values())).shape[0] if outer else 1
        basis = model.linear_basis({k: v.unsqueeze(-1) for k, v in p.items()}, self.dirs)
        basis = basis.expand(O, C, -1, K)                               # (O, C, B, K)
        bd = (basis @ self.WD.unsqueeze(-1)).squeeze(-1)                # (O, C, B)
        gram = (basis * obj.W.unsqueeze(-2)) @ basis.transpose(-1, -2)  # (O, C, B, B)
        pwd = torch.einsum("icb,ocb->oic", coef, bd)
        pwp = torch.einsum("icb,ice,ocbe->oic", coef, coef, gram)
        return basis, pwd, pwp

    def search(self, top: TopK, outer: dict[str, Tensor], coef: Tensor, cand: Tensor, budget: float) -> None:
        """Merge the losses of the outer points ``outer`` (O,) × the inner ``coef`` (I, C, B) into ``top``."""
        obj = self.obj
        basis, pwd, pwp = self._moments(outer, coef)
        O, I = basis.shape[0], coef.shape[0]
        if obj.normalization == "max" and I > 1:
            self._best_first(top, basis, coef, pwd, pwp, cand, budget)
            return
        peak = None
        if obj.normalization == "max":
            P = torch.einsum("icb,ocbk->oick", coef, basis)
            if self.masked:
                P = torch.where(obj.valid, P, torch.full_like(P, -torch.inf))
            peak = P.amax(-1)
        loss = losses.expanded_sse_no_grad(self.DWD, pwd, pwp, peak, obj.normalization)
        top.update(loss.reshape(O * I, obj.C), cand)

    def _best_first(self, top: TopK, basis: Tensor, coef: Tensor, pwd: Tensor, pwp: Tensor, cand: Tensor,
                    budget: float) -> None:
        """Exact max-normalized losses, per curve in the order of their lower bound, in windows that
        double, until every curve's next bound exceeds its ``keep``-th best exact loss so far."""
        O, C = basis.shape[:2]
        I = coef.shape[0]
        ordered, rank = self._bound(basis, coef, pwd, pwp).reshape(O * I, C).T.sort(1)   # (C, O·I)
        flat = basis.reshape(O * C, *basis.shape[2:])
        pos, width = 0, max(32, 2 * top.loss.shape[1])
        while pos < O * I:
            window = rank[:, pos:pos + width]                                            # (C, w)
            live = ordered[:, pos:pos + width] <= (top.loss[:, -1] + self.slack).unsqueeze(1)
            if not bool(live.any()):
                break
            c, j = live.nonzero(as_tuple=True)
            g = window[c, j]
            o, i = g // I, g % I
            loss = torch.full(window.shape, torch.inf, dtype=pwd.dtype, device=pwd.device)
            loss[c, j] = losses.expanded_sse_no_grad(self.DWD[c], pwd[o, i, c], pwp[o, i, c],
                                             self._peaks(flat, coef, o * C + c, i, c, budget), "max")
            top.merge(loss, cand[window])
            pos, width = pos + width, 2 * width

    def _peaks(self, flat: Tensor, coef: Tensor, oc: Tensor, i: Tensor, c: Tensor, budget: float) -> Tensor:
        """Masked max of the predictions Σ_b coef[i, c, b] · flat[oc, b] ``(n,)`` for the index vectors ``(n,)``."""
        B, K = flat.shape[1:]
        step = max(1, int(budget // (4 * (B + 1) * K)))
        out = []
        for s in range(0, oc.numel(), step):
            part = slice(s, s + step)
            P = torch.bmm(coef[i[part], c[part]].unsqueeze(1), flat[oc[part]]).squeeze(1)    # (n, K)
            if self.masked:
                P = torch.where(self.obj.valid[c[part]], P, torch.full_like(P, -torch.inf))
            out.append(P.amax(-1))
        return torch.cat(out)

    def _bound(self, basis: Tensor, coef: Tensor, pwd: Tensor, pwp: Tensor) -> Tensor:
        """A lower bound ``(O, I, C)`` of the max-normalized loss DWD − 2 pwd t + pwp t², t = 1/peak.

        The peak is at least the prediction's largest value at a few probe
        points (each basis function's own peak and the data's) and at most
        Σ_b of each term's largest value, which bound t on both sides; the
        parabola in t is minimized over that interval.
        """
        valid = self.obj.valid.unsqueeze(-2)
        if self.masked:
            high = torch.where(valid, basis, torch.full_like(basis, -torch.inf))
            low = torch.where(valid, basis, torch.full_like(basis, torch.inf)).amin(-1)
        else:
            high, low = basis, basis.amin(-1)
        top_at = high.argmax(-1, keepdim=True)
        probes = torch.cat([top_at.squeeze(-1), self.data_peak.expand(basis.shape[0], -1, -1)], -1)  # (O, C, Q)
        at = torch.gather(basis, -1, probes.unsqueeze(-2).expand(-1, -1, basis.shape[-2], -1))    # (O, C, B, Q)
        m_lo = torch.einsum("icb,ocbq->oicq", coef, at).amax(-1)                # (O, I, C)
        high = torch.gather(high, -1, top_at).squeeze(-1)                       # (O, C, B)
        m_hi = torch.einsum("icb,ocb->oic", coef.clamp_min(0), high) + \
            torch.einsum("icb,ocb->oic", coef.clamp_max(0), low)
        positive = m_lo > 0                  # then 0 < m_lo ≤ peak ≤ m_hi
        t_hi = torch.where(positive, 1 / losses.positive_or_one(m_lo), torch.full_like(m_lo, torch.inf))
        t_lo = torch.where(positive, 1 / losses.positive_or_one(m_hi), torch.zeros_like(m_hi))
        t = torch.minimum(losses.least_squares_scale(pwd, pwp).maximum(t_lo), t_hi)
        return self.DWD - 2 * pwd * t + pwp * t * t
