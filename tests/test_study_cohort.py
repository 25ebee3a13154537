"""The study on rendered synthetic cohorts (torchskin.faces.synthetic_cohort, tiny images): the planted
effect is found, a null cohort shows none, the planted parameters are recovered, and the command
writes its report. Both cohorts are the same subjects and faces (seed 1); only the effect differs."""
import csv
import shutil

import numpy as np
import pytest

from torchskin import cli
from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.correlation import pearson
from torchskin.studies.age import classification, fit_cohort, read_truth, statistics, check_config
from torchskin.studies.age.workflow import age_study

pytestmark = pytest.mark.slow  # 48-subject cohort renders

PLANTED = 0.05        # slope per decade


def _cohort(root, age_effect):
    path = synthetic_cohort(root, CohortOptions(subjects=48, size=48, age_effect=age_effect, seed=1), progress=False)
    curves = extract_curves(load_dataset(path), progress=False)
    fits = fit_cohort(curves.measurements, curves.subjects, curves.regions, curves.channels,
                      models=("absorptive-exponential",))
    return curves, fits, read_truth(path / "truth.csv")


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    return _cohort(tmp_path_factory.mktemp("planted"), PLANTED)


@pytest.fixture(scope="module")
def null(tmp_path_factory):
    return _cohort(tmp_path_factory.mktemp("null"), 0.0)


def _twenty_v_fifty(curves, fits):
    fs = classification.feature_set(fits, "absorptive-exponential", ages=curves.ages.numpy())
    return classification.honest_classification(fs, (20, 50), folds=5, permutations=199, stop_after=10, seed=0)


def test_planted_slope_age_correlation_is_recovered(planted):
    """Per subject (regions and channels averaged: the honest unit, as the report gives it) the fitted
    slope's r with age is within 0.1 of the planted one; per curve and channel at these 48-pixel
    images the fit's noise attenuates r a little more (within 0.05 on the default 112-pixel cohort)."""
    curves, fits, truth = planted
    ages = curves.ages.numpy()
    index = {(s, r, c): (i, j, k) for i, s in enumerate(curves.subjects) for j, r in enumerate(curves.regions)
             for k, c in enumerate(curves.channels)}
    planted_slope = np.full(fits.values("absorptive-exponential", "slope").shape, np.nan)
    for row in truth:
        planted_slope[index[(row["subject"], row["region"], row["channel"])]] = float(row["slope"])
    fitted = fits.values("absorptive-exponential", "slope")
    planted_slope[~np.isfinite(fitted)] = np.nan           # the same curves (regions with too few pixels have none)
    r_planted = pearson(ages, np.nanmean(planted_slope, axis=(1, 2)))[0]
    r_fit = pearson(ages, np.nanmean(fitted, axis=(1, 2)))[0]
    assert r_planted > 0.5 and abs(r_fit - r_planted) <= 0.1, (r_planted, r_fit)
    rows = statistics.correlations(fits, ages, curves.covariates, categories=("all",))
    for k, ch in enumerate(curves.channels):
        per_curve = pearson(np.repeat(ages, len(curves.regions)), planted_slope[:, :, k].ravel())[0]
        row = rows.get("absorptive-exponential", "slope", ch)
        assert row.p < 1e-6 and abs(row.r - per_curve) <= 0.15, (ch, per_curve, row.r)


def test_planted_effect_separates_20_from_50(planted):
    res = _twenty_v_fifty(*planted[:2])
    assert res["p_permutation"] < 0.01
    assert res["balanced_accuracy"].mean() > np.quantile(res["null"], 0.99)
    assert res["subjects"][1] >= 5


def test_null_cohort_shows_no_effect(null):
    curves, fits, _ = null
    res = _twenty_v_fifty(curves, fits)
    assert res["p_permutation"] > 0.05
    assert abs(res["balanced_accuracy"].mean() - 0.5) <= 0.1
    rows = statistics.correlations(fits, curves.ages.numpy(), curves.covariates, categories=("all",))
    assert all(abs(rows.get("absorptive-exponential", "slope", c).r) < 0.25 for c in curves.channels)


@pytest.fixture(scope="module")
def command_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("age_study")
    config = out / "study.yaml"
    # half the default sensor noise: on 8 subjects the default noise puts the slope's median error at
    # 4.7–5.1 % (it moves with the fitter's starts), right on the 5 % tolerance; the default
    # 48-subject cohort's numbers come from experiments/bench_age_study.py
    config.write_text("cohort: {subjects: 8, size: 112, seed: 0, read_noise: 1.0e-4, shot_noise: 1.0e-6}\n"
                      "models: [absorptive-exponential, rh-exponential, oren-nayar, jensen, lambertian]\n"
                      "classification: {permutations: 19, repeats: 2, pairs: [[20, 30], [20, 50]]}\n")
    code = cli.main(["age-study", "--config", str(config), "--out", str(out / "run"), "--quiet"])
    return code, out / "run"


def test_command_writes_report_csvs_and_figures(command_run, capsys):
    code, run = command_run
    assert code == 0
    with open(run / "fits.csv") as fh:
        header = next(csv.reader(fh))
        rows = list(csv.DictReader(open(run / "fits.csv")))
    assert header[:6] == ["subject", "region", "channel", "model", "delta_rms", "status"]
    assert {"slope", "slope_stderr", "beta_stderr", "absorption", "roughness", "eta_stderr"} <= set(header)
    assert len(rows) == 8 * 4 * 3 * 5
    assert {r["region"] for r in rows} == {"forehead", "left_cheek", "right_cheek", "nose"}
    assert {r["channel"] for r in rows} == {"R", "G", "B"}
    with open(run / "correlations.csv") as fh:
        assert next(csv.reader(fh)) == list(statistics.COLUMNS)
    corr = list(csv.DictReader(open(run / "correlations.csv")))
    assert {"all", "gender", "section", "skin_type", "cosmetics"} <= {r["category"] for r in corr}
    with open(run / "classification.csv") as fh:
        assert next(csv.reader(fh)) == list(classification.COLUMNS)
    cls = list(csv.DictReader(open(run / "classification.csv")))
    assert {"thesis", "honest"} <= {r["protocol"] for r in cls}
    text = (run / "report.md").read_text()
    assert f"Data: `{run / 'cohort'}`" in text       # where the cohort is, not the staging folder it was made in
    # a model none of whose fitted parameters is a classification parameter says so (Jensen fits only η)
    assert "- Jensen: none (not classified): none of the classification parameters (" in text
    assert "is among its fitted ones (eta)" in text
    for heading in ("Cohort (Table 5.1)", "Fit quality (Fig 5.2)", "Recovery of the planted parameters",
                    "Tables 5.2–5.4", "Tables 5.5–5.8", "The thesis's protocol", "The honest protocol",
                    "What the numbers do and do not support"):
        assert heading in text
    for fig in ("delta_rms_histogram", "subject_fits", "age_histogram", "regions",
                "parameters_age_absorptive-exponential"):
        assert (run / f"{fig}.png").read_bytes()[:4] == b"\x89PNG"
        assert f"{fig}.png" in text
    assert [p.name for p in run.glob(".*")] == [".torchskin-output.json"]   # the manifest; no temporary file


def test_command_recovers_planted_parameters(command_run):
    """Default resolution (112 px): slope within 5 %. Every identifiable parameter's planted values lie
    within the fits' 95 % profile intervals for at least 80 % of the curves (the verdict), where
    ±1.96 Gauss–Newton stderr hold fewer; otherwise no verdict."""
    _, run = command_run
    rec = {r["parameter"]: r for r in csv.DictReader(open(run / "recovery.csv"))}
    print({p: {k: r[k] for k in ("median_absolute_error", "median_stderr", "spread", "error_over_stderr",
                                 "stderr_coverage", "interval_coverage", "error_over_interval", "passed")}
           for p, r in rec.items()})
    assert rec["slope"]["passed"] == "True" and float(rec["slope"]["median_relative_error"]) <= 0.05
    for p in ("slope", "beta", "absorption"):
        stderr, spread, inside = (float(rec[p][k]) for k in ("median_stderr", "spread", "interval_coverage"))
        if rec[p]["identifiable"] == "True":
            assert stderr < spread
            assert rec[p]["passed"] == str(inside >= 0.8)
            assert inside > float(rec[p]["stderr_coverage"])
        else:
            assert rec[p]["passed"] == "" and not stderr < spread
    # the correlation tables carry the verdicts: † not identifiable, ‡ held and failed
    text = (run / "report.md").read_text()
    for p in ("beta", "absorption"):
        mark = {"True": "", "False": " ‡", "": " †"}[rec[p]["passed"]]
        assert f"| New Exp | {p}{mark} |" in text
    assert "it planted an age effect on slope (+0.02 per decade) only" in text


def test_bad_subject_is_skipped_and_reported(command_run, tmp_path):
    _, run = command_run
    data = tmp_path / "cohort"
    shutil.copytree(run / "cohort", data)
    (data / "S002" / "flash_cross.png").write_bytes(b"not a png")
    cfg = check_config({"models": ["rh-exponential", "lambertian"],
                        "classification": {"permutations": 19, "repeats": 1}})
    study, files = age_study(cfg, data, tmp_path / "out")
    assert "S002" not in study.fits.subjects and len(study.fits.subjects) == 7
    assert any(s.startswith("S002") for s in study.origin.skipped)
    text = files["report.md"].read_text()
    assert "Skipped (reported, not fatal)" in text and "S002" in text


def test_command_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("fitting: {method: grid}\n")
    assert cli.main(["age-study", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "unknown section 'fitting'" in capsys.readouterr().err
    assert cli.main(["age-study", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err
