"""The age group of each subject: the protocol's groups (:data:`torchskin.protocol.AGE_GROUPS`, thesis
Table 5.1) as the study maps ages (conventions: Faces and age: < 30 → 20, 30–39 → 30, 40–49 → 40, ≥ 50 → 50)."""
from __future__ import annotations

import numpy as np

from ..protocol import AGE_GROUP_EDGES, AGE_GROUPS, AGE_RANGES

__all__ = ["AGE_GROUPS", "AGE_RANGES", "age_group"]


def age_group(ages) -> np.ndarray:
    """The group of each age (conventions: Faces and age): < 30 → 20, 30–39 → 30, 40–49 → 40, ≥ 50 → 50.

    Args:
        ages: finite numbers, any shape (array-like).

    Returns:
        int array of the same shape, values in :data:`AGE_GROUPS`.

    Raises:
        ValueError: an age is NaN or infinite.

    Example:
        >>> age_group([19, 29.9, 30, 45, 50, 71]).tolist()
        [20, 20, 30, 40, 50, 50]
    """
    a = np.asarray(ages, dtype=float)
    if not np.isfinite(a).all():
        raise ValueError(f"ages: expected finite numbers, got {a[~np.isfinite(a)][:3].tolist()}")
    return np.select([a < edge for edge in AGE_GROUP_EDGES], AGE_GROUPS[:-1], AGE_GROUPS[-1]).astype(int)
