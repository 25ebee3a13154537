"""Every curve solved to a tolerance, so that ∂L/∂θ = 0 holds at the answer (the implicit gradient of
:mod:`torchskin.layers` assumes it).

Each curve is solved to a tolerance on its step and its gradient, or until the loss cannot resolve
a better point (a step's actual and predicted relative reductions both below
:data:`~torchskin.fitting.levenberg_marquardt.LOSS_RESOLUTION`: the forward-difference gradient is at
its noise floor), with an iteration cap that converging curves do not reach. Levenberg–Marquardt
takes every curve for up to :data:`NEWTON_AFTER` iterations; the few still moving then take Newton's
steps with the exact Hessian (:mod:`.newton`: Gauss–Newton converges only linearly along the flat
directions of noisy curves), and those that are not near a minimum yet go on with
Levenberg–Marquardt with β and the scale solved in closed form (:mod:`.projection`), until the cap.

The flat directions: (β, a, n) trade off against each other on retro-reflection curves; the
Gauss–Newton matrix JᵀJ at the optimum is ill-conditioned with n free, and about a hundred times
better with n fixed (the measurement is on the results page, "The scattering layer").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .levenberg_marquardt import LOSS_RESOLUTION, minimize
from .newton import newton_polish
from .objective import Objective
from .projection import LINEAR, ProjectedObjective, projectable

# Levenberg–Marquardt iterations before the curves still moving switch to Newton's method (.newton)
NEWTON_AFTER = 60
# Newton iterations a curve gets: from near its optimum it converges in 1–3; one that does not is
# crawling along a valley and goes back to Levenberg–Marquardt
NEWTON_ITER = 6


@dataclass(frozen=True)
class CurveInfo:
    """How the solve to a tolerance ended for each curve, every field ``(*batch)``.

    ``converged``: a stopping test of :func:`~torchskin.fitting.levenberg_marquardt.minimize`
    passed (step or gradient below the tolerance, a reduction below the loss's resolution, or
    no step lowers the loss), or a Newton step was shorter than √tolerance
    (:func:`~torchskin.fitting.newton.newton_polish`); ``no_data``: the curve has no signal to fit
    (:func:`~torchskin.fitting.coverage.no_signal`); ``iterations``: iterations taken
    (Levenberg–Marquardt and Newton); ``step``: the last accepted step (max norm in the unit box of the bounds).
    """

    converged: Tensor
    no_data: Tensor
    iterations: Tensor
    step: Tensor

    @property
    def status(self) -> np.ndarray:
        """``"converged"``, ``"max_iter"`` (stopped by the iteration cap) or ``"no_data"`` per curve."""
        conv, empty = self.converged.cpu().numpy(), self.no_data.cpu().numpy()
        return np.where(empty, "no_data", np.where(conv, "converged", "max_iter"))


def converge(obj: Objective, z0: Tensor, empty: Tensor, max_iter: int, tolerance: float) -> list[Tensor]:
    """Each curve of ``obj`` from its best start of ``z0`` ``(C, S, P)`` (unit box) to ``tolerance``, in at
    most ``max_iter`` iterations; curves marked ``empty`` ``(C,)`` are not followed past the first stage.

    Returns ``[z (C, P), converged (C,), iterations (C,), last step (C,)]``.
    """
    # no ftol (a loss change that small passes on noisy curves while the parameters still move),
    # only the test that the change is below the loss's rounding
    first = min(max_iter, NEWTON_AFTER)
    sol = _minimize(obj, z0, first, tolerance)
    best = torch.nan_to_num(sol.sse, nan=torch.inf).argmin(1)
    rows = torch.arange(obj.C, device=best.device)
    state = [sol.z[rows, best], sol.converged[rows, best] & ~empty, sol.iterations[rows, best].clone(),
             sol.step[rows, best]]
    if obj.space.names and max_iter > first:
        newton = min(NEWTON_ITER, max_iter - first)
        _continue(obj, state, empty, lambda sub, z: newton_polish(sub, z, newton, tolerance))
        _continue(obj, state, empty, lambda sub, z: _valley(sub, z, max_iter - first - newton, tolerance))
    return state


def _minimize(obj: Objective, z0: Tensor, max_iter: int, tolerance: float):
    """:func:`minimize` with the tolerance's stopping tests; a Ctrl-C is raised again, not returned."""
    sol = minimize(obj, z0, max_iter=max_iter, ftol=0.0, xtol=tolerance, gtol=tolerance, rtol=LOSS_RESOLUTION)
    if sol.interrupted:
        raise KeyboardInterrupt
    return sol


def _continue(obj: Objective, state: list, empty: Tensor, solve) -> None:
    """Run ``solve(objective, z) → (z, converged, iterations, last step)`` on the curves of ``state``
    (z, converged, iterations, step) not converged yet, and update it in place."""
    z, converged, iterations, step = state
    left = (~converged & ~empty).nonzero().squeeze(-1)
    if left.numel() == 0:
        return
    zn, cn, taken, last = solve(obj.subset(left), z[left])
    z, converged, step = z.clone(), converged.clone(), step.clone()
    z[left], converged[left] = zn, cn
    iterations[left] += taken
    step[left] = torch.where(torch.isnan(last), step[left], last)
    state[:] = [z, converged, iterations, step]


def _valley(obj: Objective, z: Tensor, budget: int, tolerance: float):
    """Levenberg–Marquardt from ``z`` ``(C, P)`` for ``budget`` iterations, for the curves Newton's method
    left unconverged: curves crawling along the β–a valley. Where the model allows it, β and the scale
    are solved in closed form at every point (:class:`.projection.ProjectedObjective`), which
    removes the valley from the search."""
    if budget <= 0:
        return z, torch.zeros_like(z[:, 0], dtype=torch.bool), torch.zeros_like(z[:, 0], dtype=torch.long), \
            torch.full_like(z[:, 0], torch.nan)
    projected = projectable(obj)
    solver = ProjectedObjective(obj) if projected else obj
    keep = [j for j, n in enumerate(obj.space.names) if n in solver.space.names]
    sol = _minimize(solver, z[:, keep].unsqueeze(1), budget, tolerance)
    out = z.clone()
    out[:, keep] = sol.z[:, 0]
    if projected:
        beta = solver.beta(solver.space.to_x(sol.z), obj.model.spec(LINEAR).default)[:, 0]
        lo, hi = obj.space.bounds[LINEAR]
        out[:, obj.space.names.index(LINEAR)] = (beta - lo) / (hi - lo)
    return out, sol.converged[:, 0], sol.iterations[:, 0], sol.step[:, 0]
