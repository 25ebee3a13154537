"""The age study's result, :class:`Study`: built once by
:func:`~torchskin.studies.age.pipeline.analyze` when every part exists, and never changed; the
report and the figures are rendered from it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import ConfigError
from ...faces import FaceCurves, FaceDataset
from .fits import CohortFits
from .recovery import RecoveryCheck
from .results import Classification, Correlations


@dataclass(frozen=True)
class Origin:
    """Where a study's curves came from: the capture ``dataset`` it loaded (None for curves given
    directly), its folder ``source``, the ``face`` the regions figure shows (image ``(H, W)`` or
    ``(H, W, 3)``, region labels ``(H, W)``, subject id; None without one), and one line per
    subject, region or curve ``skipped``, with why."""

    dataset: FaceDataset | None = None
    source: str = ""
    face: tuple[np.ndarray, np.ndarray, str] | None = None
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class Timings:
    """Seconds per stage: wall clock, and this process's CPU time."""

    seconds: dict[str, float] = field(default_factory=dict)
    cpu_seconds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """Everything the report is written from.

    Attributes:
        curves: the cohort's curves, batch ``(subjects, regions, channels)``.
        config: as :func:`~torchskin.studies.age.schema.check_config` returns.
        settings: ``{model: (bounds, held values)}`` of its fit
            (:func:`~torchskin.studies.age.fits.study_settings`).
        fits: every model's fits of ``curves``.
        identifiability: ``{model: identifiability(fits, model)}``.
        recovery: the recovery check of a synthetic cohort's planted parameters (None without truth,
            or when its planted model was not fitted).
        correlations: the parameter–age correlations.
        classification: both protocols' scores and the honest protocol's features.
        origin: the dataset the curves came from, and what of it was skipped.
        timings: the stages' times.
    """

    curves: FaceCurves
    config: dict
    settings: dict[str, tuple[dict, dict]]
    fits: CohortFits
    identifiability: dict[str, dict[str, dict]]
    recovery: RecoveryCheck | None
    correlations: Correlations
    classification: Classification
    origin: Origin = field(default_factory=Origin)
    timings: Timings = field(default_factory=Timings)

    @property
    def ages(self) -> np.ndarray:
        """One age per subject, ``(subjects,)``."""
        return subject_ages(self.curves)

    @property
    def covariates(self) -> dict[str, list]:
        """Per-subject covariates by name (``gender``, ``skin_type``, ``cosmetics``…)."""
        return dict(self.curves.covariates)

    @property
    def subject(self) -> int:
        """The index of the subject the per-subject figures show (:func:`figure_subject`)."""
        return figure_subject(self.config, self.fits.subjects)

    @property
    def seconds(self) -> dict[str, float]:
        return self.timings.seconds

    @property
    def cpu_seconds(self) -> dict[str, float]:
        return self.timings.cpu_seconds


def subject_ages(curves: FaceCurves) -> np.ndarray:
    """The curves' ages, one per subject, as a float array ``(subjects,)``."""
    ages = curves.ages
    ages = ages.detach().cpu().numpy() if hasattr(ages, "detach") else np.asarray(ages)
    return np.asarray(ages, dtype=float).ravel()


def figure_subject(config: dict, subjects: tuple[str, ...]) -> int:
    """The index in ``subjects`` of the subject the per-subject figures show (``figures.subject``:
    an index, taken modulo the cohort size, or an id)."""
    want = config["figures"]["subject"]
    if isinstance(want, str):
        if want not in subjects:
            raise ConfigError(f"figures.subject: {want!r} is not a subject of the study")
        return subjects.index(want)
    return int(want) % len(subjects)
