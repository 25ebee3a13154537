"""The option groups of :class:`~torchskin.training.JointAgeModule` and
:class:`~torchskin.training.FaceCurvesDataModule`: small frozen dataclasses.

LightningCLI (jsonargparse) reads each as a nested section of the YAML config
(``model.head_options.lr``, ``data.loading.seed``); Python callers may pass a dataclass or a plain
dict of its fields (:func:`as_options`), as a config dict does.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config import nearest
from ..errors import ConfigError

AGE_LOSSES = ("ce", "mse")
# where joint training starts: the two-stage answer (physics at the rendering fit, head at its optimum
# on those features), the fit with a fresh head, or the model's defaults with a fresh head
STARTS = ("two-stage", "fit", "defaults")


@dataclass(frozen=True)
class HeadOptions:
    """The age head and how it learns.

    Args:
        hidden: units of the ``mlp`` head's hidden layer.
        age_loss: ``"ce"`` (cross-entropy over the study's age groups) or ``"mse"`` (on age).
        lr: Adam's learning rate for the head.
        weight_decay: the head's L2 penalty, relative to the age loss: its Adam group decays by
            λ · ``weight_decay`` (so a small λ does not leave the decay alone to drive the head to zero);
            the two-stage head minimises age loss + ``weight_decay``/2 · ‖head‖² (for the ``mlp``
            head ‖·‖ of its output layer only, where Adam's group decays every layer: held at every
            layer, a tanh network's optimum at this strength is one output for every subject).
        balanced: weight the age groups by inverse frequency among the training subjects
            (as ``class_weight="balanced"`` in scikit-learn).
    """

    hidden: int = 16
    age_loss: str = "ce"
    lr: float = 0.05
    weight_decay: float = 20.0
    balanced: bool = True

    def __post_init__(self):
        if self.age_loss not in AGE_LOSSES:
            raise ConfigError(f"head_options.age_loss: expected one of {AGE_LOSSES}, got {self.age_loss!r}")
        _check_at_least("head_options.hidden", self.hidden, 1)
        for name in ("lr", "weight_decay"):
            _check_at_least(f"head_options.{name}", getattr(self, name), 0.0)


@dataclass(frozen=True)
class JointOptions:
    """Where joint training starts and how far it may take the physics.

    Args:
        start: ``"two-stage"`` (the physics at the rendering fit, the head at its optimum on those
            features: step 0 is the two-stage answer), ``"fit"`` (the fit and a fresh head) or
            ``"defaults"`` (the model's defaults and a fresh head).
        physics_lr: Adam's learning rate for the training subjects' physics.
        anchor: weight of the Mahalanobis distance of the training subjects' physics from their fit,
            ½ Σ ((p − p̂)/σ̂)² per subject (σ̂ the fit's standard errors), beside the age loss; 1 is the
            weight of the fit's Gaussian likelihood, 0 leaves only the rendering loss to hold them.
            Parameters the fit leaves undetermined (infinite σ̂) are held at the fit.
        fidelity: weight of ½ Δχ², the rise of the training curves' χ² over the fit's noise (the
            fit's Gaussian likelihood, which holds the correlated combinations the diagonal anchor
            does not), beside the age loss.
        select: keep the epoch (0, the start, included) whose validation age loss is lowest.
    """

    start: str = "two-stage"
    physics_lr: float = 1e-3
    anchor: float = 1.0
    fidelity: float = 1.0
    select: bool = True

    def __post_init__(self):
        if self.start not in STARTS:
            raise ConfigError(f"joint.start: unknown {self.start!r}; {nearest(self.start, STARTS)}expected one of "
                              f"{list(STARTS)}")
        for name in ("physics_lr", "anchor", "fidelity"):
            _check_at_least(f"joint.{name}", getattr(self, name), 0.0)


@dataclass(frozen=True)
class LoadingOptions:
    """The seeds and workers of :class:`~torchskin.training.FaceCurvesDataModule`.

    Args:
        seed: of the split and of the batch order.
        cohort_seed: of the synthetic cohort (when no dataset is given).
        num_workers: DataLoader workers.
    """

    seed: int = 0
    cohort_seed: int = 0
    num_workers: int = 0

    def __post_init__(self):
        _check_at_least("loading.num_workers", self.num_workers, 0)


def as_options(cls, value, name: str):
    """``value`` as a ``cls`` dataclass: itself, or built from a dict of its fields.

    Raises:
        ConfigError: ``"<name>: unknown key …"``, a value a field refuses (the dataclass's own check,
            naming ``<group>.<field>``), or a value that is neither.

    Example:
        >>> as_options(LoadingOptions, {"seed": 3}, "loading")
        LoadingOptions(seed=3, cohort_seed=0, num_workers=0)
        >>> as_options(LoadingOptions, {"sed": 3}, "loading")
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: loading: unknown key 'sed'; did you mean 'seed'? expected some of ['seed', 'cohort_seed', 'num_workers']
    """
    if isinstance(value, cls):
        return value
    if not isinstance(value, dict):
        raise ConfigError(f"{name}: expected a mapping of {cls.__name__}'s fields, got {value!r}")
    fields = [f.name for f in dataclasses.fields(cls)]
    for key in value:
        if key not in fields:
            raise ConfigError(f"{name}: unknown key {key!r}; {nearest(key, fields)}expected some of {fields}")
    return cls(**value)


def _check_at_least(name: str, value, minimum) -> None:
    kind = int if isinstance(minimum, int) else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or value < minimum:
        what = "an integer" if kind is int else "a number"
        raise ConfigError(f"{name}: expected {what} ≥ {minimum}, got {value!r}")
