"""Method ``"gradient"``: a batched, bounded Levenberg–Marquardt for all curves and starts at once.

The Jacobian of the residuals is taken by forward differences whose step is
scaled to the dtype (√ε of the unit box, at least 1e-6), evaluated by the model
as one stencil (:meth:`~torchskin.models.base.ScatteringModel.evaluate_perturbed`,
which the layered models answer reusing their terms for steps in β and a).

Parameters are optimized in the unit box z = (x − lo)/(hi − lo) ∈ [0, 1]^P,
with steps projected back into it and parameters that rest on a bound with the
gradient pushing outwards held for that step (an active set, as in MINPACK's
bounded variants). A smooth unconstrained map such as the models' own
x = lo + (hi − lo)(1 + sin u)/2 would be free of bounds, but it is flat at the
bounds, where many real optima lie (absorption a = 0, n at its limit): there
the optimizer would only crawl towards them.
"""
from __future__ import annotations

import warnings

import torch
from torch import Tensor

from .objective import Objective

MAX_STEP = 0.25  # at most a quarter of each parameter's range per step (trust region)
PRUNE_AFTER, PRUNE_RATIO = 10, 3.0


def fd_step(dtype: torch.dtype) -> float:
    """Forward-difference step in the unit box: √ε of the dtype (float32: 3.5e-4), at least 1e-6."""
    return max(1e-6, torch.finfo(dtype).eps ** 0.5)


def central_step(dtype: torch.dtype) -> float:
    """Central-difference step in the unit box: ε^(1/3) of the dtype (float32: 4.9e-3, float64: 6.1e-6)."""
    return torch.finfo(dtype).eps ** (1 / 3)


def to_x(obj: Objective, z: Tensor) -> dict[str, Tensor]:
    """Unit-box coordinates ``(..., P)`` → physical parameter dict."""
    out = {}
    for j, n in enumerate(obj.space.names):
        lo, hi = obj.space.bounds[n]
        out[n] = lo + (hi - lo) * z[..., j]
    return out


def to_z(obj: Objective, values: Tensor) -> Tensor:
    """Physical parameter vectors ``(..., P)`` → unit-box coordinates."""
    cols = []
    for j, n in enumerate(obj.space.names):
        lo, hi = obj.space.bounds[n]
        cols.append(((values[..., j] - lo) / (hi - lo)).clamp(0.0, 1.0))
    return torch.stack(cols, -1)


def residuals_and_jacobian(fn, z: Tensor, h: Tensor | float) -> tuple[Tensor, Tensor]:
    """``fn(z)`` ``(C, S, K)`` and its Jacobian ``(C, S, K, P)`` by central differences.

    ``h`` is the step per parameter (a float or a ``(P,)`` tensor). All 2P + 1
    points go through ``fn`` in one batched call. This is several times faster
    here than forward-mode AD (``torch.func.jvp``), whose tangents of the
    broadcast (C, S, K) intermediates cost ~6 forward passes each; with the
    step of :func:`central_step` the error (~h² + ε/h) is ~ε^(2/3) in either
    dtype. Points a step outside the box are fine: the model formulas extend smoothly.
    """
    C, S, P = z.shape
    h = torch.as_tensor(h, dtype=z.dtype, device=z.device).expand(P)
    step = torch.diag(h)
    offsets = torch.cat([torch.zeros(1, P, dtype=z.dtype, device=z.device), step, -step])
    zz = (z.unsqueeze(2) + offsets).reshape(C, S * (2 * P + 1), P)
    r = fn(zz).reshape(C, S, 2 * P + 1, -1)
    J = (r[:, :, 1:P + 1] - r[:, :, P + 1:]) / (2 * h[:, None])
    return r[:, :, 0], J.transpose(-1, -2)


def levenberg_marquardt(obj: Objective, z0: Tensor, max_iter: int = 50, tol: float = 1e-10,
                        progress: bool = False) -> tuple[Tensor, Tensor, bool]:
    """Minimize Σ r² from starts ``z0`` ``(C, S, P)`` in the unit box; returns ``(z, sse, interrupted)``.

    Each (curve, start) keeps its own damping λ and stops when an accepted step
    lowers its loss by less than ``tol`` relative, or when λ has grown past 1e8
    (no step helps: a minimum to machine precision). Only (curve, start) pairs
    still moving are evaluated, and after ``PRUNE_AFTER`` iterations a start
    whose loss exceeds ``PRUNE_RATIO`` × its curve's best is dropped.
    """
    z = z0.clone().clamp(0.0, 1.0)
    C, S, P = z.shape
    lam = torch.full((C, S), 1e-3, dtype=z.dtype, device=z.device)
    active = torch.ones((C, S), dtype=torch.bool, device=z.device)
    sse = obj.loss(to_x(obj, z))
    eye = torch.eye(P, dtype=z.dtype, device=z.device)
    widths = torch.tensor([hi - lo for lo, hi in (obj.space.bounds[n] for n in obj.space.names)],
                          dtype=z.dtype, device=z.device)
    h = fd_step(z.dtype)
    steps = {n: h * float(w) for n, w in zip(obj.space.names, widths)}   # physical forward steps
    interrupted = False
    from tqdm.auto import tqdm

    try:
        for it in tqdm(range(max_iter), disable=not progress, desc="gradient", leave=False):
            # only (curve, start) pairs still moving are evaluated, each as its own row
            ci, si = active.nonzero(as_tuple=True)
            if ci.numel() == 0:
                break
            sub = obj.subset(ci)

            def fn(q):
                return sub.residuals(to_x(sub, q))

            # forward differences (the model evaluates the whole stencil at once, reusing
            # what a step does not change); acceptance is judged on the exact loss
            za, la, sa = z[ci, si].unsqueeze(1), lam[ci, si], sse[ci, si]
            r, J = sub.residuals_and_jacobian(to_x(sub, za), steps)
            r, J = r[:, 0], J[:, 0] * widths
            g = torch.einsum("nk,nkp->np", r, J)
            H = torch.einsum("nkp,nkq->npq", J, J)
            za = za[:, 0]
            # hold parameters on a bound that the descent direction −g pushes outwards
            held = ((za <= 0) & (g > 0)) | ((za >= 1) & (g < 0)) | sub.held
            free = (~held).to(z.dtype)
            H = H * free.unsqueeze(-1) * free.unsqueeze(-2) + (1 - free).diag_embed()
            g = g * free
            d = H.diagonal(dim1=-2, dim2=-1)
            d = torch.maximum(d, 1e-6 * d.amax(-1, keepdim=True)).clamp_min(1e-30)
            A = H + (la.unsqueeze(-1) * d).diag_embed() + 1e-12 * eye
            step = -torch.linalg.solve(A, g.unsqueeze(-1)).squeeze(-1)
            step = torch.nan_to_num(step, nan=0.0).clamp(-MAX_STEP, MAX_STEP) * free
            z_try = (za + step).clamp(0.0, 1.0)
            r_try = fn(z_try.unsqueeze(1))[:, 0]
            sse_try = (r_try * r_try).sum(-1)
            better = (sse_try < sa) & torch.isfinite(sse_try)
            gain = (sa - sse_try) / sa.clamp_min(1e-300)
            new_sse = torch.where(better, sse_try, sa)
            z[ci, si] = torch.where(better.unsqueeze(-1), z_try, za)
            sse[ci, si] = new_sse
            la = torch.where(better, la / 3, la * 10).clamp(1e-12, 1e9)
            lam[ci, si] = la
            moved = (z_try - za).abs().amax(-1)
            done = (better & ((gain < tol) | (moved < 1e-12))) | (la >= 1e8) | (new_sse <= 1e-30)
            active[ci, si] = ~done
            if it >= PRUNE_AFTER:
                # a start whose loss is still far above its curve's best is not going to win
                best = sse.amin(1, keepdim=True)
                active &= sse <= PRUNE_RATIO * best + 1e-300
    except KeyboardInterrupt:
        warnings.warn("gradient refinement interrupted: returning the current iterates", stacklevel=2)
        interrupted = True
    return z, sse, interrupted


PROBE_STEPS = (0.05,)    # pattern-search steps of the polish, in the unit box
PROBE_ITER = 6                 # LM iterations from each probe before the best one goes on


def polish(obj: Objective, z: Tensor, sse: Tensor, rounds: int = 2, max_iter: int = 30,
           progress: bool = False) -> tuple[Tensor, Tensor, bool]:
    """Move each curve's best point ``z`` ``(C, P)`` (loss ``sse`` ``(C,)``) out of a basin beside a kink.

    The max-normalized loss has kinks where the prediction's peak moves to
    another direction, and they fence off basins: CUReT sample 31's best
    R–H fit lies 0.04 of the slope range from a local minimum across one, with β
    to be re-balanced on the way. Each round starts the LM for
    :data:`PROBE_ITER` iterations from ±steps of :data:`PROBE_STEPS` along every
    parameter, and runs the best that beats the current point to convergence.
    Returns the points, their losses and whether it was interrupted.
    """
    C, P = z.shape
    eye = torch.eye(P, dtype=z.dtype, device=z.device)
    offsets = torch.cat([s * sign * eye for s in PROBE_STEPS for sign in (1, -1)])      # (Q, P)
    interrupted = False
    for _ in range(rounds):
        trial = (z.unsqueeze(1) + offsets * ~obj.held.unsqueeze(1)).clamp(0.0, 1.0)    # (C, Q, P)
        zt, st, stopped = levenberg_marquardt(obj, trial, max_iter=PROBE_ITER, progress=progress)
        if stopped:
            return z, sse, True
        best, arg = torch.nan_to_num(st, nan=torch.inf).min(1)
        better = best < sse * (1 - 1e-9)
        if not bool(better.any()):
            break
        idx = better.nonzero().squeeze(-1)
        zn, sn, stopped = levenberg_marquardt(obj.subset(idx), zt[idx, arg[idx]].unsqueeze(1), max_iter=max_iter,
                                              progress=progress)
        keep = sn[:, 0] < sse[idx]
        z[idx[keep]] = zn[keep, 0]
        sse[idx[keep]] = sn[keep, 0]
        if stopped:
            return z, sse, True
    return z, sse, interrupted
