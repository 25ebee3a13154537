"""The age groups of the face study: thesis Table 5.1 (19–29, 30–39, 40–49, 50 and over), named
as the thesis pairs them in §5.6 (20 v 30, …) and as the study maps ages (conventions: Faces and age: < 30 → 20, 30–39 → 30,
40–49 → 40, ≥ 50 → 50)."""
from __future__ import annotations

import numpy as np

AGE_GROUPS = (20, 30, 40, 50)
# Table 5.1's ages of each group, youngest and oldest (None: open-ended)
AGE_RANGES = ((19, 29), (30, 39), (40, 49), (50, None))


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
    return np.select([a < 30, a < 40, a < 50], [20, 30, 40], 50).astype(int)
