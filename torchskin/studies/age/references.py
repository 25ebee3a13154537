"""The names and values inside the study config's sections, checked against what they refer to.

The schema (:mod:`~torchskin.studies.age.schema`) checks each key's type and range; these
checks read the registry's parameter tables (``build_model(name).specs``), the study's age
groups and the subjects: a fixed value, an age effect, a fit range, a classification feature
or pair, a recovery parameter and the figures' subject must name something the study has,
with a value the model accepts. Each refusal is one line naming the key and the allowed names.
"""
from __future__ import annotations

from pathlib import Path

from ...config import check_fixed, check_model_bounds, finite_number, nearest, parameters_of, unknown_parameter
from ...errors import ConfigError
from ...faces import CohortOptions
from ...faces.age_groups import AGE_GROUPS
from ...models import available_models, build_model, study_policy


def check_bounds(bounds: dict, models, where: str) -> None:
    """``fit.bounds``: ``{model: {parameter: [lo, hi]}}`` over the study's ``models``
    (:func:`check_model_bounds`)."""
    for model, ranges in bounds.items():
        if model not in models:
            raise ConfigError(f"{where}: {model!r} is not one of the study's models {list(models)}")
        check_model_bounds(model, ranges, f"{where}.{model}")


def check_age_effect(cohort: CohortOptions, where: str) -> None:
    """``cohort.age_effect``: a finite number (the rise of the cohort model's roughness per decade;
    only 0 for a model without one) or ``{parameter: rise per decade}`` over the model's free parameters."""
    effect, model = cohort.age_effect, cohort.model
    probe = build_model(model)
    if not isinstance(effect, dict):
        if not finite_number(effect):
            raise ConfigError(f"{where}: expected a finite number, got {effect!r}")
        if effect and study_policy(model).roughness is None:
            raise ConfigError(f"{where}: cohort.model {model!r} has no roughness parameter for a number to "
                              f"raise; give {{parameter: rise per decade}} over {list(probe.free_names())}, or 0")
        return
    for name, value in effect.items():
        if name not in probe.free_names():
            raise unknown_parameter(f"{where} ({model})", name, probe.free_names())
        if not finite_number(value):
            raise ConfigError(f"{where}.{name}: expected a finite number, got {value!r}")


def check_names(names, known, where: str, used=None) -> None:
    """Each of ``names`` one of ``known``; and, given ``used``, one at least among ``used``."""
    for name in names:
        if name not in known:
            raise ConfigError(f"{where}: unknown parameter {name!r}; {nearest(name, known)}"
                              f"expected some of {list(known)}")
    if used is not None and names and not set(names) & set(used):
        raise ConfigError(f"{where}: none of {list(names)} is a parameter of the models it is used with; "
                          f"expected some of {list(used)}")


def check_pairs(pairs, where: str) -> None:
    """``classification.pairs``: two different age groups (:data:`~torchskin.faces.age_groups.AGE_GROUPS`) each."""
    if not pairs:
        raise ConfigError(f"{where}: expected at least one pair of age groups out of {list(AGE_GROUPS)}")
    for pair in pairs:
        if not isinstance(pair, (list, tuple)) or len(pair) != 2 or pair[0] == pair[1] or \
                any(isinstance(g, bool) or g not in AGE_GROUPS for g in pair):
            raise ConfigError(f"{where}: expected pairs of two different age groups out of {list(AGE_GROUPS)}, "
                              f"got {pair!r}")


def check_references(cfg: dict, source: str) -> None:
    """Every name and value inside the resolved config ``cfg`` against the models and the age groups.

    Raises:
        ConfigError: one line naming the key and what it allows.
    """
    fit, models = cfg["fit"], cfg["models"]
    check_fixed(fit.fixed, models, f"{source}: fit.fixed")
    check_bounds(fit.bounds, models, f"{source}: fit.bounds")
    check_age_effect(cfg["cohort"], f"{source}: cohort.age_effect")
    # the lists name parameters across models (each model uses those it has): a name no model of
    # the registry has is refused, and so is a list none of whose names the study's models have
    known = parameters_of(available_models())
    classification = cfg["classification"]
    check_names(classification["parameters"], ("slope", *known), f"{source}: classification.parameters",
                used=("slope", *parameters_of(models)))
    check_pairs(classification["pairs"], f"{source}: classification.pairs")
    recovery = cfg["recovery"]
    if recovery["model"] is not None and recovery["model"] not in models:
        raise ConfigError(f"{source}: recovery.model: {recovery['model']!r} is not one of the study's models "
                          f"{list(models)}, so no fit of it is checked")
    planted = [recovery["model"]] if recovery["model"] else [cfg["cohort"].model, *models]
    check_names(recovery["parameters"], known, f"{source}: recovery.parameters", used=parameters_of(planted))


def study_subjects(cfg: dict, data) -> tuple[str, ...] | None:
    """The ids of the subjects a study of ``cfg`` reads: those of dataset folder ``data``'s
    ``subjects.csv`` (None when it has none: the study refuses the folder itself), or (``data``
    None) those of the synthetic cohort it would render."""
    if data is None:
        from ...faces.synthetic import table_5_1_cohort

        cohort = cfg["cohort"]
        return tuple(r["subject"] for r in table_5_1_cohort(cohort.subjects, cohort.seed))
    if not (Path(data) / "subjects.csv").is_file():
        return None
    from ...faces import load_dataset

    return tuple(load_dataset(Path(data), on_error="skip", verify=False).subjects)


def check_subject(cfg: dict, data, source: str = "config") -> None:
    """``figures.subject`` against the subjects of the study of ``cfg`` on ``data``
    (:func:`study_subjects`): an index below their number, or one of their ids.

    Raises:
        ConfigError: naming the index range or the nearest ids.
    """
    subjects, want = study_subjects(cfg, data), cfg["figures"]["subject"]
    if subjects is None:
        return
    if isinstance(want, str):
        if want not in subjects:
            raise ConfigError(f"{source}: figures.subject: {want!r} is not a subject of the study; "
                              f"{nearest(want, subjects)}expected an index below {len(subjects)} or one of "
                              f"{', '.join(subjects[:6])}{', …' if len(subjects) > 6 else ''}")
    elif not 0 <= want < len(subjects):
        raise ConfigError(f"{source}: figures.subject: expected an index in [0, {len(subjects) - 1}] "
                          f"({len(subjects)} subjects) or a subject id, got {want!r}")
