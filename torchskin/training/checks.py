"""Training options checked before any work, in one line naming the option.

:func:`check_training` checks what a joint config's classes take unchecked, before a seed is
set or a cohort rendered: the seed, :class:`~torchskin.training.JointAgeModule`'s physics
options (:func:`check_physics`: the model, the fitting engine's choices, ``bounds`` and
``fixed`` against the registry's parameter tables), the data module's split and folders
(:func:`check_data_paths`) and the checkpoint to resume from (:func:`check_checkpoint`).
:func:`check_trainer` builds the ``Trainer`` of a set of options once, so that a value Lightning
refuses (a negative ``max_epochs``, an unknown strategy) is refused before a sweep's first trial.
"""
from __future__ import annotations

import contextlib
import logging
import os
import zipfile
from pathlib import Path

from ..config import check_fixed, check_model_bounds, nearest
from ..errors import ConfigError
from ..fitting.api import METHODS
from ..fitting.losses import MODES
from ..models.registry import available_models
from .splits import check_fractions

# numpy's seeds, which seed_everything sets, are 32-bit
SEED_RANGE = (0, 2 ** 32 - 1)


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ConfigError(f"{name}: unknown {value!r}; {nearest(value, choices)}expected one of {list(choices)}")


def check_physics(model: str, normalization: str, fit_method: str, bounds: dict | None, fixed: dict | None,
                  prefix: str = "") -> None:
    """:class:`~torchskin.training.JointAgeModule`'s physics options: a registry ``model``, a
    ``normalization`` and ``fit_method`` of the fitting engine, and ``bounds``/``fixed`` over the
    model's parameters (ranges within its bounds, lower < upper; finite held values within them).
    ``prefix`` (e.g. ``"model."``) begins the option names in the messages.

    Raises:
        ConfigError: naming the option, the value and the allowed ones.
    """
    _choice(f"{prefix}model", model, available_models())
    _choice(f"{prefix}normalization", normalization, MODES)
    _choice(f"{prefix}fit_method", fit_method, METHODS)
    if bounds is not None:
        check_model_bounds(model, bounds, f"{prefix}bounds")
    if fixed is not None:
        if not isinstance(fixed, dict):
            raise ConfigError(f"{prefix}fixed: expected a mapping of parameter: value, got {fixed!r}")
        check_fixed(fixed, [model], f"{prefix}fixed")


def check_training(config: dict) -> None:
    """The values of a joint config (the layout of the packaged joint.yaml) that its classes take
    without checking, before any work: ``seed_everything``, the module's physics options
    (:func:`check_physics`) and ``ckpt_path`` (:func:`check_checkpoint`).

    Raises:
        ConfigError: naming the option.
    """
    import inspect

    from .module import JointAgeModule

    check_seed(config.get("seed_everything", 0))
    defaults = {n: p.default for n, p in inspect.signature(JointAgeModule.__init__).parameters.items()}
    model = {**defaults, **(config.get("model") or {})}
    check_physics(model["model"], model["normalization"], model["fit_method"], model["bounds"], model["fixed"],
                  prefix="model.")
    data = config.get("data") or {}
    if "fractions" in data:
        try:
            check_fractions(data["fractions"])
        except ConfigError as exc:
            raise ConfigError(f"data.{exc}") from None
    check_data_paths(data.get("dataset"), data.get("cohort_dir"), prefix="data.")
    check_checkpoint(config.get("ckpt_path"))


def check_data_paths(dataset, cohort_dir, prefix: str = "") -> None:
    """:class:`~torchskin.training.FaceCurvesDataModule`'s folders: ``dataset`` (when given) a
    folder, else ``cohort_dir`` a folder or a path where none is yet (it is created)."""
    if dataset is not None:
        if not Path(dataset).is_dir():
            raise ConfigError(f"{prefix}dataset: no such folder {dataset}")
    elif cohort_dir is not None and Path(cohort_dir).exists() and not Path(cohort_dir).is_dir():
        raise ConfigError(f"{prefix}cohort_dir: {cohort_dir} is a file; expected a folder (created when missing) "
                          "to hold the synthetic cohorts")


def check_seed(seed, name: str = "seed_everything") -> None:
    """A seed ``seed_everything`` accepts: an integer in :data:`SEED_RANGE` (or a bool: random, none)."""
    if isinstance(seed, bool):
        return
    lo, hi = SEED_RANGE
    if not isinstance(seed, int) or not lo <= seed <= hi:
        raise ConfigError(f"{name}: expected an integer in [{lo}, {hi}], got {seed!r}")


@contextlib.contextmanager
def _quiet_lightning():
    """Lightning's INFO notices (the accelerators found) silenced while a trainer is built to check it."""
    logs = [logging.getLogger(n) for n in ("pytorch_lightning", "lightning_fabric", "lightning.pytorch")]
    levels = [log.level for log in logs]
    for log in logs:
        log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for log, level in zip(logs, levels):
            log.setLevel(level)


def check_trainer(options: dict) -> None:
    """Build ``pytorch_lightning.Trainer(**options)`` once (it creates no file) and refuse the
    options it refuses.

    Raises:
        ConfigError: ``"trainer: <Lightning's message>"``.
    """
    import pytorch_lightning as pl
    from lightning_fabric.utilities.exceptions import MisconfigurationException

    try:
        with _quiet_lightning():
            pl.Trainer(**options)
    except (MisconfigurationException, ValueError, TypeError) as exc:
        raise ConfigError(f"trainer: {' '.join(str(exc).split())}") from None


def check_checkpoint(path: str | os.PathLike | None, name: str = "ckpt_path") -> str | None:
    """``path`` as a string after checking that it is a torch checkpoint file (None passes): a
    file, in torch's zip format (what Lightning writes).

    Raises:
        FileNotFoundError: no file at ``path``.
        ConfigError: a folder, or a file that is not a torch checkpoint (a text file, an image).
    """
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{name}: {p}: is a folder, not a checkpoint file")
    if not p.is_file():
        raise FileNotFoundError(f"{name}: {p}: no such checkpoint file")
    if not zipfile.is_zipfile(p):
        raise ConfigError(f"{name}: {p}: not a checkpoint (a torch file as Lightning writes, e.g. "
                          f"lightning_logs/version_0/checkpoints/*.ckpt)")
    return str(p)
