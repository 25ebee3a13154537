"""The fit's options checked at the door, each error naming the option and its value: shared by
:func:`~torchskin.fitting.fit` and the differentiable layer (:mod:`torchskin.layers`)."""
from __future__ import annotations

import math
from numbers import Integral, Real

import torch

from .losses import MODES

METHODS = ("grid", "gradient", "grid+gradient")
DTYPES = (torch.float32, torch.float64)
# what torch.Generator.manual_seed takes
SEEDS = (-2 ** 63, 2 ** 64 - 1)


def check_choice(name: str, value, choices: tuple) -> None:
    """Refuse ``value`` unless it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: expected one of {choices}, got {value!r}")


def check_count(name: str, value, least: int, expected: str = "an integer") -> None:
    """Refuse anything but an integer ``≥ least`` (``True`` is not a count); ``expected`` says what it counts."""
    if isinstance(value, bool) or not isinstance(value, Integral) or value < least:
        raise ValueError(f"{name}: expected {expected} ≥ {least}, got {value!r}")


def check_seed(seed) -> None:
    """Refuse a seed that is not an integer in the range of a torch generator's seed.

    Example:
        >>> check_seed(2 ** 70)
        Traceback (most recent call last):
        ...
        ValueError: seed: expected an integer from -2**63 to 2**64 - 1, got 1180591620717411303424
    """
    if isinstance(seed, bool) or not isinstance(seed, Integral) or not SEEDS[0] <= seed <= SEEDS[1]:
        raise ValueError(f"seed: expected an integer from -2**63 to 2**64 - 1, got {seed!r}")


def check_bounds(bounds) -> None:
    """Refuse ``bounds`` unless it is None or a mapping of parameter names to pairs ``(lower, upper)``
    of finite numbers (the names and the model's ranges are checked by
    :meth:`~torchskin.fitting.space.SearchSpace.build`).

    Example:
        >>> check_bounds({"roughness": (0.1, 0.9)})
        >>> check_bounds({"roughness": 0.5})
        Traceback (most recent call last):
        ...
        ValueError: bounds['roughness']: expected a pair (lower, upper) of finite numbers, got 0.5
    """
    if bounds is None:
        return
    if not hasattr(bounds, "items"):
        raise TypeError(f"bounds: expected a mapping of parameter names to (lower, upper), got "
                        f"{type(bounds).__name__}")
    for name, pair in bounds.items():
        values = pair.tolist() if isinstance(pair, torch.Tensor) else pair
        ok = isinstance(values, (tuple, list)) and len(values) == 2 and all(
            isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v) for v in values)
        if not ok:
            raise ValueError(f"bounds[{name!r}]: expected a pair (lower, upper) of finite numbers, got {pair!r}")


def check_settings(settings) -> None:
    """Refuse :class:`~torchskin.fitting.settings.FitSettings` the solve cannot use: an unknown method or
    normalization, a count below 1, a seed out of range, bounds that are not pairs, a tolerance outside (0, 1)."""
    check_choice("method", settings.method, METHODS)
    check_choice("normalization", settings.normalization, tuple(MODES))
    check_count("starts", settings.starts, 1)
    check_count("max_iter", settings.max_iter, 1)
    check_seed(settings.seed)
    check_bounds(settings.bounds)
    if not isinstance(settings.tie_slopes, bool):
        raise TypeError(f"tie_slopes: expected True or False, got {settings.tie_slopes!r}")
    tolerance = settings.tolerance
    if isinstance(tolerance, bool) or not isinstance(tolerance, Real) or not 0 < tolerance < 1:
        raise ValueError(f"tolerance: expected a number in (0, 1), got {tolerance!r}")
