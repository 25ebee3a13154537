"""Age-group class indices (conventions: Faces and age) and subject-level, age-stratified train/val/test splits."""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from ..errors import ConfigError
from ..faces.age_groups import AGE_GROUPS, age_group


def age_group_index(ages: Tensor) -> Tensor:
    """Class index 0–3 of each age's group (conventions: Faces and age): its place in
    :data:`~torchskin.faces.age_groups.AGE_GROUPS` (:func:`torchskin.faces.age_group`).

    Example:
        >>> age_group_index(torch.tensor([22.0, 30.0, 49.9, 71.0]))
        tensor([0, 1, 2, 3])
    """
    labels = age_group(ages.detach().cpu().numpy())
    groups = torch.as_tensor(np.searchsorted(AGE_GROUPS, labels), dtype=torch.long)
    return groups.to(ages.device)


def check_fractions(fractions) -> None:
    """Refuse train / val / test ``fractions`` that are not three finite numbers ≥ 0 summing to 1.

    Raises:
        ConfigError: ``"fractions: expected …, got …"``.
    """
    numbers = isinstance(fractions, (list, tuple)) and len(fractions) == 3 and \
        all(isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f) for f in fractions)
    if not numbers or any(f < 0 for f in fractions) or abs(sum(fractions) - 1) > 1e-6:
        raise ConfigError(f"fractions: expected three non-negative numbers summing to 1, got {fractions}")


def stratified_split(ages: Tensor, fractions=(0.6, 0.2, 0.2), seed: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """Subject indices of train / val / test: every age group split in ``fractions`` (seeded).

    One subject is one row (all its regions and channels go together), so no subject is
    on two sides. Within each group the subjects are shuffled and dealt out by cumulative
    rounding, so every side gets its share of each group (as far as the counts allow).

    Example:
        >>> tr, va, te = stratified_split(torch.tensor([25.0] * 5 + [55.0] * 5), seed=0)
        >>> len(tr), len(va), len(te), len(set(tr.tolist()) & set(te.tolist()))
        (6, 2, 2, 0)
    """
    check_fractions(fractions)
    groups = age_group_index(ages)
    g = torch.Generator().manual_seed(seed)
    sides: list[list[int]] = [[], [], []]
    for k in range(len(AGE_GROUPS)):
        members = torch.nonzero(groups == k).flatten()
        members = members[torch.randperm(members.numel(), generator=g)].tolist()
        n = len(members)
        cuts = [round(n * fractions[0]), round(n * (fractions[0] + fractions[1]))]
        sides[0] += members[:cuts[0]]
        sides[1] += members[cuts[0]:cuts[1]]
        sides[2] += members[cuts[1]:]
    return tuple(torch.tensor(sorted(s), dtype=torch.long) for s in sides)
