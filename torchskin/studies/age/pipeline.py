"""The age study end to end: cohort → curves → fits → identifiability → recovery → statistics →
classification (thesis ch. 5), building the :class:`~torchskin.studies.age.study.Study` the report renders.

:func:`analyze` runs the study on curves already extracted;
:func:`torchskin.studies.age.workflow.age_study` adds the dataset stages (generate the
synthetic cohort when no data is given, load, extract curves) and times every stage, with
one progress bar over the stages.
"""
from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from ...faces import FaceCurves, FaceDataset
from . import statistics
from .classification import classify
from .fits import CohortFits, fit_cohort, no_data_skips, study_settings
from .identifiability import identifiability
from .recovery import RecoveryCheck, planted_correlation, planted_intervals, read_truth, recovery
from .schema import check_config
from .study import Origin, Study, Timings, subject_ages

STAGES = ("cohort", "load", "curves", "fits", "recovery", "statistics", "classification", "report")
# the stages' relative cost (seconds, measured on an 8-subject, 48 px cohort with four models):
# the progress bar advances by these, so its estimate of the time left holds
STAGE_COST = {"cohort": 2.4, "load": 0.1, "curves": 0.8, "fits": 3.1, "recovery": 2.0, "statistics": 0.3,
              "classification": 0.8, "report": 20.0}


def config_text(cfg: dict) -> str:
    """The resolved config as YAML (``--print-config``, and ``config.yaml`` in the output)."""
    import yaml

    plain = {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in cfg.items()}
    return yaml.safe_dump(plain, sort_keys=False, default_flow_style=None, allow_unicode=True)


def planted_model(config: dict, truth: list[dict] | None) -> str | None:
    """``config["recovery"]["model"]``, else the model ``truth``'s rows name (None without truth)."""
    return config["recovery"]["model"] or (truth[0].get("model") if truth else None)


def skipped_lines(dataset: FaceDataset | None, curves: FaceCurves, fits: CohortFits) -> tuple[str, ...]:
    """One line per subject the ``dataset`` could not load, per subject or region without a curve, and
    per curve without signal, each with its reason."""
    lines = [f"{s}: {reason}" for s, reason in (dataset.skipped if dataset is not None else ())]
    lines += [f"{k.subject}" + (f" ({k.region})" if k.region else "") + f": {k.reason}" for k in curves.skipped]
    lines += no_data_skips(fits, [(k.subject, k.region) for k in curves.skipped])
    return tuple(lines)


def _fits(curves: FaceCurves, cfg: dict, timer: StageTimer, *, progress: bool) -> tuple[CohortFits, dict]:
    """Every configured model fitted to ``curves``, and ``{model: (bounds, held values)}`` it used."""
    f = cfg["fit"]
    with timer("fits"):
        fits = fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels, cfg["models"],
                          f, progress=progress)
    return fits, {m: study_settings(m, (f.bounds or {}).get(m), f.fixed) for m in fits.models}


def _recovery(curves: FaceCurves, fits: CohortFits, cfg: dict, truth, held: dict, ident: dict, ages: np.ndarray,
              timer: StageTimer) -> RecoveryCheck | None:
    """The recovery check of ``truth`` (rows of ``truth.csv``, or its path; None: no check); ``ages``: the
    subjects' (:func:`subject_ages`)."""
    if truth is None:
        return None
    rows = read_truth(truth) if isinstance(truth, (str, Path)) else list(truth)
    planted = planted_model(cfg, rows)
    if planted not in fits.results:
        return None
    params = [p for p in cfg["recovery"]["parameters"] if p in fits.results[planted].params and p in rows[0]]
    with timer("recovery"):
        intervals = planted_intervals(curves.measurements, fits, planted, held[planted], params,
                                      tie_slopes=cfg["fit"].tie_slopes)
    checked = recovery(fits, rows, planted, params, intervals=intervals, ident=ident[planted])
    if not checked:
        return None
    return RecoveryCheck(planted, tuple(checked), planted_correlation(fits, rows, planted, ages))


def analyze(curves: FaceCurves, config: dict | None = None, truth=None, *, progress: bool = False,
            timer: StageTimer | None = None, dataset: FaceDataset | None = None, source: str = "",
            face: tuple[np.ndarray, np.ndarray, str] | None = None) -> Study:
    """Fits, identifiability, the recovery check, statistics and classification of ``curves``, in that
    order, each once, and the :class:`~torchskin.studies.age.study.Study` of them.

    Args:
        curves: the cohort's curves.
        config: as :func:`~torchskin.studies.age.schema.check_config` returns (default: its defaults).
        truth: rows of a synthetic cohort's ``truth.csv`` (or its path) for the recovery check.
        progress: a progress bar over the fits.
        timer: times each stage, and gives the study its times (default: a new one, without a bar).
        dataset, source, face: the capture dataset the curves were extracted from, its folder as the
            report names it, and the face the regions figure shows (:class:`~torchskin.studies.age.study.Origin`).
    """
    cfg = config if config is not None else check_config()
    timer = timer or StageTimer()
    fits, settings = _fits(curves, cfg, timer, progress=progress)
    origin = Origin(dataset, source, face, skipped_lines(dataset, curves, fits))
    ident = {m: identifiability(fits, m) for m in fits.models}
    held = {m: fixed for m, (_, fixed) in settings.items()}
    ages = subject_ages(curves)
    checked = _recovery(curves, fits, cfg, truth, held, ident, ages, timer)
    with timer("statistics"):
        corr = statistics.correlations(fits, ages, dict(curves.covariates), cfg["statistics"]["categories"])
    with timer("classification"):
        cls = classify(fits, ages, cfg["classification"], ident)
    return Study(curves=curves, config=cfg, settings=settings, fits=fits, identifiability=ident, recovery=checked,
                 correlations=corr, classification=cls, origin=origin,
                 timings=Timings(dict(timer.seconds), dict(timer.cpu_seconds)))


class StageTimer:
    """Times named stages (wall clock in ``seconds``, this process's CPU time in ``cpu_seconds``) and
    advances one progress bar over them, each by its ``cost`` (default :data:`STAGE_COST`)."""

    def __init__(self, *, progress: bool = False, cost: dict[str, float] | None = None):
        from tqdm.auto import tqdm

        self.cost = dict(cost or STAGE_COST)
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self.bar = tqdm(total=sum(self.cost.values()), desc="age study", disable=not progress, file=sys.stderr,
                        bar_format="{l_bar}{bar}| {elapsed}<{remaining}{postfix}")

    @contextlib.contextmanager
    def __call__(self, name: str):
        self.bar.set_postfix_str(name)
        t, c = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t
            self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + time.process_time() - c
        self.bar.update(self.cost.get(name, 0.0))

    def close(self):
        self.bar.close()
