"""The layered models' fit with β and the curve's scale solved in closed form (variable projection).

Under ``"scale"`` normalization the fitted curve of a layered model is
k · (β P₁ + (1 − β) P₀), where P_β = Σ_b c_b(β, a) · basis_b is the model's
:meth:`~torchskin.models.base.ScatteringModel.linear_basis` combined with its
``linear_coefficients`` at β = 1 and β = 0 (the coefficients are affine in β).
So (kβ, k(1 − β)) ranges over the cone spanned by the bounds' two rays
s·(β_lo P₁ + (1 − β_lo) P₀) + t·(β_hi P₁ + (1 − β_hi) P₀), s, t ≥ 0, and the best
β and k of any (slope, n, a) follow from a 2 × 2 non-negative least-squares
problem. Levenberg–Marquardt then moves only the other parameters: the β–a–n
valley of the full problem (see :mod:`.converge`), along which the
full solve crawls, is gone from the search, and the optimum is the full
problem's (the profile of a minimum is the minimum).
"""
from __future__ import annotations

import torch
from torch import Tensor

from .levenberg_marquardt import batch_independent_rows
from .objective import Objective
from .space import SearchSpace

LINEAR = "beta"


def projectable(obj: Objective) -> bool:
    """Whether :class:`ProjectedObjective` applies: ``"scale"`` normalization, β free and among the
    model's linear parameters, with coefficients affine in β."""
    model, space = obj.model, obj.space
    if obj.normalization != "scale" or LINEAR not in space.names or LINEAR not in model.linear_parameters:
        return False
    probe = {n: torch.full((3,), 0.3, dtype=torch.float64) for n in model.linear_parameters}
    ends = [model.linear_coefficients({**probe, LINEAR: torch.full((3,), b, dtype=torch.float64)})
            for b in (0.0, 0.3, 1.0)]
    return bool(torch.allclose(ends[1], 0.7 * ends[0] + 0.3 * ends[2]))


class ProjectedObjective(Objective):
    """``obj`` with β (and the scale) eliminated: free parameters ``obj.space.names`` without β.

    :meth:`residuals`, :meth:`loss` and :meth:`residuals_and_jacobian` take the
    same arguments as :class:`~torchskin.fitting.objective.Objective`'s, so
    :func:`~torchskin.fitting.levenberg_marquardt.minimize` runs on it unchanged;
    :meth:`beta` gives the β of the best cone point.
    """

    def __init__(self, obj: Objective):
        self.__dict__.update(obj.__dict__)
        space = obj.space
        names = tuple(n for n in space.names if n != LINEAR)
        self.space = SearchSpace(names, {n: space.bounds[n] for n in names}, space.fixed, space.unidentified)
        self.rays = space.bounds[LINEAR]
        self.held = obj.held[:, [j for j, n in enumerate(space.names) if n != LINEAR]]

    def _params(self, x: dict[str, Tensor]) -> dict[str, Tensor]:
        """Free values ``(C, S, ...)`` joined by the fixed ones, tied ones derived, ready for ``(..., K)``."""
        first = next(iter(x.values()))
        fixed = {k: v.reshape((-1,) + (1,) * (first.dim() - 1)).expand_as(first) for k, v in self.fixed.items()}
        return {k: v.unsqueeze(-1) for k, v in self.model.complete({**fixed, **x}).items()}

    def _residuals_from(self, basis: Tensor, p: dict[str, Tensor], *, stencil: bool = False):
        """Residuals ``(C, S, ..., K)`` at the best cone point of ``basis`` ``(C, S, ..., B, K)`` with the
        linear parameters of ``p``, and the cone weights ``(C, S, ..., 2)``; with ``stencil``, every
        point along dim 2 on the cone face of the first (see :func:`_nonnegative_2x2`)."""
        extra = basis.dim() - 3
        shape = (self.C,) + (1,) * extra + (self.K,)
        w, d = self.W.reshape(shape), self.D.reshape(shape)
        lin = {n: p[n].squeeze(-1) for n in self.model.linear_parameters if n != LINEAR}
        ends = []
        for b in self.rays:
            c = self.model.linear_coefficients({**lin, LINEAR: torch.full_like(basis[..., 0, 0], b)})
            ends.append((c.unsqueeze(-1) * basis).sum(-2))
        Q = torch.stack(ends, -2)                                              # (C, S, ..., 2, K)
        wq = w.unsqueeze(-2) * Q
        g = batch_independent_rows(wq) @ batch_independent_rows(Q).transpose(-1, -2)
        b = (wq * d.unsqueeze(-2)).sum(-1)
        st, face = _nonnegative_2x2(g, b)
        if stencil:
            st, _ = _nonnegative_2x2(g, b, face[:, :, :1])
        r = torch.sqrt(w) * (d - (st.unsqueeze(-1) * Q).sum(-2))
        return torch.where(self.valid.reshape(shape), r, torch.zeros_like(r)), st

    def residuals(self, x: dict[str, Tensor]) -> Tensor:
        """Residuals ``(C, S, K)`` at the best β and scale of every point ``x``."""
        p = self._params(x)
        return self._residuals_from(self.model.linear_basis(p, self.dirs), p)[0]

    def _stencil(self, x: dict[str, Tensor], offsets: list, h: dict[str, float]) -> Tensor:
        """Residuals ``(C, S, M, K)`` at ``x`` moved by each of the M ``offsets`` (tuples of (parameter
        index, ±1) pairs, the first empty) times ``h``, all on the cone face of ``x``, in one batch: a
        basis per distinct move of the nonlinear parameters (a move in a linear one reuses it)."""
        names = self.space.names
        points = [{**x, **{names[i]: x[names[i]] + sign * h[names[i]] for i, sign in o}} for o in offsets]
        p = self._params({k: torch.stack([pt[k] for pt in points], -1) for k in x})
        nonlinear = {i for i, n in enumerate(names) if n not in self.model.linear_parameters}
        keys = [tuple(sorted(t for t in o if t[0] in nonlinear)) for o in offsets]
        unique = list(dict.fromkeys(keys))
        first = [keys.index(k) for k in unique]
        basis = self.model.linear_basis({k: v[..., first, :] for k, v in p.items()}, self.dirs)
        which = torch.tensor([unique.index(k) for k in keys], device=basis.device)
        return self._residuals_from(basis.index_select(2, which), p, stencil=True)[0]

    def residuals_and_jacobian(self, x: dict[str, Tensor], steps: dict[str, float], *, central: bool = False
                               ) -> tuple[Tensor, Tensor]:
        """Residuals ``(C, S, K)`` and their forward-difference Jacobian ``(C, S, K, P)`` (``steps``), β
        projected out at every point of the stencil."""
        if central:
            raise ValueError("central: the projected objective takes forward differences only")
        P = len(self.space.names)
        r = self._stencil(x, [()] + [((i, 1),) for i in range(P)], steps)      # (C, S, 1 + P, K)
        hv = torch.tensor([steps[n] for n in self.space.names], dtype=r.dtype, device=r.device)
        return r[:, :, 0], ((r[:, :, 1:] - r[:, :, :1]) / hv[:, None]).transpose(-1, -2)

    def loss(self, x: dict[str, Tensor]) -> Tensor:
        r = self.residuals(x)
        return (r * r).sum(-1)

    def beta(self, x: dict[str, Tensor], default: float) -> Tensor:
        """β ``(C, S)`` of the best cone point at ``x`` (``default`` where the best scale is zero)."""
        p = self._params(x)
        st = self._residuals_from(self.model.linear_basis(p, self.dirs), p)[1]
        lo, hi = self.rays
        total = st.sum(-1)
        beta = (st[..., 0] * lo + st[..., 1] * hi) / torch.where(total > 0, total, torch.ones_like(total))
        return torch.where(total > 0, beta.clamp(lo, hi), torch.full_like(beta, default))


def _nonnegative_2x2(g: Tensor, b: Tensor, face: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """argmin over s, t ≥ 0 of ‖y − s q₁ − t q₂‖² from the Gram matrix ``g`` ``(..., 2, 2)`` and
    ``b = (q₁·y, q₂·y)`` ``(..., 2)``: the interior solution where it is feasible, else the better
    of the two edges. Returns the weights ``(..., 2)`` and the face ``(...)`` they lie on (0: interior,
    1: t = 0, 2: s = 0); a given ``face`` (broadcastable) is used instead of the best one, with its
    unconstrained solution, so that a finite-difference stencil sees one smooth function."""
    g11, g12, g22 = g[..., 0, 0], g[..., 0, 1], g[..., 1, 1]
    b1, b2 = b[..., 0], b[..., 1]
    det = g11 * g22 - g12 * g12
    ok = det > 1e-12 * g11 * g22
    safe = torch.where(ok, det, torch.ones_like(det))
    s, t = (g22 * b1 - g12 * b2) / safe, (g11 * b2 - g12 * b1) / safe
    e1 = b1 / torch.where(g11 > 0, g11, torch.ones_like(g11))
    e2 = b2 / torch.where(g22 > 0, g22, torch.ones_like(g22))
    if face is None:
        inside = ok & (s >= 0) & (t >= 0)
        c1, c2 = e1.clamp_min(0), e2.clamp_min(0)
        # the reduction of the loss, 2 b·x − xᵀ g x, of each edge's point
        first = c1 * (2 * b1 - c1 * g11) >= c2 * (2 * b2 - c2 * g22)
        face = torch.where(inside, 0, torch.where(first, 1, 2))
        e1, e2 = c1, c2
    zero = torch.zeros_like(s)
    s = torch.where(face == 0, s, torch.where(face == 1, e1, zero))
    t = torch.where(face == 0, t, torch.where(face == 2, e2, zero))
    return torch.stack([s, t], -1), face
