"""Method ``"gradient"``: a batched, bounded Levenberg–Marquardt for all curves and starts at once.

The Jacobian of the residuals is taken by forward differences
(:meth:`~torchskin.fitting.objective.Objective.residuals_and_jacobian`)
whose step is scaled to the dtype (√ε of the unit box), evaluated by the
model as one stencil (:meth:`~torchskin.models.base.ScatteringModel.evaluate_perturbed`,
which the layered models answer reusing their terms for steps in β and a).

Parameters are optimized in the unit box z = (x − lo)/(hi − lo) ∈ [0, 1]^P,
with steps projected back into it and parameters that rest on a bound with the
gradient pushing outwards held for that step (an active set, as in MINPACK's
bounded variants). A smooth unconstrained map such as the models' own
x = lo + (hi − lo)(1 + sin u)/2 would be free of bounds, but it is flat at the
bounds, where many real optima lie (absorption a = 0, n at its limit): there
the optimizer would only crawl towards them. A parameter on a bound that the step itself
would push outwards is held too, and the step solved again without it (:func:`_damped_step`).

Each trial point is evaluated with its whole Jacobian stencil (whose base point it is), so an
accepted step has the normal equations of its new point at hand; a rejected step leaves its point
where it was, with its normal equations, and only the damping changes. Where the accepted steps shrink by a constant ratio (the linear convergence of
Gauss–Newton along a flat direction), their limit is tried (:func:`_extrapolate`).
The pairs still moving are kept compact, so that an iteration's cost follows their number; of two
starts of a curve that meet, only the lower is followed (:func:`_followed`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, fields

import torch
from torch import Tensor
from tqdm.auto import tqdm

from .objective import Objective

MAX_STEP = 0.25  # at most a quarter of each parameter's range per step (trust region)
PRUNE_AFTER, PRUNE_RATIO = 10, 3.0
# two starts of a curve this close (max norm in the unit box) are in one basin: only the lower is followed
SAME_POINT = 3e-4
# iterations that keep Marquardt's λ/3 after an accepted step and 10λ after a rejected one, before Nielsen's
# gain-ratio update takes over: the first steps choose among the basins of multi-modal curves, and the cautious
# rule chooses better there (Nielsen's rule from the first iteration sends some of the layer's benchmark curves to
# other minima; after five it leaves them where they were, in fewer iterations than Marquardt's rule throughout)
GAIN_RATIO_AFTER = 5
FTOL, XTOL, GTOL = 1e-10, 1e-10, 1e-10
# relative loss changes below this are rounding in float64 (the solvers' dtype): the loss of K points with
# residuals ~1 % of data ~1 is summed from terms each rounded to ~1e-14 of itself (~1e-13 of L); ten times that
LOSS_RESOLUTION = 1e-12


def jacobian_step(dtype: torch.dtype, *, central: bool = False) -> float:
    """Finite-difference step in the unit box that balances truncation and rounding: √ε of the dtype
    for forward differences (float32: 3.5e-4, float64: 1.5e-8), ε^(1/3) for central ones (float32:
    4.9e-3, float64: 6.1e-6)."""
    eps = torch.finfo(dtype).eps
    return eps ** (1 / 3) if central else eps ** 0.5


@dataclass
class Solution:
    """What :func:`minimize` found for every (curve, start), each ``(C, S)`` (``z`` ``(C, S, P)``).

    ``converged``: a stopping test passed (relative loss change below ``ftol`` on an
    accepted step, a step below ``xtol`` of the box, the gradient's cosine with the
    residuals below ``gtol``, the actual and the predicted relative reductions of a step
    both below ``rtol``, a zero loss, or no step that lowers the loss at the largest
    damping); else the iteration cap stopped it (or a pruning of a losing start).
    ``step``: the max-norm of the last accepted step in the unit box.
    """

    z: Tensor
    sse: Tensor
    iterations: Tensor
    step: Tensor
    converged: Tensor
    interrupted: bool = False


def minimize(obj: Objective, z0: Tensor, max_iter: int = 50, ftol: float = FTOL, xtol: float = XTOL,
             gtol: float = GTOL, *, progress: bool = False, rtol: float = 0.0) -> Solution:
    """Minimize Σ r² from starts ``z0`` ``(C, S, P)`` in the unit box, until converged or ``max_iter``.

    Each (curve, start) keeps its own damping λ (Marquardt's diagonal scaling; after
    :data:`GAIN_RATIO_AFTER` iterations updated by Nielsen's rule) and stops on the tests of
    :class:`Solution`. Only (curve, start) pairs still moving are evaluated, and after
    ``PRUNE_AFTER`` iterations a start whose loss exceeds ``PRUNE_RATIO`` × its curve's best is dropped.

    ``rtol`` is MINPACK's ``ftol`` test: a step, accepted or not, whose actual relative
    reduction |ΔL|/L and the reduction the linear model r + J s predicts along the step taken,
    −(2 gᵀs + sᵀJᵀJ s)/L, are both at most ``rtol``. Set near the loss's rounding
    (:data:`LOSS_RESOLUTION`), it ends the iterations that the forward-difference gradient's
    own error would otherwise spend while the damping climbs to its cap; 0 turns it off. Set
    looser, it acts like ``ftol``: the predicted reduction shrinks as λ grows after rejected steps.
    """
    C, S, P = z0.shape
    N = C * S
    z = z0.clamp(0.0, 1.0).reshape(N, P)
    if P == 0:                                   # nothing to move: every start is the optimum
        return Solution(z.reshape(C, S, P), obj.loss({}).expand(C, S).clone(),
                        torch.zeros((C, S), dtype=torch.long, device=z.device),
                        torch.full((C, S), torch.nan, dtype=z.dtype, device=z.device),
                        torch.ones((C, S), dtype=torch.bool, device=z.device))
    box = (obj.space.lower_bounds(z), obj.space.widths(z))
    steps = {n: jacobian_step(z.dtype) * float(w) for n, w in zip(obj.space.names, box[1])}
    r, J = obj.residuals_and_jacobian(obj.space.to_x(z.reshape(C, S, P), box), steps)
    r, J = r.reshape(N, -1), J.reshape(N, -1, P)
    sse = (r * r).sum(-1)
    converged = torch.zeros(N, dtype=torch.bool, device=z.device)
    iterations = torch.zeros(N, dtype=torch.long, device=z.device)
    last = torch.full((N,), torch.nan, dtype=z.dtype, device=z.device)
    w = _Moving.start(obj, z, sse, S, normal_equations(r, J * box[1]))
    completed, interrupted = 0, False
    try:
        for it in tqdm(range(max_iter), disable=not progress, desc="gradient", leave=False):
            if w.rows.numel() == 0:
                break
            done = _iterate(w, steps, box, it, (ftol, xtol, gtol, rtol))
            completed = it + 1
            leave = done | _losing(w, sse, C, S, it) if S > 1 else done
            if bool(leave.any()):
                out = leave.nonzero().squeeze(-1)
                at = w.rows[out]
                z[at], sse[at], last[at], converged[at] = w.z[out], w.sse[out], w.last[out], done[out]
                iterations[at] = completed
                # one assignment, so that an interrupt never finds the working arrays of different lengths
                w = w.keep((~leave).nonzero().squeeze(-1))
    except KeyboardInterrupt:
        warnings.warn("gradient refinement interrupted: returning the current iterates", stacklevel=2)
        interrupted = True
    # the pairs the cap (or an interrupt) stopped
    z[w.rows], sse[w.rows], last[w.rows], iterations[w.rows] = w.z, w.sse, w.last, completed
    return Solution(z.reshape(C, S, P), sse.reshape(C, S), iterations.reshape(C, S), last.reshape(C, S),
                    converged.reshape(C, S), interrupted)


def _losing(w: "_Moving", sse: Tensor, C: int, S: int, it: int) -> Tensor:
    """Which moving pairs ``(M,)`` leave before converging: those :func:`_followed` by a lower start, and after
    :data:`PRUNE_AFTER` iterations a start whose loss is still above :data:`PRUNE_RATIO` × its curve's best
    (it is not going to win); ``sse`` ``(C·S,)`` is brought up to date."""
    out = _followed(w, C, S)
    if it >= PRUNE_AFTER:
        sse[w.rows] = w.sse
        best = torch.nan_to_num(sse, nan=torch.inf).reshape(C, S).amin(1)
        out |= w.sse > PRUNE_RATIO * best[w.curve] + torch.finfo(sse.dtype).tiny
    return out


def _followed(w: "_Moving", C: int, S: int) -> Tensor:
    """Which moving pairs ``(M,)`` lie within :data:`SAME_POINT` (max norm, unit box) of another start of their
    curve with a lower loss: both descend into the same basin, and the one behind cannot end below the one
    ahead (a step is taken only where it lowers the loss), so it is not followed further."""
    slot = w.rows % S
    z = w.z.new_full((C, S, w.z.shape[-1]), torch.inf)
    z[w.curve, slot] = w.z
    sse = w.sse.new_full((C, S), torch.inf)
    sse[w.curve, slot] = torch.nan_to_num(w.sse, nan=torch.inf)
    near = (z.unsqueeze(2) - z.unsqueeze(1)).abs().amax(-1) < SAME_POINT                    # (C, S, S)
    order = torch.arange(S, device=z.device)
    behind = (sse.unsqueeze(2) > sse.unsqueeze(1)) | ((sse.unsqueeze(2) == sse.unsqueeze(1))
                                                      & (order.unsqueeze(1) > order.unsqueeze(0)))
    return (near & behind).any(-1)[w.curve, slot]


def _iterate(w: "_Moving", steps: dict[str, float], box: tuple[Tensor, Tensor], it: int,
             tests: tuple[float, float, float, float]) -> Tensor:
    """One damped step of every moving pair of ``w``, updated in place; which pairs pass a stopping test
    (``tests``: :func:`minimize`'s ``ftol``, ``xtol``, ``gtol``, ``rtol``)."""
    ftol, xtol, gtol, rtol = tests
    tiny = torch.finfo(w.z.dtype).tiny
    w.refresh(steps, box)
    step, cosine = _damped_step(w.grad, w.gram, w.rnorm, w.z, w.lam, w.obj.held)
    z_try = (w.z + step).clamp(0.0, 1.0)
    # the trial point's residuals with their Jacobian: an accepted step has its normal equations ready
    r, J = w.obj.residuals_and_jacobian(w.obj.space.to_x(z_try.unsqueeze(1), box), steps)
    sse_try = (r[:, 0] * r[:, 0]).sum(-1)
    sa = w.sse
    better = (sse_try < sa) & torch.isfinite(sse_try)
    s = z_try - w.z
    # −ΔL of the linear model r + J s along the step taken: −(2 gᵀs + sᵀ JᵀJ s), over L
    predicted = -(s * (2 * w.grad + (w.gram * s.unsqueeze(-2)).sum(-1))).sum(-1) / sa.clamp_min(tiny)
    w.lam, w.nu = _damping(w.lam, w.nu, better, (sa - sse_try) / sa.clamp_min(tiny), predicted, it)
    jumped = _extrapolate(w.obj, box, s, w.previous, z_try, sse_try, better)
    kept = torch.where(better.unsqueeze(-1), s, w.previous)
    w.adopt(better, normal_equations(r[:, 0], J[:, 0] * box[1]))
    w.stale = torch.zeros_like(better)
    if jumped is not None:
        z_try, sse_try, took = jumped
        # after a jump the steps start a new sequence, from a point whose normal equations are to be formed
        kept = torch.where(took.unsqueeze(-1), torch.zeros_like(s), kept)
        w.stale = took
    w.previous = kept
    gain = (sa - sse_try) / sa.clamp_min(tiny)
    new_sse = torch.where(better, sse_try, sa)
    moved = (z_try - w.z).abs().amax(-1)
    w.z, w.sse = torch.where(better.unsqueeze(-1), z_try, w.z), new_sse
    w.last = torch.where(better, moved, w.last)
    done = ((better & ((gain < ftol) | (moved < xtol))) | (cosine <= gtol) | (~better & (w.lam >= 1e8))
            | (new_sse <= w.floor))
    if rtol > 0:
        done |= torch.isfinite(sse_try) & (gain.abs() <= rtol) & (predicted >= 0) & (predicted <= rtol)
    return done


@dataclass
class _Moving:
    """The (curve, start) pairs :func:`minimize` still moves, kept compact: their rows of the flat (C·S)
    arrays, their curves, the objective on those curves, and each pair's state ``(M, ...)``. Pairs leave
    when they stop (:meth:`keep`), so an iteration touches only the moving ones without gathering and
    scattering every array (the tail's iterations are bound by op count)."""

    rows: Tensor
    curve: Tensor
    obj: Objective
    z: Tensor
    sse: Tensor
    floor: Tensor          # a loss this far below the data's own Σ w d² is zero to rounding
    last: Tensor           # the max-norm of the last accepted step (NaN before one)
    lam: Tensor
    nu: Tensor             # the growth of λ at the next rejection (Nielsen's rule)
    stale: Tensor          # whether the point jumped (an extrapolation) since its normal equations were formed
    # g = Jᵀr, JᵀJ and |r| at each point: a rejected step leaves the point, so they are reused, not re-evaluated
    grad: Tensor
    gram: Tensor
    rnorm: Tensor
    previous: Tensor       # the last accepted step, which the extrapolation compares the next with

    @classmethod
    def start(cls, obj: Objective, z: Tensor, sse: Tensor, S: int, normal: tuple[Tensor, Tensor, Tensor]
              ) -> "_Moving":
        """Every pair of the starts ``z`` ``(C·S, P)`` with their losses ``sse`` and ``normal`` equations
        (:func:`normal_equations`)."""
        (N, P), opts = z.shape, dict(dtype=z.dtype, device=z.device)
        rows = torch.arange(N, device=z.device)
        curve = rows // S
        floor = (100 * torch.finfo(z.dtype).eps) ** 2 * (obj.W * obj.D * obj.D).sum(-1)
        return cls(rows, curve, obj if S == 1 else obj.subset(curve), z.clone(), sse.clone(), floor[curve],
                   torch.full((N,), torch.nan, **opts), torch.full((N,), 1e-3, **opts), torch.full((N,), 2.0, **opts),
                   torch.zeros(N, dtype=torch.bool, device=z.device), *normal, torch.zeros((N, P), **opts))

    def keep(self, index: Tensor) -> "_Moving":
        """The pairs ``index`` of these."""
        state = {f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "obj"}
        return _Moving(obj=self.obj.subset(index), **state)

    def adopt(self, better: Tensor, normal: tuple[Tensor, Tensor, Tensor]) -> None:
        """The ``normal`` equations of the trial points where their step is accepted (``better``)."""
        g, H, rnorm = normal
        self.grad = torch.where(better.unsqueeze(-1), g, self.grad)
        self.gram = torch.where(better[:, None, None], H, self.gram)
        self.rnorm = torch.where(better, rnorm, self.rnorm)

    def refresh(self, steps: dict[str, float], box: tuple[Tensor, Tensor]) -> None:
        """The normal equations of the points that moved (``stale``), from a forward-difference Jacobian."""
        fresh = self.stale.nonzero().squeeze(-1)
        scale = box[1]
        if fresh.numel() == self.rows.numel():
            r, J = self.obj.residuals_and_jacobian(self.obj.space.to_x(self.z.unsqueeze(1), box), steps)
            self.grad, self.gram, self.rnorm = normal_equations(r[:, 0], J[:, 0] * scale)
        elif fresh.numel():
            sub = self.obj.subset(fresh)
            r, J = sub.residuals_and_jacobian(sub.space.to_x(self.z[fresh].unsqueeze(1), box), steps)
            self.grad[fresh], self.gram[fresh], self.rnorm[fresh] = normal_equations(r[:, 0], J[:, 0] * scale)


def _damping(lam: Tensor, nu: Tensor, better: Tensor, gain: Tensor, predicted: Tensor, it: int
             ) -> tuple[Tensor, Tensor]:
    """λ and ν after a try whose relative loss reduction was ``gain`` against the ``predicted`` one:
    Marquardt's λ/3 (accepted) and 10λ (rejected) for the first :data:`GAIN_RATIO_AFTER` iterations,
    then Nielsen's update from the gain ratio ρ: λ · max(1/3, 1 − (2ρ − 1)³) where accepted (shrinking by
    up to 3 where the linear model predicted well), λ · ν with ν = 2, 4, 8, … where rejected. A step the
    linear model did not predict to lower the loss counts as a poor one (ρ = 0: λ doubles)."""
    if it < GAIN_RATIO_AFTER:
        return torch.where(better, lam / 3, lam * 10).clamp(1e-12, 1e9), nu
    tiny = torch.finfo(lam.dtype).tiny
    ratio = torch.where(predicted > 0, gain / predicted.clamp_min(tiny), torch.zeros_like(predicted))
    lam = torch.where(better, lam * (1 - (2 * ratio - 1) ** 3).clamp_min(1 / 3), lam * nu)
    return lam.clamp(1e-12, 1e9), torch.where(better, torch.full_like(nu, 2.0), nu * 2)


def _extrapolate(obj: Objective, box: tuple[Tensor, Tensor], step: Tensor, previous: Tensor, z: Tensor, sse: Tensor,
                 better: Tensor):
    """Aitken's extrapolation of a linearly converging sequence of accepted steps.

    Gauss–Newton's matrix leaves out Σ r ∇²r, which along the flat directions of noisy
    curves is as large as JᵀJ: the steps there shrink by a constant ratio ρ per iteration
    (ρ ≈ 0.95 when they crawl, ρ ≈ −0.95 when they overshoot and alternate). Where a step is
    parallel to the one before (|cos| > 0.99) with 0.5 < |ρ| < 1, the limit of the geometric
    series, z + s ρ/(1 − ρ), is tried; it is taken where its loss is lower. Returns None
    when no curve crawls, else the points ``(N, P)``, their losses and which were taken.
    """
    dot = (step * previous).sum(-1)
    pp = (previous * previous).sum(-1)
    ss = (step * step).sum(-1)
    rho = dot / pp.clamp_min(torch.finfo(z.dtype).tiny)
    aligned = dot.abs() > 0.99 * torch.sqrt(ss * pp)
    crawl = better & aligned & (rho.abs() > 0.5) & (rho.abs() < 1)
    idx = crawl.nonzero().squeeze(-1)
    if idx.numel() == 0:
        return None
    factor = (rho[idx] / (1 - rho[idx])).unsqueeze(-1)
    jump = (step[idx] * factor).clamp(-MAX_STEP, MAX_STEP)
    z_ex = (z[idx] + jump).clamp(0.0, 1.0)
    sse_ex = obj.subset(idx).loss(obj.space.to_x(z_ex.unsqueeze(1), box))[:, 0]
    take = (sse_ex < sse[idx]) & torch.isfinite(sse_ex)
    took = torch.zeros_like(better)
    took[idx] = take
    z, sse = z.clone(), sse.clone()
    z[idx] = torch.where(take.unsqueeze(-1), z_ex, z[idx])
    sse[idx] = torch.where(take, sse_ex, sse[idx])
    return z, sse, took


def batch_independent_rows(A: Tensor) -> Tensor:
    """``A`` ``(..., M, K)`` zero-padded along K to a multiple of 64 bytes, so that every matrix and row of it
    starts on a 64-byte boundary (the allocator aligns the block): a batched product A Bᵀ then rounds each
    matrix as it would alone, wherever it sits in the batch."""
    K, per = A.shape[-1], max(1, 64 // A.element_size())
    if K % per == 0 and A.is_contiguous() and A.data_ptr() % 64 == 0:
        return A
    out = A.new_zeros(A.shape[:-1] + (-(-K // per) * per,))
    out[..., :K] = A
    return out


def normal_equations(r: Tensor, J: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The gradient Jᵀr ``(N, P)``, the Gauss–Newton matrix JᵀJ ``(N, P, P)`` and |r| ``(N,)`` from residuals
    ``(N, K)`` and their unit-box Jacobian ``(N, K, P)``, as the blocks of one product [J r]ᵀ[J r].

    The product is A Aᵀ of the rows A = [J r]ᵀ, zero-padded to whole 64-byte blocks: the BLAS kernels'
    rounding can depend on where in memory a matrix starts (seen on AMD EPYC), and a curve's fit must not
    depend on its place in the batch (:func:`batch_independent_rows`)."""
    A = batch_independent_rows(torch.cat([J.transpose(-1, -2), r.unsqueeze(-2)], -2))
    G = A @ A.transpose(-1, -2)
    return G[:, :-1, -1], G[:, :-1, :-1], torch.sqrt(G[:, -1, -1])


def _damped_step(g: Tensor, H0: Tensor, rnorm: Tensor, z: Tensor, lam: Tensor, held: Tensor):
    """The LM step ``(N, P)`` from the normal equations (:func:`normal_equations`) at ``z`` and the largest
    cosine between a free column of J and r (MINPACK's gradient test).

    A parameter on a bound is held when the descent direction −g pushes it outwards, or when the
    step with it free would: the step is then solved again with it held (the binding set of a
    projected Newton method), so that a step is not spent on a direction the bound then cuts off.
    """
    lower, upper = z <= 0, z >= 1
    # hold parameters on a bound that the descent direction −g pushes outwards
    held = (lower & (g > 0)) | (upper & (g < 0)) | held
    d = H0.diagonal(dim1=-2, dim2=-1)
    dd = torch.maximum(d, 1e-6 * d.amax(-1, keepdim=True))
    dd = torch.where(dd > 0, dd, torch.ones_like(dd))
    damping = (lam.unsqueeze(-1) * dd + 1e-12 * dd.amax(-1, keepdim=True)).diag_embed()
    cosine = (g.abs() * ~held / (torch.sqrt(d) * rnorm.unsqueeze(-1)).clamp_min(torch.finfo(z.dtype).tiny)).amax(-1)
    for _ in range(z.shape[-1]):
        free = (~held).to(z.dtype)
        A = H0 * free.unsqueeze(-1) * free.unsqueeze(-2) + (1 - free).diag_embed() + damping
        step = -torch.linalg.solve_ex(A, (g * free).unsqueeze(-1))[0].squeeze(-1)
        step = torch.nan_to_num(step, nan=0.0, posinf=0.0, neginf=0.0).clamp(-MAX_STEP, MAX_STEP) * free
        binding = (lower & (step < 0)) | (upper & (step > 0))
        if not bool(binding.any()):
            break
        held = held | binding
    return step, cosine


def levenberg_marquardt(obj: Objective, z0: Tensor, max_iter: int = 50, *, progress: bool = False
                        ) -> tuple[Tensor, Tensor, bool]:
    """:func:`minimize` with the default tolerances; returns ``(z, sse, interrupted)``."""
    sol = minimize(obj, z0, max_iter=max_iter, progress=progress)
    return sol.z, sol.sse, sol.interrupted


PROBE_STEPS = (0.05,)    # pattern-search steps of the polish, in the unit box
PROBE_ITER = 6                 # LM iterations from each probe before the best one goes on


def _across_a_kink(obj: Objective, z: Tensor, trial: Tensor, box: tuple[Tensor, Tensor]) -> Tensor:
    """``(A, Q)``: whether the prediction's peak lies at another point at each probe ``trial`` ``(A, Q, P)``
    than at ``z`` ``(A, P)``: a kink of the max-normalized loss lies between them."""
    points = torch.cat([z.unsqueeze(1), trial], 1)
    pred = obj.predict(obj.space.to_x(points, box))
    peak = torch.where(obj.valid.unsqueeze(1), pred, -torch.inf).argmax(-1)            # (A, 1 + Q)
    return peak[:, 1:] != peak[:, :1]


def polish(obj: Objective, z: Tensor, sse: Tensor, rounds: int = 2, max_iter: int = 30,
           *, progress: bool = False) -> tuple[Tensor, Tensor, bool]:
    """Move each curve's best point ``z`` ``(C, P)`` (loss ``sse`` ``(C,)``) out of a basin beside a kink.

    The max-normalized loss has kinks where the prediction's peak moves to
    another direction, and they fence off basins: CUReT sample 31's best
    R–H fit lies 0.04 of the slope range from a local minimum across one, with β
    to be re-balanced on the way. Each round starts the LM for
    :data:`PROBE_ITER` iterations from ±steps of :data:`PROBE_STEPS` along every
    parameter, and runs the best that beats the current point to convergence. Only the probes
    across a kink from the point (the prediction's peak elsewhere, :func:`_across_a_kink`) are
    run, and only the curves that have one: on a smooth side the probes descend back into the
    point's own basin (on the CUReT samples under all seven models, and 2000 noisy copies under
    three, no curve ended more than 4e-5 relative Δ_RMS higher for it). A round after the
    first probes only the curves the one before it moved: the probes of a curve that stayed would
    start where they started before, and end where they ended.
    Returns the points, their losses and whether it was interrupted.
    """
    C, P = z.shape
    eye = torch.eye(P, dtype=z.dtype, device=z.device)
    offsets = torch.cat([s * sign * eye for s in PROBE_STEPS for sign in (1, -1)])      # (Q, P)
    active = torch.arange(C, device=z.device)
    box = (obj.space.lower_bounds(z), obj.space.widths(z))
    for _ in range(rounds):
        sub = obj.subset(active)
        trial = (z[active].unsqueeze(1) + offsets * ~sub.held.unsqueeze(1)).clamp(0.0, 1.0)    # (A, Q, P)
        across = _across_a_kink(sub, z[active], trial, box)
        keep = across.any(1)
        active, sub, trial, across = active[keep], sub.subset(keep), trial[keep], across[keep]
        if active.numel() == 0:
            break
        # a probe on the point's side of every kink starts where another of its curve's does: the LM
        # follows only one of two starts at the same point
        first = torch.where(across, torch.arange(trial.shape[1], device=z.device), trial.shape[1]).amin(1)
        trial = torch.where(across.unsqueeze(-1), trial, trial[torch.arange(trial.shape[0]), first].unsqueeze(1))
        zt, st, stopped = levenberg_marquardt(sub, trial, max_iter=PROBE_ITER, progress=progress)
        if stopped:
            return z, sse, True
        best, arg = torch.nan_to_num(st, nan=torch.inf).min(1)
        better = (best < sse[active] * (1 - 1e-9)).nonzero().squeeze(-1)
        if better.numel() == 0:
            break
        idx = active[better]
        zn, sn, stopped = levenberg_marquardt(obj.subset(idx), zt[better, arg[better]].unsqueeze(1),
                                              max_iter=max_iter, progress=progress)
        keep = sn[:, 0] < sse[idx]
        z[idx[keep]] = zn[keep, 0]
        sse[idx[keep]] = sn[keep, 0]
        if stopped:
            return z, sse, True
        active = idx[keep]
        if active.numel() == 0:
            break
    return z, sse, False
