"""The ``population`` age head: a class-conditional Gaussian over all of a subject's fitted parameters.

A subject's features are F parameters of each of G curves (regions × channels), standardized. The
head models them as

    z[g, f] = m[g, f] + δ[k, f] + u[f] + e[g, f] + ε[g, f]

with the age group's shift δ[k] shared by every curve (δ[0] = 0), a subject effect u ~ N(0, V) shared
by the curves (a face's skin differs from another's as a whole), the curves' own spread
e[g, f] ~ N(0, s[g, f]²), and the fit's error ε ~ N(0, κ σ̂²) with σ̂ the fit's standard errors (κ
learned: how far the stated errors are to be trusted). The class log-likelihoods of a subject are the
head's outputs (its logits: the groups equally likely, as balanced accuracy weighs them). It is solved
by maximum likelihood on the training subjects (:meth:`PopulationHead.solve`), not by the age loss: a
generative model with 3 + 4 F + 2 G F parameters learns from tens of subjects where a discriminative
head over G F features has to be penalized towards zero; with K groups it has G F means, (K − 1) F
shifts, F (F + 1)/2 numbers of V, G F spreads and κ (88 for the face study's 12 curves × 3 parameters
and 4 groups). A parameter the fit left undetermined, or a curve without data, enters with a variance
10⁴ times the population's (:data:`UNINFORMATIVE`), so that it weighs next to nothing, rather than as
an imputed value. A group without training subjects keeps the youngest group's mean (its shift is held
at 0 by :data:`SHIFT_RIDGE`) and ties with it; the tie goes to the younger group.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from ..errors import InputError
from .two_stage import solve_head

# a standardized feature's variance where the fit states none (undetermined, or no curve): 10⁴ times the
# population's own, so it weighs nothing beside the determined ones while the covariance stays well conditioned
UNINFORMATIVE = 1e4
# a ridge on the groups' shifts, in standardized units: it settles a group absent from the training
# subjects at the reference group's mean, and leaves any group that is present where its data put it
SHIFT_RIDGE = 1e-3
# the least spread of a curve's feature, in standardized units: with a handful of training subjects the
# likelihood would drive a spread to 0 and the head to certainties that hold for those subjects alone
SPREAD_FLOOR = 0.05


class PopulationHead(nn.Module):
    """Class-conditional Gaussian head over ``curves`` × ``per_curve`` standardized features.

    Args:
        curves: G, the curves per subject (regions × channels).
        per_curve: F, the features per curve (in the feature vector's order, curve-major).
        classes: K, the age groups.

    Shapes: ``forward(z (B, G·F), variance (B, G·F)) → (B, K)``.

    Example:
        >>> head = PopulationHead(curves=4, per_curve=2, classes=3, dtype=torch.float64)
        >>> head(torch.zeros(5, 8, dtype=torch.float64), torch.full((5, 8), 0.1, dtype=torch.float64)).shape
        torch.Size([5, 3])
    """

    def __init__(self, curves: int, per_curve: int, classes: int, dtype=None):
        super().__init__()
        if curves < 1 or per_curve < 1 or classes < 2:
            raise ValueError(f"PopulationHead: expected curves ≥ 1, per_curve ≥ 1 and classes ≥ 2, got "
                             f"{curves}, {per_curve}, {classes}")
        G, F = curves, per_curve
        self.curves, self.per_curve = G, F
        self.mean = nn.Parameter(torch.zeros(G, F, dtype=dtype))
        self.shift = nn.Parameter(torch.zeros(classes - 1, F, dtype=dtype))
        self.subject = nn.Parameter(0.7 * torch.eye(F, dtype=dtype))       # V's Cholesky factor
        self.log_spread = nn.Parameter(torch.full((G, F), -0.35, dtype=dtype))
        self.log_inflation = nn.Parameter(torch.zeros((), dtype=dtype))

    def class_means(self) -> Tensor:
        """``(K, G·F)``: each group's mean feature vector."""
        shift = torch.cat([torch.zeros_like(self.shift[:1]), self.shift])
        return (self.mean.unsqueeze(0) + shift.unsqueeze(1)).flatten(1)

    def covariance(self, variance: Tensor) -> Tensor:
        """``(B, G·F, G·F)``: the features' covariance for subjects whose fits state ``variance`` ``(B, G·F)``
        (infinite where the fit states none: :data:`UNINFORMATIVE` there, whatever κ)."""
        L = torch.tril(self.subject)
        V = L @ L.T
        G = self.curves
        shared = V.repeat(G, G)                                     # the subject effect, in every curve pair
        stated = torch.isfinite(variance)
        error = torch.where(stated, torch.exp(self.log_inflation) * torch.where(stated, variance, 0.0),
                            torch.full_like(variance, UNINFORMATIVE))
        spread2 = torch.exp(2 * self.log_spread).flatten() + SPREAD_FLOOR ** 2
        return shared + torch.diag_embed(spread2 + error)

    def forward(self, z: Tensor, variance: Tensor) -> Tensor:
        size = self.curves * self.per_curve
        for name, t in (("z", z), ("variance", variance)):
            if t.dim() != 2 or t.shape[-1] != size:
                raise InputError(f"PopulationHead: {name} expected (B, {size}), got {tuple(t.shape)}")
        chol = torch.linalg.cholesky(self.covariance(variance.clamp_min(0.0)))
        diff = (z.unsqueeze(1) - self.class_means().unsqueeze(0)).transpose(1, 2)   # (B, G·F, K)
        quad = (diff * torch.cholesky_solve(diff, chol)).sum(1)                       # (B, K)
        logdet = 2 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        return -0.5 * (quad + logdet.unsqueeze(-1))

    def solve(self, z: Tensor, variance: Tensor, group: Tensor, max_iter: int = 200) -> float:
        """Set the head (in place) to the maximum likelihood of features ``z`` ``(N, G·F)`` (the fits'
        ``variance``) given their ``group`` ``(N,)``, the shifts under :data:`SHIFT_RIDGE`, by the two-stage
        head's L-BFGS (:func:`~torchskin.training.two_stage.solve_head`); returns the objective at the end."""
        rows = torch.arange(z.shape[0], device=z.device)
        z, variance = z.detach(), variance.detach()
        return solve_head(self, lambda: -self(z, variance)[rows, group].mean(), 2 * SHIFT_RIDGE, max_iter,
                          decayed=[self.shift])
