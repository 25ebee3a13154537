"""``age_study``: the whole study from a dataset folder (or a freshly generated synthetic cohort)
to its report, every stage timed under one progress bar."""
from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ...errors import DatasetError
from ...faces import FaceCurves, FaceDataset, extract_curves, load_dataset, synthetic_cohort
from ...io import staged_output, write_text
from .pipeline import StageTimer, analyze, config_text
from .report import write_outputs
from .schema import check_config
from .study import Study, Timings, figure_subject

# what every study writes: a folder whose manifest lists them is a previous output, replaced without ``overwrite``
OWNED = ("report.md", "config.yaml")


def _face(dataset: FaceDataset, curves: FaceCurves, subject: int) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(flash image (H, W, 3), region labels (H, W), subject id) of one subject, for the regions figure."""
    sid = curves.subjects[subject]
    if sid not in curves.face_regions:
        return None
    flash = dataset.load(sid).images["flash_cross"].detach().cpu().double().numpy()
    image = flash[0] if flash.shape[0] == 1 else np.moveaxis(flash[:3], 0, -1)
    return image, curves.face_regions[sid].labels.cpu().numpy(), sid


def _check_data(data: Path) -> Path:
    """``data`` when it is a capture dataset folder; else a one-line error naming it, and the folder
    below it that holds a dataset when there is one (``--data`` one level too high)."""
    if not data.is_dir():
        raise FileNotFoundError(f"data: no such folder {data}")
    if not (data / "subjects.csv").is_file():
        below = sorted(p for p in data.iterdir() if (p / "subjects.csv").is_file()) if data.is_dir() else []
        hint = f"; did you mean {below[0]}?" if below else ""
        raise DatasetError(f"data: {data} holds no subjects.csv (not a capture dataset folder){hint}")
    return data


def kept_cohort(cfg: dict, out) -> Path:
    """Where a study writing to ``out`` keeps the synthetic cohort it renders until the study
    finishes (beside ``out``, one folder per cohort settings): a study interrupted after the
    cohort was rendered leaves it there, and the next run with the same settings reuses it."""
    out = Path(out)
    digest = hashlib.sha1(json.dumps(asdict(cfg["cohort"]), sort_keys=True, default=str).encode()).hexdigest()[:12]
    return out.parent / f".{out.name}.cohort-{digest}"


def _link_or_copy(source: str, target: str) -> None:
    """A hard link (no frame is copied), or a copy where the file system has no hard links."""
    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)


def _complete(cohort: Path) -> bool:
    return (cohort / "dataset.yaml").is_file() and (cohort / "truth.csv").is_file()


def _cohort(cfg: dict, previous: Path, staging: Path, kept: Path) -> Path:
    """The synthetic cohort, linked into the new output: the previous output's when it was rendered
    with the same settings, else the one ``kept`` (:func:`kept_cohort`) holds, else rendered there first."""
    import yaml

    old = previous / "cohort"
    try:
        same = yaml.safe_load((previous / "config.yaml").read_text())["cohort"] == asdict(cfg["cohort"])
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        same = False
    if not (same and _complete(old)):
        old = kept
        if not _complete(old):
            synthetic_cohort(old, cfg["cohort"], progress=False)
    shutil.copytree(old, staging / "cohort", copy_function=_link_or_copy)
    return staging / "cohort"


def age_study(config: dict | None = None, data=None, out="out/age_study", *, progress: bool = False,
              overwrite: bool = False) -> tuple[Study, dict[str, Path]]:
    """Run the age study and write its outputs into ``out``.

    Args:
        config: as :func:`~torchskin.studies.age.schema.check_config` returns (default: its defaults).
        data: a capture dataset folder; None generates the synthetic cohort (``config["cohort"]``
            options) into ``out/cohort`` first, and checks the fits against its ``truth.csv``. The
            cohort is reused from the previous output when its settings are the same; until the
            study finishes it is kept beside ``out`` (:func:`kept_cohort`), so an interrupted
            study's cohort is reused by the next run as well.
        progress: one progress bar over the stages, weighted by their cost.
        overwrite: write into ``out`` even when it is not a previous study's output, keeping every file
            no manifest lists (:func:`~torchskin.io.staged_output`).

    The outputs are written into a fresh folder beside ``out``, put in place when the study
    finishes (:func:`~torchskin.io.staged_output`): an interrupted or failed study leaves the
    previous output as it was, and nothing new but a rendered cohort. A previous study's output
    (its manifest lists :data:`OWNED`) is replaced, keeping the files the manifest does not list;
    a folder holding anything else is refused unless ``overwrite``. Subjects that cannot be used
    (bad files, no face found, too few pixels in a region, curves without signal) are skipped and
    listed in the report; the study goes on without them.

    Returns:
        the :class:`~torchskin.studies.age.study.Study` and ``{output name: path}`` (paths in ``out``).
    """
    cfg = config if config is not None else check_config()
    if data is not None:
        data = _check_data(Path(data))
    final = Path(out)
    timer = StageTimer(progress=progress)
    kept = kept_cohort(cfg, final) if data is None else None
    try:
        with staged_output(final, owned=OWNED, overwrite=overwrite, command="torchskin age-study") as staging:
            with timer("cohort"):
                if data is None:
                    data = _cohort(cfg, final, staging, kept)
            source = str(data)
            if source.startswith(str(staging)):  # the report names where the cohort will be
                source = str(final) + source[len(str(staging)):]
            study = _run(cfg, Path(data), source, timer)
            with timer("report"):
                write_text(staging / "config.yaml", config_text(cfg))
                files = write_outputs(study, staging)
    except KeyboardInterrupt as exc:
        if kept is not None and _complete(kept):
            exc.add_note(f"the rendered cohort is kept in {kept}; the next run with the same cohort "
                         "settings and --out reuses it")
        raise
    finally:
        timer.close()
    if kept is not None:
        # the finished output holds the cohort now: the kept ones (any settings) are spent
        for spare in final.parent.glob(f".{glob.escape(final.name)}.cohort-*"):
            shutil.rmtree(spare, ignore_errors=True)
    files = {name: final / p.relative_to(staging) for name, p in files.items()}
    # the study the report was written from, its times now with the report's own
    return dataclasses.replace(study, timings=Timings(dict(timer.seconds), dict(timer.cpu_seconds))), files


def _run(cfg: dict, data: Path, source: str, timer: StageTimer) -> Study:
    """Load ``data``, extract curves and analyze them (every stage timed); ``source``: the folder the
    report names."""
    with timer("load"):
        dataset = load_dataset(data, on_error="skip")
    with timer("curves"):
        curves = extract_curves(dataset, cfg["curves"], progress=False)
    truth = data / "truth.csv"
    face = _face(dataset, curves, figure_subject(cfg, curves.subjects))
    return analyze(curves, cfg, truth if truth.is_file() else None, timer=timer, dataset=dataset, source=source,
                   face=face)
