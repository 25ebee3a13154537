"""What the joint module keeps of its training subjects: the features' mean and scale, and the age
groups' mean ages and class weights (the module's buffers)."""
from __future__ import annotations

import torch
from torch import Tensor

from ..faces.age_groups import AGE_GROUPS


def feature_statistics(features: Tensor, present: Tensor, pooled: int | None = None) -> tuple[Tensor, Tensor]:
    """The mean and standard deviation ``(G·F,)`` of training ``features`` ``(N, G·F)`` over the subjects
    where ``present`` (``(N, G·F)``, 1 where fitted); with ``pooled`` = F, one scale per parameter, pooled
    over the G curves (the features' order curve-major). A feature fitted for fewer than two subjects
    (a pool with no degree of freedom) has no spread to scale by: its scale is 1."""
    n = present.sum(0)
    mean = (features * present).sum(0) / n.clamp_min(1)
    var = (((features - mean) * present) ** 2).sum(0) / (n - 1).clamp_min(1)
    if pooled:
        dof = (n - 1).clamp_min(0).view(-1, pooled).sum(0)
        pool = (var * (n - 1).clamp_min(0)).view(-1, pooled).sum(0) / dof.clamp_min(1)
        # n ≥ 2 below asks for one degree of freedom, as a single feature's spread does
        var, n = pool.repeat(var.numel() // pooled), (dof + 1).repeat(var.numel() // pooled)
    return mean, torch.where(n >= 2, var.sqrt().clamp_min(1e-6), torch.ones_like(var))


def label_statistics(ages: Tensor, groups: Tensor) -> tuple[Tensor, Tensor]:
    """Each age group's mean training age ``(K,)`` (its lower edge + 5 where it has no subject), and the
    class weights ``(K,)`` that balance the groups among the training subjects (0 for an absent one, as
    ``class_weight="balanced"`` in scikit-learn)."""
    group_ages = torch.tensor([float(ages[groups == k].mean()) if bool((groups == k).any()) else g + 5.0
                               for k, g in enumerate(AGE_GROUPS)], dtype=torch.float64)
    counts = torch.bincount(groups, minlength=len(AGE_GROUPS)).to(torch.float64)
    weights = torch.where(counts > 0, counts.sum() / (counts.clamp_min(1) * (counts > 0).sum()),
                          torch.zeros_like(counts))
    return group_ages, weights
