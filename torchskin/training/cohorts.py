"""Synthetic training cohorts kept by their settings: one folder per setting, checked before use.

A cohort rendered for one set of settings is never used for another: the cohort of
``(subjects, age_effect, size, seed)`` lives in its own folder under the cohort root,
named by those settings (so a sweep over ``data.age_effect`` trains on one cohort per value),
and the ``synthetic`` record of its ``dataset.yaml`` is compared with the request before
each use; a folder whose record differs is refused, naming the settings that differ.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..errors import ConfigError
from ..faces import CohortOptions, check_render_memory, load_dataset, synthetic_cohort
from ..models.registry import study_policy

COHORT_MODEL = "absorptive-exponential"


def cohort_settings(subjects: int, age_effect: float, size: int, seed: int) -> dict:
    """The settings a cohort is rendered with and checked against, as its ``dataset.yaml`` records them.

    Example:
        >>> cohort_settings(12, 0.05, 48, 0)
        {'model': 'absorptive-exponential', 'subjects': 12, 'age_effect': {'slope': 0.05}, 'size': 48, 'seed': 0}
    """
    _check_settings(subjects, age_effect, size, seed)
    roughness = study_policy(COHORT_MODEL).roughness
    return {"model": COHORT_MODEL, "subjects": int(subjects), "age_effect": {roughness: float(age_effect)},
            "size": int(size), "seed": int(seed)}


def cohort_folder(root, subjects: int, age_effect: float, size: int, seed: int) -> Path:
    """The folder under ``root`` that holds the cohort of these settings.

    Example:
        >>> cohort_folder("out/cohort", 12, 0.05, 48, 0).as_posix()
        'out/cohort/subjects12-effect0.05-size48-seed0'
    """
    _check_settings(subjects, age_effect, size, seed)
    return Path(root) / f"subjects{int(subjects)}-effect{float(age_effect)!r}-size{int(size)}-seed{int(seed)}"


def cohort_differences(folder, settings: dict) -> list[str]:
    """``"name: requested R, cohort has C"`` for each setting the cohort in ``folder`` was not rendered with."""
    dataset = load_dataset(folder, verify=False)
    record = dict(dataset.meta.get("synthetic") or {})
    record["subjects"] = len(dataset)
    return [f"{k}: requested {v!r}, cohort has {record.get(k)!r}" for k, v in settings.items() if record.get(k) != v]


def ensure_cohort(root, subjects: int, age_effect: float, size: int, seed: int, *, render: bool = True) -> Path:
    """The cohort folder of these settings, rendered first when it is missing and ``render`` is set.

    Raises:
        ValueError: the folder holds a cohort of other settings (named in the message).
        FileNotFoundError: the cohort is missing and ``render`` is False.
    """
    settings = cohort_settings(subjects, age_effect, size, seed)
    folder = cohort_folder(root, subjects, age_effect, size, seed)
    if not (folder / "subjects.csv").is_file():
        if not render:
            raise FileNotFoundError(f"cohort_dir: no cohort in {folder}; render it with prepare_data() first "
                                    f"(the Trainer calls it)")
        options = CohortOptions(subjects=settings["subjects"], age_effect=age_effect, size=settings["size"],
                                seed=settings["seed"], model=COHORT_MODEL)
        synthetic_cohort(folder, options, progress=False)
    differences = cohort_differences(folder, settings)
    if differences:
        raise ConfigError(f"cohort_dir: {folder} holds a cohort of other settings ({'; '.join(differences)}); "
                         f"remove it or choose another cohort_dir")
    return folder


def _check_settings(subjects, age_effect, size, seed) -> None:
    for name, value, minimum in (("subjects", subjects, 1), ("size", size, 1), ("cohort_seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ConfigError(f"{name}: expected an integer ≥ {minimum}, got {value!r}")
    if isinstance(age_effect, bool) or not isinstance(age_effect, (int, float)) or not math.isfinite(age_effect):
        raise ConfigError(f"age_effect: expected a finite number (slope rise per decade), got {age_effect!r}")
    check_render_memory(size, subjects)

