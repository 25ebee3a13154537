"""A ``joint`` trial's config (the layout of the packaged joint.yaml), checked before any trial runs.

Every section is checked against what it configures: ``model`` against
:class:`~torchskin.training.JointAgeModule`'s arguments and ``data`` against
:class:`~torchskin.training.FaceCurvesDataModule`'s (keys with the nearest valid ones, types
from their signatures, then their own value checks), ``trainer`` against
``pytorch_lightning.Trainer``'s (keys, then types as ``torchskin train`` parses them, with
jsonargparse, then the Trainer built once from them), and the values the classes take unchecked
(:func:`~torchskin.training.checks.check_training`: the seed, the physics, the paths). So a typo in a grid key or a bad value in the last trial of a sweep fails at
once, in one line naming the key, and nothing is rendered, trained or written.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import re
import typing

from ..config import check_fields, check_keys, check_value, field_range
from ..errors import ConfigError

SECTIONS = ("seed_everything", "trainer", "model", "data", "ckpt_path")
# training, validation and testing need a subject each (FaceCurvesDataModule.check_split)
MIN_SUBJECTS = 3


def _arguments(cls) -> dict[str, inspect.Parameter]:
    return {n: p for n, p in inspect.signature(cls.__init__).parameters.items() if n != "self"}


def _section(name: str, value, cls) -> dict:
    """``value`` (the keyword arguments of ``cls``) with its keys and types checked."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{name}: expected a mapping of {cls.__name__}'s arguments, got {value!r}")
    hints = typing.get_type_hints(cls.__init__)
    check_keys(name, value, _arguments(cls))
    for key, v in value.items():
        if key in hints and dataclasses.is_dataclass(hints[key]) and isinstance(v, dict):
            check_fields(hints[key], v, name, key)          # an option group: its fields
        elif key in hints:
            check_value(f"{name}.{key}", v, hints[key], {})
    try:
        cls(**value)                        # the class's own checks of the values (ranges, choices)
    except (ValueError, TypeError, KeyError) as exc:
        text = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{name}.{text}" if text.split(":")[0] in value else f"{name}: {text}") from None
    return value


@functools.lru_cache(maxsize=None)
def _trainer_parser():
    import pytorch_lightning as pl
    from jsonargparse import ArgumentParser

    parser = ArgumentParser(exit_on_error=False)
    parser.add_class_arguments(pl.Trainer, "trainer")
    return parser


@functools.lru_cache(maxsize=256)
def _check_trainer(text: str) -> None:
    """The ``trainer`` section (JSON ``text``: trials sharing one are checked once)."""
    import pytorch_lightning as pl
    from jsonargparse import ArgumentError

    value = json.loads(text)
    if not isinstance(value, dict):
        raise ConfigError(f"trainer: expected a mapping of pytorch_lightning.Trainer's arguments, got {value!r}")
    arguments = _arguments(pl.Trainer)
    check_keys("trainer", value, arguments)
    try:
        _trainer_parser().parse_object({"trainer": value})
    except ArgumentError as exc:
        found = re.search(r'"trainer\.([^"]+)"', str(exc))
        key = found.group(1) if found else None
        if key not in value:
            raise ConfigError(f"trainer: {' '.join(str(exc).split())}") from None
        expected = str(arguments[key].annotation).replace("typing.", "")
        raise ConfigError(f"trainer.{key}: expected {expected}, got {value[key]!r}") from None


def check_joint(config: dict) -> None:
    """Refuse a joint trial config that training would refuse, before anything runs.

    Raises:
        ConfigError: an unknown section or key (with the nearest valid ones), a value of the wrong
            type or refused by the class it configures, a synthetic cohort of fewer than
            :data:`MIN_SUBJECTS` subjects, or a ``data.dataset`` or ``ckpt_path`` that is missing.

    Example:
        >>> check_joint({"model": {"lam": 0.1}, "data": {"subjects": 12}})
        >>> check_joint({"model": {"lamm": 0.1}})            # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: model: unknown key 'lamm'; did you mean 'lam'? valid keys: model, ...
    """
    from ..training import FaceCurvesDataModule, JointAgeModule
    from ..training.checks import check_training
    from ..training.run import TRAINER_DEFAULTS

    check_keys("joint config", config, SECTIONS)
    check_value("seed_everything", config.get("seed_everything", 0), int, field_range(0, 2 ** 32 - 1))
    _section("model", config.get("model"), JointAgeModule)
    data = _section("data", config.get("data"), FaceCurvesDataModule)
    if config.get("trainer") is not None:
        _check_trainer(json.dumps(config["trainer"], sort_keys=True, default=str))
    if data.get("dataset") is None:
        subjects = data.get("subjects", _arguments(FaceCurvesDataModule)["subjects"].default)
        if subjects < MIN_SUBJECTS:
            raise ConfigError(f"data.subjects: training, validation and testing need a subject each: "
                              f"expected a value ≥ {MIN_SUBJECTS}, got {subjects}")
    try:
        check_training(config)          # the values the classes take unchecked: seed, physics, paths, checkpoint
    except FileNotFoundError as exc:
        raise ConfigError(str(exc)) from None
    trainer = {**TRAINER_DEFAULTS, **(config.get("trainer") or {})}
    _check_built_trainer(json.dumps(trainer, sort_keys=True, default=str))


@functools.lru_cache(maxsize=256)
def _check_built_trainer(text: str) -> None:
    """The Trainer of a trial's options (JSON ``text``) built once, as the trial will build it
    (:func:`~torchskin.training.checks.check_trainer`): trials sharing them are checked once."""
    from ..training.checks import check_trainer

    check_trainer(json.loads(text))
