"""The thesis's chapter 3 comparison on CUReT: every model fitted to every sample.

Conventions: Angles and frames, The comparison models, Fit metrics.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from tqdm.auto import tqdm

from ..config import check_fields, check_value, data_dir, field_range, load_config, resolve_path
from ..data import curet
from ..errors import ConfigError
from ..figures.curet import figure_prediction, figure_spheres
from ..fitting import FitResult, fit
from ..fitting.api import METHODS
from ..fitting.objective import NORMALIZATIONS
from ..io import csv_cell, markdown_table, write_csv, write_text
from ..models import MODEL_LABELS, THESIS_MODELS, available_models
from .thesis import curet_tables as thesis_tables

MODELS = THESIS_MODELS


# CUReT numbers its samples 1–61 (the data guide)
SAMPLE_IDS = field_range(1, 61)


@dataclass
class FitOptions:
    """The :func:`~torchskin.fitting.fit` options a comparison config may set (``fit_options``);
    the others (normalization, tied slopes, progress) are the comparison's own."""

    method: str = field(default="grid+gradient", metadata=field_range(choices=METHODS))
    bounds: Optional[dict] = None
    fixed: Optional[dict] = None
    grid: Optional[dict] = None
    starts: int = field(default=6, metadata=field_range(1))
    random_starts: int = field(default=2, metadata=field_range(0))
    init: Optional[dict] = None
    max_iter: int = field(default=30, metadata=field_range(1))
    max_memory: float = field(default=256e6, metadata=field_range(1.0))
    seed: int = field(default=0, metadata=field_range(0))


@dataclass
class ComparisonConfig:
    """What to fit and where to write it; ``data`` and ``out`` are folders."""

    data: str
    out: str = "out/curet_comparison"
    normalization: str = field(default="max", metadata=field_range(choices=NORMALIZATIONS))
    tie_slopes: bool = True
    models: tuple[str, ...] = MODELS
    table_samples: tuple[int, ...] = field(default=tuple(thesis_tables.SAMPLES),
                                           metadata=field_range(choices=tuple(thesis_tables.SAMPLES)))
    extra_samples: tuple[int, ...] = field(default=(39, 5), metadata=SAMPLE_IDS)
    figure_samples: tuple[int, ...] = field(default=(53, 61), metadata=SAMPLE_IDS)
    sphere_samples: tuple[int, ...] = field(default=(48, 25), metadata=SAMPLE_IDS)
    fit_options: dict = field(default_factory=dict)

    @classmethod
    def from_yaml(cls, path, data=None, out=None) -> "ComparisonConfig":
        """Read a YAML config; ``data``/``out`` (e.g. from the command line) override its values.

        Relative ``data``/``out`` in the file are taken against the file's folder;
        without ``data`` anywhere, ``$TORCHSKIN_DATA/curet`` is used. The whole config is checked
        first (:func:`torchskin.config.check_fields`), before anything is read or created.

        Raises:
            ConfigError: an unknown key (with the nearest valid ones), a value of the wrong type
                or out of range, an unknown model (with the registry's list) or ``fit_options`` key.
        """
        raw = load_config(path)
        check_fields(cls, {k: v for k, v in raw.items() if not (k == "data" and v is None)}, str(path))
        if "models" in raw:
            if not raw["models"]:
                raise ConfigError(f"{path}: models: expected at least one registry name, got []")
            check_value(f"{path}: models", raw["models"], list, field_range(choices=available_models()))
        check_fields(FitOptions, raw.get("fit_options", {}), str(path), "fit_options")
        base = Path(path).resolve().parent
        for key in ("data", "out"):
            if raw.get(key) is not None:
                raw[key] = str(resolve_path(raw[key], base))
        if data is not None or raw.get("data") is None:
            raw["data"] = str(data_dir(data, "curet"))
        if out is not None:
            raw["out"] = str(out)
        for key in ("models", "table_samples", "extra_samples", "figure_samples", "sphere_samples"):
            if key in raw:
                raw[key] = tuple(raw[key])
        return cls(**raw)


@dataclass
class Comparison:
    dataset: curet.CuretDataset
    results: dict[str, FitResult]
    seconds: dict[str, float]
    config: ComparisonConfig

    def delta(self, model: str, sample: int) -> float:
        """Channel-mean Δ_RMS of ``model`` for CUReT ``sample``."""
        return float(self.results[model].delta_rms[self.dataset.index(sample)].mean())

    def winner(self, sample: int) -> str:
        """The model with the lowest Δ_RMS; a tie within 1e-6 goes to the model listed first."""
        best = min(self.delta(m, sample) for m in self.results)
        return next(m for m in self.results if self.delta(m, sample) <= best + 1e-6)


def fit_or_stop(model, data, **options) -> FitResult:
    """:func:`torchskin.fitting.fit`, except that an interrupted fit raises ``KeyboardInterrupt``.

    ``fit`` returns after a Ctrl-C with the unfinished curves flagged (and warns);
    a long command must stop instead, so that no table is written from them, and
    say so once: the fit's own warnings are dropped then, and passed on otherwise.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit(model, data, **options)
    if result.interrupted or bool(np.any(np.asarray(result.status) == "interrupted")):
        raise KeyboardInterrupt
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return result


def run(config: ComparisonConfig, *, progress: bool = False) -> Comparison:
    """Fit every model of ``config`` to every sample; a Ctrl-C stops the whole run (``KeyboardInterrupt``)."""
    ds = curet.load(config.data)
    missing = [s for s in config.table_samples if s not in ds.sample_ids]
    if missing:
        # checked before the fits: the tables need them (missing figure and extra samples are left out)
        raise ConfigError(f"table_samples: {missing} are not in {config.data} (have {len(ds.sample_ids)} samples)")
    data = ds.measurements(exclude_specular=True)
    results, seconds = {}, {}
    # R–H first: its optimum (with a = 0) seeds the absorptive model that contains it
    order = sorted(config.models, key=lambda m: m.startswith("absorptive-"))
    for name in tqdm(order, desc="models", disable=not progress, leave=False):
        t = time.perf_counter()
        options = dict(config.fit_options)
        nested = "rh-" + name.split("-", 1)[1] if name.startswith("absorptive-") else None
        if nested in results:
            options["init"] = {k: v for k, v in results[nested].params.items() if k in ("slope", "beta", "n")}
            options["init"]["absorption"] = 0.0
        results[name] = fit_or_stop(name, data, normalization=config.normalization, tie_slopes=config.tie_slopes,
                                    progress=progress, **options)
        seconds[name] = time.perf_counter() - t
    results = {m: results[m] for m in config.models}
    return Comparison(ds, results, seconds, config)


def rows(cmp: Comparison) -> list[dict]:
    """One row per (sample, channel, model), every parameter with its error and bound flag."""
    out = []
    ds = cmp.dataset
    for name, res in cmp.results.items():
        for rec in res.to_records():
            s, c = rec.pop("index")
            rec.pop("model")
            out.append({"sample": ds.sample_ids[s], "name": ds.names.get(ds.sample_ids[s], ""),
                        "channel": ds.channels[c], "model": name, **rec})
    return out


def _cell(v) -> str:
    return f"{v:.4f}" if isinstance(v, float) else str(v)


def _table(header: list[str], body: list[list]) -> str:
    return markdown_table(header, body, cell=_cell)


def _mean(xs) -> float:
    return float(np.mean(xs))


def _param(cmp: Comparison, model: str, key: str, sample: int) -> float:
    return float(cmp.results[model].params[key][cmp.dataset.index(sample)].mean())


def _chi(cmp: Comparison, model: str, sample: int) -> float:
    return float(cmp.results[model].chi2_dof[cmp.dataset.index(sample)].mean())


def _label(s: int) -> str:
    return f"{thesis_tables.SAMPLES[s]} ({s})"


def _fitted(cmp: Comparison) -> list[str]:
    return [m for m in MODELS if m in cmp.results]


def _setup(cmp: Comparison) -> list[str]:
    """The title and the set-up: data, normalization, ranges, fit times."""
    ds, cfg = cmp.dataset, cmp.config
    gray = ds.channels == ("gray",)
    return [
        "# CUReT comparison (thesis chapter 3)",
        "",
        f"Data: `{cfg.data}` — {len(ds.sample_ids)} samples, channels {', '.join(ds.channels)}, "
        f"{int((~ds.specular).sum())} non-specular measurements; `{cfg.normalization}` normalization, "
        f"slopes {'tied (s = s′)' if cfg.tie_slopes else 'free'}, the thesis's ranges "
        "(s ∈ [0.12, 4.1], β ∈ [0.01, 1], n ∈ [1.3, 1.5], a ∈ [0, 1]). Fitted by torchskin "
        "`grid+gradient` (a coarse grid, then bounded Levenberg–Marquardt), not the thesis's exhaustive grid.",
        "",
        "Δ_RMS is eq 3.16 **as printed** (100/K outside the root). "
        + ("Our data is the gray average of R, G and B, while the thesis fits each channel: every thesis value "
           "below is the **mean of its three channels**, which is not the same as a fit to the gray average."
           if gray else "Values are means over the channels, beside the thesis's channel means."),
        "",
        "Fit times: " + ", ".join(f"{MODEL_LABELS[m]} {cmp.seconds[m]:.1f} s" for m in _fitted(cmp)) + ".",
        "",
    ]


def _table_3_2(cmp: Comparison) -> list[str]:
    """Table 3.2: Δ_RMS per model beside the thesis's."""
    cfg, have = cmp.config, _fitted(cmp)
    models = [m for m in ("absorptive-exponential", "absorptive-gaussian", "jensen", "oren-nayar") if m in have]
    header = ["Sample"] + [f"{MODEL_LABELS[m]} (ours)" for m in models] + \
             [f"{MODEL_LABELS[m]} (thesis)" for m in models] + ["best (ours)", "best (thesis)"]
    body, matched = [], 0
    for s in cfg.table_samples:
        ours = [cmp.delta(m, s) for m in models]
        th = [_mean(thesis_tables.TABLE_3_2[s][m]) for m in models]
        if "absorptive-exponential" in models and ours[0] <= th[0] + 1e-9:
            matched += 1
        best_th = MODEL_LABELS[models[int(np.argmin(th))]]
        body.append([_label(s), *ours, *th, MODEL_LABELS[cmp.winner(s)], best_th])
    return ["## Table 3.2 — Δ_RMS per model", "", _table(header, body), "",
            f"The new Exponential model matches or beats the thesis's channel-mean Δ_RMS on **{matched} of "
            f"{len(cfg.table_samples)}** samples. 'best (ours)' ranks all fitted models, Lambert and R–H included.",
            ""]


def _table_3_3(cmp: Comparison) -> list[str]:
    """Table 3.3: the new model against R–H and its fitted absorption (needs all four of them)."""
    ds, cfg = cmp.dataset, cmp.config
    body = []
    for s in cfg.table_samples:
        row = [_label(s)]
        for corr in ("exponential", "gaussian"):
            new, rh = f"absorptive-{corr}", f"rh-{corr}"
            th = thesis_tables.TABLE_3_3[s][corr]
            row += [cmp.delta(new, s), cmp.delta(rh, s), _param(cmp, new, "absorption", s),
                    _mean(th["new"]), _mean(th["rh"]), _mean(th["a"])]
        body.append(row)
    header = ["Sample"] + [f"{c} {k}" for c in ("Exp", "Gauss")
                           for k in ("new", "R–H", "a", "new (thesis)", "R–H (thesis)", "a (thesis)")]
    worse = [(s, c) for s in ds.sample_ids for c in ("exponential", "gaussian")
             if cmp.delta(f"absorptive-{c}", s) > cmp.delta(f"rh-{c}", s) + 1e-6]
    return ["## Table 3.3 — new model against R–H, and the fitted absorption a", "", _table(header, body), "",
            f"Over all {len(ds.sample_ids)} samples the new model is never worse than R–H it contains "
            f"(violations: {len(worse)}).", ""]


def _table_3_4(cmp: Comparison) -> list[str]:
    """Table 3.4: χ²/ν of the new and the R–H models."""
    t34 = ("absorptive-exponential", "absorptive-gaussian", "rh-exponential", "rh-gaussian")
    body = [[_label(s), *[_chi(cmp, m, s) for m in t34],
             *[_mean(thesis_tables.TABLE_3_4[s][m]) for m in t34]] for s in cmp.config.table_samples]
    header = ["Sample"] + [f"{MODEL_LABELS[m]} (ours)" for m in t34] + [f"{MODEL_LABELS[m]} (thesis)" for m in t34]
    return ["## Table 3.4 — χ²/ν (eq 3.17, on normalized data)", "", _table(header, body), ""]


def _extra_samples(cmp: Comparison) -> list[str]:
    """The samples the thesis did not fit: Δ_RMS per model, and the new Exponential model's fit."""
    ds, have = cmp.dataset, _fitted(cmp)
    body = [[f"{ds.names.get(s, '')} ({s})", *[cmp.delta(m, s) for m in have], MODEL_LABELS[cmp.winner(s)]]
            for s in cmp.config.extra_samples if s in ds.sample_ids]
    out = ["## Samples the thesis did not fit", "", _table(["Sample"] + [MODEL_LABELS[m] for m in have] + ["best"], body),
           ""]
    for s in cmp.config.extra_samples:
        if s in ds.sample_ids and "absorptive-exponential" in have:
            res = cmp.results["absorptive-exponential"]
            out += [f"```\n{ds.names.get(s, s)} ({s}): " + res.summary((ds.index(s), 0)) + "\n```", ""]
    return out


def _all_samples(cmp: Comparison) -> list[str]:
    """Δ_RMS of every model on every sample, and how often each model fits best."""
    ds, have = cmp.dataset, _fitted(cmp)
    wins = {m: 0 for m in have}
    body = []
    for s in ds.sample_ids:
        w = cmp.winner(s)
        wins[w] += 1
        body.append([f"{ds.names.get(s, '')} ({s})", *[cmp.delta(m, s) for m in have], MODEL_LABELS[w]])
    return ["## All samples — Δ_RMS", "", "Wins: " + ", ".join(f"{MODEL_LABELS[m]} {n}" for m, n in wins.items()), "",
            _table(["Sample"] + [MODEL_LABELS[m] for m in have] + ["best"], body), ""]


def report(cmp: Comparison) -> str:
    """The Markdown report: the set-up, Tables 3.2–3.4 beside the thesis's, the other samples."""
    parts = _setup(cmp) + _table_3_2(cmp)
    if all(m in cmp.results for m in ("absorptive-exponential", "rh-exponential", "absorptive-gaussian", "rh-gaussian")):
        parts += _table_3_3(cmp) + _table_3_4(cmp)
    parts += _extra_samples(cmp) + _all_samples(cmp)
    notes = sorted({n for r in cmp.results.values() for n in r.notes})
    if notes:
        parts += ["## Notes from the fits", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(parts)


def write_outputs(cmp: Comparison) -> dict[str, Path]:
    out = Path(cmp.config.out)
    files = {"csv": write_csv(out / "curet_fits.csv", rows(cmp), cell=csv_cell, line_end="\r\n"),
             "report": write_text(out / "report.md", report(cmp))}
    for s in cmp.config.figure_samples:
        if s in cmp.dataset.sample_ids:
            files[f"fig_{s}"] = figure_prediction(cmp, s, out / f"prediction_sample_{s}.png")
    samples = [s for s in cmp.config.sphere_samples if s in cmp.dataset.sample_ids]
    if samples:
        files["spheres"] = figure_spheres(cmp, samples, out / "spheres.png")
    return files
