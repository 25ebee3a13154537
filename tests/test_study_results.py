"""The age study's typed results: rows looked up by key, CSV cells blank where a value does not
apply, one frozen Study built by the analysis, and a report that renders it without computing."""
import dataclasses

import pytest
import torch

from study_curves import CHANNELS, REGIONS, planted_curves
from torchskin.faces import FaceCurves
from torchskin.io import csv_cell, csv_text
from torchskin.studies.age import check_config, classification, statistics
from torchskin.studies.age import report_classification, report_sections
from torchskin.studies.age.pipeline import analyze
from torchskin.studies.age.recovery import RecoveryCheck, RecoveryRow
from torchskin.studies.age.report import RECOVERY_COLUMNS, report
from torchskin.studies.age.results import (Classification, ClassificationRow, CorrelationRow, Correlations,
                                           HonestFeatures)


def test_correlations_are_looked_up_by_key_and_write_the_csv_columns():
    rows = Correlations([CorrelationRow("m", "slope", "R", "all", "all", 8, 0.5, 0.01),
                         CorrelationRow("m", "slope", "R", "gender", "M", 4, float("nan"), float("nan")),
                         CorrelationRow("m", "slope", "R", "gender", "F", 4, -0.25, 0.5)])
    assert rows.get("m", "slope", "R").n == 8 and rows.get("m", "slope", "G") is None
    assert rows.get("m", "slope", "R", "gender", "F").r == -0.25
    assert rows.values("gender") == ["F", "M"] and len(rows) == 3
    assert csv_text(rows.records(), statistics.COLUMNS, cell=csv_cell) == (
        "model,parameter,channel,category,value,n,r,p\n"
        "m,slope,R,all,all,8,0.5,0.01\nm,slope,R,gender,M,4,nan,nan\nm,slope,R,gender,F,4,-0.25,0.5\n")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rows.get("m", "slope", "R").r = 0.0


def test_classification_rows_leave_what_does_not_apply_blank_in_the_csv():
    rows = Classification([
        ClassificationRow("thesis", "mean", "m", "slope:R", "accuracy", 0.75, 0.5),
        ClassificationRow("honest", "20v30", "m", "slope:R@forehead", "balanced_accuracy", 0.6, 0.5, 0.05,
                          ("beta: no finite fit stderr", "absorption: no finite fit stderr")),
        ClassificationRow("honest", "20v30", "m", "slope:R@forehead", "accuracy", 0.7, 0.6, None, ())],
        {"m": HonestFeatures(("slope",), ("beta: no finite fit stderr",))})
    assert rows.thesis("m", "slope:R").value == 0.75 and rows.thesis("m", "slope:G") is None
    assert rows.honest("m", "20v30", "accuracy").baseline == 0.6 and rows.honest("m", "20v50", "accuracy") is None
    assert [r.metric for r in rows.select("honest")] == ["balanced_accuracy", "accuracy"]
    assert rows.select("honest", metric="accuracy") == [rows.rows[2]] and rows.features["m"].chosen == ("slope",)
    assert csv_text(rows.records(), classification.COLUMNS, cell=csv_cell).splitlines()[1:] == [
        "thesis,mean,m,slope:R,accuracy,0.75,0.5,,",
        "honest,20v30,m,slope:R@forehead,balanced_accuracy,0.6,0.5,0.05,beta: no finite fit stderr; "
        "absorption: no finite fit stderr",
        "honest,20v30,m,slope:R@forehead,accuracy,0.7,0.6,,"]


def test_recovery_rows_leave_the_verdict_blank_where_not_identifiable():
    nan = float("nan")
    rows = (RecoveryRow("slope", 12, 0.02, 0.01, 0.005, 0.1, True, 0.6, 0.95, 0.9, 0.7, 0.05, "relative", True),
            RecoveryRow("beta", 12, 0.1, 0.05, 0.2, 0.1, False, 0.25, 1.0, nan, nan, 0.05, "absolute", None))
    assert csv_text(RecoveryCheck("m", rows, None).records(), RECOVERY_COLUMNS, cell=csv_cell).splitlines() == [
        ",".join(RECOVERY_COLUMNS), "slope,12,0.02,0.01,0.005,0.1,True,0.6,0.95,0.9,0.7,0.05,relative,True",
        "beta,12,0.1,0.05,0.2,0.1,False,0.25,1,nan,nan,0.05,absolute,"]


@pytest.fixture(scope="module")
def study():
    data, names, ages, cov, truth = planted_curves(subjects=8, noise=0.001, seed=3)
    S, K = len(names), data.num_angles
    curves = FaceCurves(data, names, torch.as_tensor(ages), cov, REGIONS, CHANNELS,
                        counts=torch.full((S, len(REGIONS), K), 50), stderr=torch.zeros(data.radiance.shape),
                        usable=torch.ones(S, len(REGIONS), dtype=torch.bool))
    cfg = check_config({"models": ["absorptive-exponential", "jensen"],
                        "classification": {"permutations": 19, "repeats": 1, "pairs": [[20, 30]]},
                        "recovery": {"model": "absorptive-exponential"}})
    return analyze(curves, cfg, truth)


def test_the_analysis_builds_one_frozen_study_of_typed_results(study):
    assert isinstance(study.correlations, Correlations) and isinstance(study.classification, Classification)
    assert study.recovery.model == "absorptive-exponential"
    assert [r.parameter for r in study.recovery.rows] == ["slope", "beta", "absorption"]
    assert set(study.recovery.planted_r.channels) == set(CHANNELS) and study.recovery.planted_r.parameter == "slope"
    assert set(study.identifiability) == {"absorptive-exponential", "jensen"}
    assert set(study.classification.features) == {"absorptive-exponential", "jensen"}
    assert study.classification.features["jensen"] == HonestFeatures((), ())
    assert {"fits", "statistics", "classification"} <= set(study.seconds)
    assert study.origin.skipped == () and study.origin.dataset is None
    assert study.settings["absorptive-exponential"][1] == {"n": 1.37}
    with pytest.raises(dataclasses.FrozenInstanceError):
        study.origin = None


def test_the_report_renders_the_study_without_computing(study, monkeypatch):
    """Every r, feature choice and identifiability verdict the report prints comes from the study."""
    def computed(*args, **kwargs):
        raise AssertionError("the report computed a result")

    monkeypatch.setattr(statistics, "pearson", computed)
    monkeypatch.setattr(classification, "honest_features", computed)
    for module in (report_classification, report_sections):
        for name in ("honest_features", "identifiability", "planted_r"):
            monkeypatch.setattr(module, name, computed, raising=False)
    text = report(study)
    assert "Slope–age correlation planted (truth) and recovered (fit)" in text
    assert "averaging each subject's regions and channels first" in text
    assert "- New Exp: slope" in text and "- Jensen: none (not classified): none of the classification" in text
