"""torchskin.studies.age on curves rendered straight from a model (no images): fits, statistics, classification."""
import math

import numpy as np
import pytest
import torch
from scipy import stats

from study_curves import CHANNELS, REGIONS, planted_curves
from torchskin.measurements import Measurements
from torchskin.faces import age_group
from torchskin.models import study_policy
from torchskin.correlation import pearson
from torchskin.studies.age import (classification, fit_cohort, identifiability, p_from_r, recovery, check_config,
                                   study_settings)
from torchskin.studies.age import statistics as st
from torchskin.studies.age.fits import CohortFits


@pytest.fixture(scope="module")
def small():
    data, names, ages, cov, truth = planted_curves(subjects=8, noise=0.001, seed=3)
    fits = fit_cohort(data, names, REGIONS, CHANNELS, models=("rh-exponential", "absorptive-exponential", "oren-nayar",
                                                               "jensen", "lambertian"))
    return data, names, ages, cov, truth, fits


def test_fit_cohort_shapes_records_and_nesting(small):
    data, names, ages, cov, truth, fits = small
    assert fits.models == ("rh-exponential", "absorptive-exponential", "oren-nayar", "jensen", "lambertian")
    for res in fits.results.values():
        assert tuple(res.batch_shape) == (8, 4, 3)
        assert res.normalization == "scale"
    recs = fits.records()
    assert len(recs) == 8 * 4 * 3 * 5
    assert list(recs[0])[:6] == ["subject", "region", "channel", "model", "delta_rms", "status"]
    assert {"slope", "slope_stderr", "absorption", "absorption_stderr", "roughness_stderr"} <= set(recs[0])
    lam = [r for r in recs if r["model"] == "lambertian"][0]
    assert lam["slope"] == "" and lam["albedo_stderr"] != ""
    # the absorptive model contains R–H (a = 0) and starts from its optimum: never worse
    assert torch.all(fits.results["absorptive-exponential"].sse <= fits.results["rh-exponential"].sse * (1 + 1e-6) + 1e-12)
    # s = s' and the study's ranges (conventions: Faces and age); n held at the model's study value, which the curves were rendered with
    ae = fits.results["absorptive-exponential"]
    assert torch.equal(ae.params["slope"], ae.params["sub_slope"])
    assert float(ae.params["slope"].max()) <= 2.0 and torch.all(ae.params["n"] == 1.37)
    assert fits.fitted_parameters("jensen") == ("eta",)          # σ_s, σ_a only scale: held, and said so
    assert any("sigma_s" in n for n in fits.results["jensen"].notes)


def test_fit_cohort_two_stage_matches_direct_fit():
    data, names, ages, cov, truth = planted_curves(subjects=3, noise=0.002, seed=5)
    # per-curve angles (as a face's bin means are): the grid runs on shared angles, LM on the real ones
    jitter = torch.linspace(-0.004, 0.004, 3 * 4, dtype=torch.float64).reshape(3, 4, 1, 1)
    th = data.theta_i + jitter
    own = Measurements(th, th, data.phi_s, data.radiance)
    assert not own.shared_angles
    two = fit_cohort(own, names, REGIONS, CHANNELS, models=("rh-exponential",))
    from torchskin.fitting import fit

    direct = fit("rh-exponential", own, normalization="scale", bounds={"slope": (0.01, 4.0), "beta": (0.01, 1.0)},
                 fixed={"n": 1.37})
    assert torch.all(two.results["rh-exponential"].sse <= direct.sse * (1 + 1e-4) + 1e-12)


def test_fit_cohort_errors(small):
    data, names, *_ = small
    with pytest.raises(ValueError, match="batch shape"):
        fit_cohort(data, names[:3], REGIONS, CHANNELS, models=("lambertian",))
    with pytest.raises(KeyError, match="unknown model"):
        fit_cohort(data, names, REGIONS, CHANNELS, models=("beckmann-specular-x",))
    with pytest.raises(TypeError, match="Measurements"):
        fit_cohort(data.radiance, names, REGIONS, CHANNELS)


def test_recovery_identifiable_and_not(small):
    *_, truth, fits = small
    rows = {r.parameter: r for r in recovery(fits, truth, "absorptive-exponential")}
    assert rows["slope"].identifiable and rows["slope"].passed
    assert rows["slope"].median_relative_error <= 0.05
    for p in ("beta", "absorption"):
        assert rows[p].identifiable and rows[p].median_absolute_error <= 0.05
    # noisy curves: the fit's own errors say β and a are not identified, and the check says so
    data, names, ages, cov, truth2 = planted_curves(subjects=4, noise=0.05, seed=1)
    noisy = fit_cohort(data, names, REGIONS, CHANNELS, models=("absorptive-exponential",))
    rows = {r.parameter: r for r in recovery(noisy, truth2, "absorptive-exponential")}
    print({p: (r.median_stderr, r.spread) for p, r in rows.items()})
    assert rows["absorption"].identifiable is False and rows["absorption"].passed is None
    assert rows["absorption"].median_stderr >= rows["absorption"].spread
    # the one rule: recovery's verdict is identifiability's, which chooses the features
    ident = identifiability(noisy, "absorptive-exponential")
    assert all(rows[p].identifiable == ident[p]["identifiable"] for p in rows)
    with pytest.raises(KeyError, match="no parameter"):
        recovery(fits, truth, "rh-exponential", ("absorption",))
    with pytest.raises(ValueError, match="no rows match"):
        recovery(fits, [{"subject": "x", "region": "forehead", "channel": "R", "slope": 1}], "rh-exponential", ("slope",))


def test_pearson_matches_scipy_and_handles_degenerate():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=40), rng.normal(size=40)
    y[3] = np.nan
    r, p = pearson(x, y)
    ok = np.isfinite(y)
    ref = stats.pearsonr(x[ok], y[ok])
    assert r == pytest.approx(ref[0]) and p == pytest.approx(ref[1])
    assert all(math.isnan(v) for v in pearson([1, 2, 3], [5, 5, 5]))
    assert all(math.isnan(v) for v in pearson([1, 2], [1, 2]))
    with pytest.raises(ValueError, match="same size"):
        pearson([1, 2, 3], [1, 2])
    # the thesis's p read off r agrees with scipy's p on the same data
    assert p_from_r(ref[0], int(ok.sum())) == pytest.approx(ref[1], rel=1e-6)


def test_correlations_rows_and_categories(small):
    data, names, ages, cov, truth, fits = small
    rows = st.correlations(fits, ages, cov)
    assert list(rows.records()[0]) == list(st.COLUMNS)
    values = {(r.category, r.value) for r in rows}
    assert {("all", "all"), ("gender", "M"), ("gender", "F"), ("section", "cheeks"), ("section", "nose"),
            ("skin_type", "2"), ("cosmetics", "yes")} <= values
    one = rows.get("rh-exponential", "slope", "G")
    v = fits.values("rh-exponential", "slope")[:, :, 1]
    ref = stats.pearsonr(np.repeat(ages, 4), v.reshape(-1))
    assert one.n == 32 and one.r == pytest.approx(ref[0]) and one.p == pytest.approx(ref[1])
    cheeks = rows.get("rh-exponential", "slope", "G", "section", "cheeks")
    assert cheeks.n == 16
    men = rows.get("rh-exponential", "slope", "G", "gender", "M")
    assert men.n == 4 * sum(g == "M" for g in cov["gender"])
    # only the parameters a fit determined: no rows for the held σ_s of Jensen
    assert not [r for r in rows if r.model == "jensen" and r.parameter == "sigma_s"]
    # per subject (regions and channels averaged): the roughness of every model that fits one
    mean = np.nanmean(fits.values("rh-exponential", "slope"), axis=(1, 2))
    subject = rows.subjects["rh-exponential"]
    assert subject.n == 8 and subject.r == pytest.approx(stats.pearsonr(ages, mean)[0])
    assert set(rows.subjects) <= {"rh-exponential", "absorptive-exponential", "oren-nayar"}
    with pytest.raises(ValueError, match="ages"):
        st.correlations(fits, ages[:3], cov)
    with pytest.raises(ValueError, match="categories"):
        st.correlations(fits, ages, cov, categories=("weather",))
    assert not len(st.correlations(fits, ages, {}, ("gender",)))      # no covariate: no rows


def test_age_groups():
    assert age_group([19, 29.5, 30, 39, 40, 49.9, 50, 80]).tolist() == [20, 20, 30, 30, 40, 40, 50, 50]
    with pytest.raises(ValueError, match="finite"):
        age_group([20, float("nan")])


def test_study_settings_read_the_model():
    """The study's ranges and held values are the model's own (conventions: Faces and age), updated by what is passed."""
    for name in ("absorptive-gaussian", "rh-exponential", "oren-nayar", "jensen", "lambertian"):
        policy = study_policy(name)
        bounds, fixed = study_settings(name)
        assert bounds == {k: v for k, v in policy.bounds.items() if k not in fixed}
        assert fixed == dict(policy.fixed)
    assert study_settings("rh-gaussian")[0]["slope"] == (0.01, 4.0)
    assert study_settings("absorptive-gaussian")[0]["slope"] == (0.01, 2.0)
    # an explicit fixed replaces the model's (n free), and a held parameter leaves the ranges
    bounds, fixed = study_settings("absorptive-exponential", {"slope": (0.1, 1.0)}, {})
    assert fixed == {} and bounds["slope"] == (0.1, 1.0) and bounds["absorption"] == (0.0, 1.0)
    bounds, fixed = study_settings("absorptive-exponential", fixed={"absorption": 0.0, "eta": 1.3})
    assert fixed == {"absorption": 0.0} and "absorption" not in bounds


def _fake_fits(X_subject, ages, seed=0):
    """CohortFits whose 'slope' is a given per-subject value plus small per-region noise."""
    from types import SimpleNamespace

    S = len(ages)
    rng = np.random.default_rng(seed)
    v = torch.as_tensor(X_subject[:, None, None] + rng.normal(0, 0.01, (S, 4, 3)))
    res = SimpleNamespace(params={"slope": v, "beta": torch.full((S, 4, 3), 0.5)}, free=("slope", "beta"),
                          status=np.full((S, 4, 3), "ok"))
    return CohortFits({"rh-exponential": res}, tuple(f"s{i}" for i in range(S)), REGIONS, CHANNELS)


def test_feature_set_drops_constant_and_failed():
    ages = np.array([22.0, 25, 31, 44, 52, 60])
    fits = _fake_fits(np.arange(6.0), ages)
    fs = classification.feature_set(fits, "rh-exponential", ("slope", "beta"), ages=ages)
    assert fs.names == ("slope:R", "slope:G", "slope:B")       # β is the same everywhere: no information
    assert fs.X.shape == (24, 3) and fs.groups.tolist() == np.repeat(np.arange(6), 4).tolist()
    fits.results["rh-exponential"].status[2, 1, 0] = "interrupted"
    fs = classification.feature_set(fits, "rh-exponential", ("slope",), regions=("forehead", "nose"), ages=ages)
    assert fs.X.shape == (12, 3) and fs.label == "slope:R,slope:G,slope:B@forehead,nose"
    fs = classification.feature_set(fits, "rh-exponential", ("slope",), ages=ages)
    assert fs.X.shape == (23, 3)
    with pytest.raises(ValueError, match="regions"):
        classification.feature_set(fits, "rh-exponential", ages=ages, regions=("chin",))
    with pytest.raises(ValueError, match="ages"):
        classification.feature_set(fits, "rh-exponential")


@pytest.mark.slow
def test_permutations_shuffle_between_subjects():
    """A separable effect gives the smallest possible p; the null it is tested against comes from
    labels shuffled between subjects (sklearn's within-group shuffle would leave them unchanged)."""
    ages = np.array([22.0] * 10 + [55.0] * 6)
    fits = _fake_fits(np.r_[np.zeros(10), np.ones(6)], ages)
    fs = classification.feature_set(fits, "rh-exponential", ages=ages)
    res = classification.honest_classification(fs, (20, 50), folds=5, permutations=49, stop_after=None)
    assert res["balanced_accuracy"].mean() == 1.0 and res["p_permutation"] == pytest.approx(0.02)
    assert res["null"].mean() < 0.75 and res["folds"] == 5 and res["subjects"] == [10, 6]
    assert np.allclose(res["baseline_balanced_accuracy"], 0.5)
    assert res["baseline_accuracy"].mean() == pytest.approx(10 / 16, abs=0.05)
    # too few subjects in a class: no task
    assert classification.honest_classification(fs, (20, 30)) is None
    # sequential stopping on a feature without information: stops early with a large p
    flat = _fake_fits(np.zeros(16), ages, seed=1)
    fs = classification.feature_set(flat, "rh-exponential", ages=ages)
    res = classification.honest_classification(fs, (20, 50), permutations=199, stop_after=5)
    assert res["p_permutation"] > 0.2 and len(res["null"]) < 199


def test_thesis_protocol_and_regression_rows():
    ages = np.array([22.0] * 10 + [33.0] * 6 + [55.0] * 6)
    fits = _fake_fits(np.r_[np.zeros(10), np.full(6, 0.5), np.ones(6)], ages)
    fs = classification.feature_set(fits, "rh-exponential", ("slope",), channels=("R",), ages=ages)
    rows = classification.thesis_protocol(fs, pairs=((20, 30), (20, 50)), repeats=3)
    assert [r["task"] for r in rows] == ["20v30", "20v50", "mean"]
    assert all(r["value"] == 1.0 for r in rows)
    assert rows[-1]["baseline"] < 1.0 and set(rows[0]) == {"protocol", "task", "metric", "value", "baseline",
                                                           "p_permutation"}
    reg = {r["metric"]: r for r in classification.age_regression(fs)}
    assert set(reg) == {"mae_svr", "mae_ridge"}
    assert reg["mae_ridge"]["value"] < reg["mae_ridge"]["baseline"]


def test_check_config_validation():
    cfg = check_config({"classification": {"permutations": 19}, "cohort": {"size": 40}, "models": ["lambertian"]})
    assert cfg["classification"]["permutations"] == 19 and cfg["classification"]["folds"] == 5
    assert cfg["cohort"].size == 40 and cfg["cohort"].subjects == 48 and cfg["models"] == ["lambertian"]
    with pytest.raises(ValueError, match="unknown section 'fitting'; did you mean 'fit'"):
        check_config({"fitting": {}}, source="x.yaml")
    with pytest.raises(ValueError, match="classification: unknown key 'perms'; did you mean 'permutations'"):
        check_config({"classification": {"perms": 3}})
    with pytest.raises(ValueError, match="models"):
        check_config({"models": []})
    for raw, message in ((({"cohort": {"subjets": 4}}), "did you mean 'subjects'"),
                         ({"models": ["nosuch"]}, "unknown model 'nosuch'; the registry has lambertian"),
                         ({"fit": {"method": "fast"}}, "fit.method: unknown 'fast'"),
                         ({"classification": {"folds": 1}}, "folds: expected a value ≥ 2, got 1"),
                         ({"classification": {"permutations": 5}}, "permutations: expected a value ≥ 19"),
                         ({"cohort": {"subjects": 1}}, "subjects: expected a value ≥ 2"),
                         ({"cohort": {"seed": 0.5}}, "cohort.seed: expected int, got 0.5"),
                         ({"cohort": {"size": 100000}}, "GiB to render"),
                         ({"curves": {"bin_width_deg": "2"}}, "expected float")):
        with pytest.raises(ValueError, match=message):
            check_config(raw)


def test_parameter_age_panels_say_the_held_value_and_fit_the_figure(tmp_path, monkeypatch):
    import types

    import numpy as np

    from torchskin.figures import age as age_figures

    ages = np.array([20.0, 31.0, 45.0, 60.0])
    values = {"roughness": np.zeros((4, 4, 3)), "albedo": np.random.default_rng(0).random((4, 4, 3))}
    fits = types.SimpleNamespace(channels=("R", "G", "B"), regions=("a", "b", "c", "d"),
                                 fitted_parameters=lambda model: tuple(values), values=lambda model, p: values[p])
    figures = []
    monkeypatch.setattr(age_figures, "save_figure", lambda fig, path, **kw: figures.append(fig) or path)
    age_figures.parameter_age(fits, ages, "oren-nayar", tmp_path / "p.png")
    fig = figures[0]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    width = fig.bbox.width
    titles = [ax.title for ax in fig.axes]
    print([t.get_text() for t in titles])
    assert [t.get_text() for t in titles[:3]] == [f"roughness [{c}]: 0 in every fit" for c in "RGB"]
    assert all(t.get_text().startswith("albedo") and "r = " in t.get_text() for t in titles[3:])
    overflow = max(t.get_window_extent(renderer).x1 for t in titles) - width
    print(f"rightmost title edge - figure width: {overflow:.1f} px")
    assert overflow <= 0


def test_the_best_fit_is_named_among_the_models_that_fitted_a_curve():
    from types import SimpleNamespace

    from torchskin.models import MODEL_LABELS
    from torchskin.studies.age.report_classification import fit_conclusions

    def result(delta, status):
        shape = (2, len(REGIONS), len(CHANNELS))
        return SimpleNamespace(delta_rms=torch.full(shape, delta, dtype=torch.float64), status=np.full(shape, status),
                               free=("slope",), at_bound={"slope": torch.zeros(shape, dtype=torch.bool)})

    fits = CohortFits({"oren-nayar": result(0.1, "interrupted"), "rh-exponential": result(0.2, "ok"),
                       "jensen": result(0.3, "ok")}, ("a", "b"), REGIONS, CHANNELS)
    assert math.isnan(fits.median_delta_rms()["oren-nayar"])
    line = fit_conclusions(SimpleNamespace(fits=fits))[0]
    assert MODEL_LABELS["rh-exponential"] in line and "0.200" in line, line
    none = CohortFits({"oren-nayar": result(0.1, "interrupted")}, ("a", "b"), REGIONS, CHANNELS)
    assert fit_conclusions(SimpleNamespace(fits=none)) == [
        "- **Fit quality.** No model fitted any curve with status ok; the fit-quality table says why."]
