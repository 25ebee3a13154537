"""Train and test a joint model from a config dict (the layout of the packaged joint.yaml), without the CLI."""
from __future__ import annotations

import contextlib
import copy
import os

import pytorch_lightning as pl
from pytorch_lightning.trainer.states import TrainerStatus

from ..config import resolve_path
from ..errors import ConfigError

from .checks import check_checkpoint, check_training
from .data import FaceCurvesDataModule
from .module import JointAgeModule

TRAINER_DEFAULTS = {"max_epochs": 30, "accelerator": "auto", "devices": 1, "logger": False,
                    "enable_checkpointing": False, "enable_progress_bar": False, "enable_model_summary": False,
                    "deterministic": True}

# the paths of a joint config, (section, key); a relative one is against the config's base folder
# (torchskin.config.config_base_dir: the file's folder; the working folder for the packaged one)
PATH_KEYS = (("trainer", "default_root_dir"), ("data", "cohort_dir"), ("data", "dataset"))


def resolve_config_paths(config: dict, base_dir: str | os.PathLike) -> dict:
    """A copy of the joint ``config`` with its relative paths (:data:`PATH_KEYS`, ``ckpt_path``)
    taken against ``base_dir``, as every config of the project (:func:`torchskin.config.resolve_path`).

    Example:
        >>> resolve_config_paths({"data": {"cohort_dir": "out/cohort", "dataset": None}}, "/runs/configs")
        {'data': {'cohort_dir': '/runs/configs/out/cohort', 'dataset': None}}
    """
    config = copy.deepcopy(config)
    if isinstance(config.get("ckpt_path"), str) and config["ckpt_path"] not in ("best", "last", "hpc", "registry"):
        config["ckpt_path"] = str(resolve_path(config["ckpt_path"], base_dir))
    for section, key in PATH_KEYS:
        values = config.get(section)
        if isinstance(values, dict) and isinstance(values.get(key), str):
            values[key] = str(resolve_path(values[key], base_dir))
    return config


def checkpoint_file(path: str | os.PathLike | None) -> str | None:
    """``path`` as a string after checking that it is a checkpoint file (None passes):
    :func:`~torchskin.training.checks.check_checkpoint`.

    Raises:
        FileNotFoundError: no file at ``path``.
        ConfigError: a folder, or a file that is not a torch checkpoint.
    """
    return check_checkpoint(path)


@contextlib.contextmanager
def interrupts_raised(trainer: pl.Trainer):
    """Give back the ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM where a handler raises it) that
    Lightning's ``fit``/``test``/``predict`` turn into ``SystemExit(1)``, so the caller can say
    what stopped and exit with 128 + the signal."""
    try:
        yield
    except SystemExit:
        if trainer.state.status == TrainerStatus.INTERRUPTED:
            raise KeyboardInterrupt from None
        raise


def fit_and_test(config: dict) -> dict:
    """``{"seed_everything", "trainer", "model", "data"}`` → the val/test metrics of the trained module.

    Sections as in LightningCLI configs: ``model`` and ``data`` are the keyword arguments
    of :class:`JointAgeModule` and :class:`FaceCurvesDataModule`, ``trainer`` of
    ``pytorch_lightning.Trainer`` (defaults: no logger or checkpoints, 30 epochs); ``ckpt_path``
    resumes training from that checkpoint.

    Raises:
        FileNotFoundError: ``ckpt_path`` names no file.
    """
    config = copy.deepcopy(config)
    unknown = set(config) - {"seed_everything", "trainer", "model", "data", "ckpt_path"}
    if unknown:
        raise ConfigError(f"joint config: unknown sections {sorted(unknown)}; expected seed_everything, trainer, "
                          f"model, data")
    check_training(config)
    ckpt_path = checkpoint_file(config.get("ckpt_path"))
    pl.seed_everything(int(config.get("seed_everything", 0)), workers=True, verbose=False)
    dm = FaceCurvesDataModule(**(config.get("data") or {}))
    module = JointAgeModule(**(config.get("model") or {}))
    trainer = pl.Trainer(**{**TRAINER_DEFAULTS, **(config.get("trainer") or {})})
    with interrupts_raised(trainer):
        trainer.fit(module, dm, ckpt_path=ckpt_path, weights_only=True)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val_")}
        rows = trainer.test(module, dm, verbose=False)
    for row in rows:
        metrics.update({k: float(v) for k, v in row.items()})
    return dict(sorted(metrics.items()))
