"""The age study end to end: cohort → curves → fits → statistics → classification (thesis ch. 5).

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...models import study_policy
from . import classification, statistics
from .fits import CohortFits, fit_cohort
from .identifiability import identifiability
from .recovery import planted_intervals, read_truth, recovery
from .schema import check_config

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


@dataclass
class Study:
    """Everything the report is written from."""

    curves: object                      # torchskin.faces.FaceCurves (or anything with its attributes)
    fits: CohortFits
    correlations: list[dict]
    classification: list[dict]
    config: dict
    recovery: list[dict] | None = None
    truth: list[dict] | None = None
    dataset: object = None              # torchskin.faces.FaceDataset, when the study loaded one
    source: str = ""
    seconds: dict[str, float] = field(default_factory=dict)
    cpu_seconds: dict[str, float] = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    identifiability: dict = field(default_factory=dict)   # {model: identifiability(fits, model)}
    face: tuple | None = None           # (image (H, W[, 3]), region labels (H, W), subject) for the regions figure

    @property
    def ages(self) -> np.ndarray:
        return np.asarray(self.curves.ages, dtype=float).ravel()

    @property
    def planted_model(self) -> str | None:
        """The model the recovery check compares with ``truth``: ``recovery.model``, else the one
        ``truth.csv`` names (None without truth)."""
        return planted_model(self.config, self.truth)


def planted_model(config: dict, truth: list[dict] | None) -> str | None:
    """``config["recovery"]["model"]``, else the model ``truth``'s rows name (None without truth)."""
    return config["recovery"]["model"] or (truth[0].get("model") if truth else None)


def _ages(curves) -> np.ndarray:
    ages = curves.ages
    ages = ages.detach().cpu().numpy() if hasattr(ages, "detach") else np.asarray(ages)
    return np.asarray(ages, dtype=float).ravel()


def honest_features(fits: CohortFits, model: str, wanted, ident: dict) -> tuple[list[str], list[str]]:
    """The honest protocol's features of ``model``: the ``wanted`` parameters (``slope`` stands for
    the model's roughness) that its fit determined and the data identify (``ident``:
    :func:`~torchskin.studies.age.identifiability.identifiability`); and ``parameter: reason`` for
    each one left out."""
    roughness = study_policy(model).roughness or "slope"
    chosen, excluded = [], []
    for p in wanted:
        p = roughness if p == "slope" else p
        if p in chosen or p not in fits.fitted_parameters(model):
            continue
        if ident[p]["identifiable"]:
            chosen.append(p)
        else:
            excluded.append(f"{p}: {ident[p]['reason']}")
    return chosen, excluded


def classify(fits: CohortFits, ages, options: dict, ident: dict | None = None) -> list[dict]:
    """Both protocols for every model with fitted parameters: the thesis's on each single parameter
    and channel (Tables 5.9–5.15), the honest one and age regression on the features the data
    identify (``ident``: ``{model: identifiability(fits, model)}``, computed when None)."""
    o = options
    pairs = [tuple(p) for p in o["pairs"]]
    rows = []
    for model in fits.models:
        fitted = fits.fitted_parameters(model)
        if not fitted:
            continue
        for p in fitted:
            for ch in fits.channels:
                fs = classification.feature_set(fits, model, (p,), channels=(ch,), ages=ages)
                if not fs.names:
                    continue
                for row in classification.thesis_protocol(fs, pairs, o["repeats"], o["test_size"], o["seed"]):
                    rows.append({"model": model, "features": f"{p}:{ch}", **row})
        info = (ident or {}).get(model) or identifiability(fits, model)
        chosen, excluded = honest_features(fits, model, o["parameters"], info)
        fs = classification.feature_set(fits, model, chosen, o["regions"], o["channels"], ages=ages)
        if not fs.names:
            continue
        honest = classification.honest_rows(fs, pairs, o["folds"], o["permutations"], o["seed"], o["stop_after"])
        honest += classification.age_regression(fs)
        rows += [{"model": model, "features": fs.label, "excluded": "; ".join(excluded), **row} for row in honest]
    return [{k: row.get(k, "") for k in classification.COLUMNS} for row in rows]


def analyze(curves, config: dict | None = None, truth=None, progress: bool = False, timer=None) -> Study:
    """Fits, statistics and classification of ``curves`` (a :class:`torchskin.faces.FaceCurves`).

    Args:
        config: as :func:`~torchskin.studies.age.schema.check_config` returns (default: its defaults).
        truth: rows of a synthetic cohort's ``truth.csv`` (or its path) for the recovery check.
        timer: optional ``callable(stage_name)`` context manager used to time each stage.
    """
    cfg = config if config is not None else check_config()
    timer = timer or (lambda name: contextlib.nullcontext())
    ages = _ages(curves)
    with timer("fits"):
        fits = fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels, cfg["models"],
                          cfg["fit"], progress=progress)
    rec, rows = None, None
    if truth is not None:
        rows = read_truth(truth) if isinstance(truth, (str, Path)) else list(truth)
        planted = planted_model(cfg, rows)
        if planted in fits.results:
            params = [p for p in cfg["recovery"]["parameters"] if p in fits.results[planted].params and p in rows[0]]
            with timer("recovery"):
                intervals = planted_intervals(curves.measurements, fits, planted, cfg["fit"], params)
            rec = recovery(fits, rows, planted, params, intervals=intervals)
    with timer("statistics"):
        corr = statistics.correlations(fits, ages, dict(getattr(curves, "covariates", {}) or {}),
                                       cfg["statistics"]["categories"])
    ident = {m: identifiability(fits, m) for m in fits.models}
    with timer("classification"):
        cls = classify(fits, ages, cfg["classification"], ident)
    return Study(curves, fits, corr, cls, cfg, rec, rows, identifiability=ident)


class StageTimer:
    """Times named stages (wall clock in ``seconds``, this process's CPU time in ``cpu_seconds``) and
    advances one progress bar over them, each by its ``cost`` (default :data:`STAGE_COST`)."""

    def __init__(self, progress: bool, cost: dict[str, float] | None = None):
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
