"""A sweep's trials: the cartesian product of a grid of config values, each a full config with a stable id."""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from typing import Any, Mapping

from ..errors import ConfigError


@dataclass(frozen=True)
class Trial:
    """One point of the grid: ``overrides`` (dotted key → value) applied to the base config."""

    id: str
    overrides: dict
    config: dict


def set_dotted(config: dict, key: str, value: Any) -> None:
    """``config["a"]["b"] = value`` for ``key = "a.b"`` (intermediate mappings are created)."""
    node = config
    parts = key.split(".")
    for p in parts[:-1]:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError(f"grid: key {key!r} goes through {p!r}, which is a value ({child!r}), not a mapping")
        node = child
    node[parts[-1]] = value


def trial_id(overrides: Mapping, config: Mapping) -> str:
    """A readable, filesystem-safe id: the overrides, then a digest of the whole trial config.

    The digest covers the resolved config, not only the overrides, so a sweep rerun with another
    ``base`` gets new trials instead of finding the old results under the old ids.

    Example:
        >>> trial_id({"model": "rh-exponential", "seed": 1}, {"model": "rh-exponential", "seed": 1, "bins": 35})
        'model=rh-exponential,seed=1-3236f205'
    """
    text = json.dumps(config, sort_keys=True, default=str)
    digest = hashlib.sha1(text.encode()).hexdigest()[:8]
    slug = ",".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items())
    slug = re.sub(r"[^A-Za-z0-9_.,=+-]+", "_", slug)[:80]
    return f"{slug}-{digest}" if slug else digest


def expand_grid(base: Mapping, grid: Mapping[str, list]) -> list[Trial]:
    """Every combination of ``grid`` values (dotted keys into ``base``), in the grid's order.

    Example:
        >>> [t.id.split("-")[0] for t in expand_grid({"a": 1}, {"a": [1, 2], "b.c": ["x"]})]
        ['a=1,c=x', 'a=2,c=x']
    """
    if not isinstance(grid, Mapping) or not grid:
        raise ConfigError("grid: expected a mapping of config keys to lists of values")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"grid[{key!r}]: expected a non-empty list of values, got {values!r}")
    keys = list(grid)
    trials = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        # every trial owns its values: a mapping from the grid, set into, must not reach another trial
        overrides = copy.deepcopy(dict(zip(keys, combo)))
        config = copy.deepcopy(dict(base))
        for k, v in overrides.items():
            set_dotted(config, k, copy.deepcopy(v))
        trials.append(Trial(trial_id(overrides, config), overrides, config))
    ids = [t.id for t in trials]
    if len(set(ids)) != len(ids):
        raise ConfigError("grid: two combinations give the same trial (a repeated value in a list?)")
    return trials
