"""Newton's method with the exact Hessian, for the curves Levenberg–Marquardt is slow to finish.

Gauss–Newton's JᵀJ leaves out S = Σ_k r_k ∇²r_k. On noisy curves S is as large
as JᵀJ along the flat (β, a, n) directions of the layered models (see
:mod:`.converge`), so Levenberg–Marquardt's steps there overshoot and
alternate, converging linearly (by ~0.85 per step), and a few percent of the
curves need 60–200 iterations. Newton's steps with the true Hessian (differences
of autograd's gradient) converge quadratically: a handful of
iterations finish them, in one batch.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from .levenberg_marquardt import jacobian_step
from .objective import Objective


def derivatives(obj: Objective, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Loss ``(C,)``, gradient ``(C, P)`` and Hessian ``(C, P, P)`` of every curve at the physical
    parameters ``x`` ``(C, P)`` (``obj.space.names`` order).

    The gradient is autograd's; the Hessian is its forward difference over √ε of each parameter's
    range (relative error ~√ε ≈ 1e-8, ample for Newton's steps), from one backward through the
    1 + P points stacked as starts: autograd's own Hessian (a second backward per row, as the
    implicit gradient takes it) costs twice as much on 768 curves.
    """
    C, P = x.shape
    h = jacobian_step(x.dtype) * obj.space.widths(x)
    points = x.detach().unsqueeze(1) + torch.cat([torch.zeros_like(h).unsqueeze(0), torch.diag(h)])   # (C, 1 + P, P)
    with torch.enable_grad():
        points.requires_grad_(True)
        loss = obj.loss({n: points[..., j] for j, n in enumerate(obj.space.names)})   # (C, 1 + P)
        g = torch.autograd.grad(loss.sum(), points)[0]
    H = (g[:, 1:] - g[:, :1]) / h[:, None]
    return loss[:, 0].detach(), g[:, 0], 0.5 * (H + H.transpose(-1, -2))


def newton_polish(obj: Objective, z: Tensor, max_iter: int, tolerance: float
                  ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Damped Newton iterations from the unit-box points ``z`` ``(C, P)``, each curve until converged.

    Parameters on a bound with the gradient pushing outwards are held (the active set of
    :func:`~torchskin.fitting.levenberg_marquardt.minimize`); the damping μ · |diag H| grows tenfold
    when a step does not lower the loss. A curve whose Hessian on the free parameters is not positive
    definite is not near a minimum: it stops there, unconverged, for the caller's solver.
    A curve has converged when its step is shorter than √``tolerance`` in the unit box: the error
    after a Newton step is of the order of its square.

    Returns the points ``(C, P)``, whether each converged, the iterations taken ``(C,)`` and the
    last accepted step (max norm, NaN if none).
    """
    C, P = z.shape
    z = z.clone()
    scale = obj.space.widths(z)
    lo = obj.space.lower_bounds(z)
    mu = torch.full((C,), 1e-9, dtype=z.dtype, device=z.device)
    active = torch.ones(C, dtype=torch.bool, device=z.device)
    converged = torch.zeros_like(active)
    taken = torch.zeros(C, dtype=torch.long, device=z.device)
    last = torch.full((C,), math.nan, dtype=z.dtype, device=z.device)
    for _ in range(max_iter):
        idx = active.nonzero().squeeze(-1)
        if idx.numel() == 0:
            break
        sub, za = obj.subset(idx), z[idx]
        loss, g, H = derivatives(sub, lo + scale * za)
        g, H = g * scale, H * scale[:, None] * scale[None, :]                  # unit box
        held = ((za <= 0) & (g > 0)) | ((za >= 1) & (g < 0)) | sub.held
        free = (~held).to(z.dtype)
        H = H * free.unsqueeze(-1) * free.unsqueeze(-2) + torch.diag_embed(1 - free)
        d = H.diagonal(dim1=-2, dim2=-1).abs()
        A = H + (mu[idx, None] * d).diag_embed()
        factor, bad = torch.linalg.cholesky_ex(A)
        # an indefinite Hessian: away from a minimum, where Newton's steps do not help; back to the caller
        active[idx[bad != 0]] = False
        step = -torch.cholesky_solve((g * free).unsqueeze(-1), factor).squeeze(-1) * free
        step = torch.nan_to_num(step, nan=0.0, posinf=0.0, neginf=0.0).clamp(-0.25, 0.25)
        z_try = (za + step).clamp(0.0, 1.0)
        loss_try = sub.loss(sub.space.to_x(z_try.unsqueeze(1)))[:, 0]
        better = (loss_try <= loss) & torch.isfinite(loss_try)
        moved = (z_try - za).abs().amax(-1)
        z[idx] = torch.where(better.unsqueeze(-1), z_try, za)
        last[idx] = torch.where(better, moved, last[idx])
        mu[idx] = torch.where(better, mu[idx] / 10, mu[idx] * 10).clamp(1e-12, 1e6)
        taken[idx] += 1
        # a step this short is within rounding of the optimum whether or not it lowers the loss
        done = moved <= math.sqrt(tolerance)
        converged[idx] = done & (bad == 0)
        active[idx] &= ~done
    return z, converged, taken, last
