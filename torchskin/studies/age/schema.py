"""The age study's config schema: one dataclass per section, checked whole before any work.

:func:`check_config` refuses unknown sections and keys (naming the nearest valid ones),
values of the wrong type or out of range, and unknown model names (with the registry's list),
in one line each, so that a typo costs nothing and creates nothing. The check
(:func:`torchskin.config.check_fields`, shared with the other commands' configs) is written
by hand rather than with jsonargparse because its messages must name the config file, the
section and the nearest keys in one line (jsonargparse reports a nested-dataclass error as
a multi-line usage dump).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional, Union

from ...config import SEED, check_fields, field_range, nearest
from ...errors import ConfigError
from ...faces import CohortOptions, FaceCurveOptions, check_render_memory
from ...faces.face_shape import REGION_NAMES
from ...models import available_models
from ...protocol import AGE_GROUP_PAIRS, DEFAULT_FEATURES, RGB, STUDY_MODELS
from . import statistics
from .fits import CohortFitOptions
from .references import check_references


@dataclass
class StatisticsSection:
    categories: list = field(default_factory=lambda: list(statistics.CATEGORIES),
                             metadata=field_range(choices=statistics.CATEGORIES))


@dataclass
class ClassificationSection:
    parameters: list = field(default_factory=lambda: list(DEFAULT_FEATURES))
    regions: Optional[list] = field(default=None, metadata=field_range(choices=REGION_NAMES))
    channels: Optional[list] = field(default=None, metadata=field_range(choices=(*RGB, "gray")))
    pairs: list = field(default_factory=lambda: [list(p) for p in AGE_GROUP_PAIRS])
    folds: int = field(default=5, metadata=field_range(2))
    permutations: int = field(default=99, metadata=field_range(19))
    stop_after: int = field(default=10, metadata=field_range(1))
    repeats: int = field(default=10, metadata=field_range(1))
    test_size: float = field(default=0.1, metadata=field_range(0.01, 0.9))
    seed: int = field(default=0, metadata=SEED)


@dataclass
class RecoverySection:
    model: Optional[str] = None
    parameters: list = field(default_factory=lambda: list(DEFAULT_FEATURES))


@dataclass
class FiguresSection:
    subject: Union[int, str] = field(default=0, metadata=field_range(0))


# the sections that are the options of the functions they configure, kept as those objects in the
# resolved config; the other sections resolve to mappings
OPTIONS = {"cohort": CohortOptions, "curves": FaceCurveOptions, "fit": CohortFitOptions}
SECTIONS = {**OPTIONS, "statistics": StatisticsSection, "classification": ClassificationSection,
            "recovery": RecoverySection, "figures": FiguresSection}
TOP_LEVEL = ("data", "models", *SECTIONS)


def _section(name: str, value, source: str):
    schema = SECTIONS[name]
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {name}: expected a mapping, got {type(value).__name__}")
    check_fields(schema, value, source, name)
    return schema(**value) if name in OPTIONS else dataclasses.asdict(schema(**value))


def _models(value, source: str) -> list:
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(m, str) for m in value):
        raise ConfigError(f"{source}: models: expected a non-empty list of registry names, got {value!r}")
    known = available_models()
    for m in value:
        if m not in known:
            raise ConfigError(f"{source}: models: unknown model {m!r}; {nearest(m, known)}"
                              f"the registry has {', '.join(known)}")
    return list(value)


def check_config(raw: dict | None = None, source: str = "config") -> dict:
    """The resolved study config: every section's defaults updated from ``raw``, checked whole; the
    ``cohort``, ``curves`` and ``fit`` sections are the options objects of the functions they configure
    (:class:`~torchskin.faces.CohortOptions`, :class:`~torchskin.faces.FaceCurveOptions`,
    :class:`~torchskin.studies.age.fits.CohortFitOptions`), the others mappings.

    Raises:
        ConfigError: an unknown section or key (with the nearest valid ones), a value of the wrong
            type or out of range (e.g. ``classification.folds`` < 2, ``permutations`` < 19,
            ``cohort.subjects`` < 2), an unknown model, a name inside a section that the models,
            the age groups, the regions or the channels lack, or a value the named model refuses
            (:func:`~torchskin.studies.age.references.check_references`), or a cohort too large
            for memory. ``figures.subject`` is checked against the subjects once the data are
            known (:func:`~torchskin.studies.age.references.check_subject`).

    Example:
        >>> check_config({"classification": {"folds": 3}})["classification"]["folds"]
        3
        >>> check_config({"cohort": {"subjets": 4}}, "c.yaml")
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: c.yaml: cohort: unknown key 'subjets'; did you mean 'subjects'? valid keys: subjects, age_effect, size, seed, model, cosmetics_smoothing, face, read_noise, shot_noise, flash_falloff, motion, motion_pixels, bits, batch
    """
    raw = dict(raw or {})
    for key in raw:
        if key not in TOP_LEVEL:
            raise ConfigError(f"{source}: unknown section {key!r}; {nearest(key, TOP_LEVEL)}"
                              f"valid sections: {', '.join(TOP_LEVEL)}")
    data = raw.get("data")
    if data is not None and not isinstance(data, str):
        raise ConfigError(f"{source}: data: expected a folder path, got {data!r}")
    cfg = {"data": data, "models": _models(raw["models"], source) if "models" in raw else list(STUDY_MODELS)}
    cfg.update({name: _section(name, raw.get(name), source) for name in SECTIONS})
    if cfg["recovery"]["model"] is not None:
        _models([cfg["recovery"]["model"]], f"{source}: recovery.model")
    cohort, curves = cfg["cohort"], cfg["curves"]
    if cohort.model not in available_models():
        _models([cohort.model], f"{source}: cohort.model")
    if curves.mode == "pixels" and curves.bin_angle == "center":
        raise ConfigError(f"{source}: curves.bin_angle: 'center' needs curves.mode 'bins', got mode 'pixels'")
    check_references(cfg, source)
    check_render_memory(cohort.size, cohort.subjects, cohort.batch, f"{source}: cohort.size")
    return cfg
