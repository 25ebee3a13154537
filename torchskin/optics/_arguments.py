"""The one argument check of the optics functions: an angle and a refractive index."""
from __future__ import annotations

from torch import Tensor

from .._checks import as_tensor, broadcast, check_angles, check_range


def angle_and_index(theta, n, name: str = "n", min_index: float = 1.0) -> tuple[Tensor, Tensor]:
    """``theta`` (radians in ``[0, π/2]``) and the index ``n`` (≥ ``min_index``) as broadcast tensors.

    Example:
        >>> angle_and_index(0.5, 0.9)
        Traceback (most recent call last):
        ...
        ValueError: n: expected values >= 1.0, got min 0.9
    """
    theta = check_angles(as_tensor(theta, "theta"), "theta")
    n = check_range(as_tensor(n, name, like=theta), name, min_index, None)
    return broadcast(("theta", theta), (name, n))
