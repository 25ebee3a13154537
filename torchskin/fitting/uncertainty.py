"""Standard errors from the Gauss–Newton (Laplace) approximation at the optimum."""
from __future__ import annotations

import warnings

import torch
from torch import Tensor

from .levenberg_marquardt import jacobian_step
from .objective import NoTangentsError, Objective


def standard_errors(obj: Objective, values: Tensor, rcond: float = 1e-10, *, exact: bool = True
                    ) -> tuple[Tensor, Tensor]:
    """Per-parameter standard errors ``(C, P)`` and the condition number ``(C,)``.

    cov = s² (JᵀJ)⁻¹ with J the Jacobian of the residuals in physical units at ``values`` ``(C, P)``
    and s² = SSE / (K − p). J is exact (forward-mode automatic differentiation,
    :meth:`~Objective.residuals_and_exact_jacobian`), or with ``exact=False`` taken by central
    differences (steps ε^(1/3) of each parameter's fit range, so float32 gives the errors of
    float64 to ~ε^(2/3)); a model that forward-mode AD cannot follow (it detaches a parameter) gets the
    central differences too, with a warning (:func:`_jacobian`). A parameter that loads on a direction the data do not
    constrain (eigenvalue below ``rcond`` of the largest) gets an infinite error.
    """
    names = obj.space.names
    r, J = _jacobian(obj, {n: values[:, j:j + 1] for j, n in enumerate(names)}, values, exact)
    r, J = r[:, 0], J[:, 0]
    J = J * ~obj.held.unsqueeze(1)                                # held parameters are not estimated
    P = len(names)
    dof = (obj.count - P).clamp_min(1).to(r.dtype)
    s2 = (r * r).sum(-1) / dof
    # the small (P, P) algebra in float64 whatever the fit's dtype: a float32 eigh would see
    # eigenvalues below ~1e-7 of the largest as noise
    Jd = J.double()
    H = torch.einsum("ckp,ckq->cpq", Jd, Jd)
    evals, evecs = torch.linalg.eigh(H)
    top = evals[:, -1:].clamp_min(1e-300)
    ok = evals > rcond * top
    inv = torch.where(ok, 1.0 / torch.where(ok, evals, torch.ones_like(evals)), torch.zeros_like(evals))
    cov = torch.einsum("cpm,cm,cqm->cpq", evecs, inv, evecs) * s2.double()[:, None, None]
    null_load = torch.einsum("cpm,cm->cp", evecs ** 2, (~ok).to(evecs.dtype))
    se = torch.sqrt(cov.diagonal(dim1=-2, dim2=-1).clamp_min(0))
    se = torch.where(null_load > 1e-6, torch.full_like(se, torch.inf), se).to(J.dtype)
    se = torch.where(obj.held, torch.zeros_like(se), se)
    cond = (evals[:, -1] / evals[:, 0].clamp_min(1e-300)).to(J.dtype)
    return se, cond


def _central(obj: Objective, x: dict[str, Tensor], values: Tensor) -> tuple[Tensor, Tensor]:
    steps = {n: jacobian_step(values.dtype, central=True) * float(w) for n, w in zip(obj.space.names,
                                                                                      obj.space.widths(values))}
    return obj.residuals_and_jacobian(x, steps, central=True)


def _jacobian(obj: Objective, x: dict[str, Tensor], values: Tensor, exact: bool) -> tuple[Tensor, Tensor]:
    """Residuals ``(C, 1, K)`` and their Jacobian ``(C, 1, K, P)``: exact, unless ``exact`` is False or
    forward-mode AD lost a free parameter's tangents (a model that detaches it, or computes outside
    torch), whose curves central differences then take, with a warning.

    A lost tangent reads as a column of zeros; a column that is zero in forward mode but not under
    central differences is one: its change over the parameter's range above 1e-6 of the curve's data
    (|√w d|), well above their rounding.
    """
    if not exact:
        return _central(obj, x, values)
    try:
        r, J = obj.residuals_and_exact_jacobian(x)
    except NoTangentsError as exc:
        _warn_lost(str(exc))
        return _central(obj, x, values)
    zero = (J[:, 0] == 0).all(-2) & ~obj.held                                      # (C, P)
    rows = zero.any(-1).nonzero().squeeze(-1)
    if rows.numel() == 0:
        return r, J
    sub = obj.subset(rows)
    _, Jc = _central(sub, {n: v[rows] for n, v in x.items()}, values[rows])
    change = Jc[:, 0].abs().amax(-2) * sub.space.widths(values)                    # (R, P)
    gone = zero[rows] & (change > 1e-6 * torch.sqrt((sub.W * sub.D * sub.D).sum(-1, keepdim=True)))
    if not bool(gone.any()):
        return r, J
    names = [n for n, g in zip(obj.space.names, gone.any(0).tolist()) if g]
    _warn_lost(f"{type(obj.model).__name__}: forward-mode AD carried no tangent from {names} to the residuals")
    J = J.clone()
    J[rows] = torch.where(gone.any(-1)[:, None, None, None], Jc, J[rows])
    return r, J


def _warn_lost(what: str) -> None:
    warnings.warn(f"standard errors: {what}; they are taken from central differences instead", RuntimeWarning,
                  stacklevel=4)
