"""Profile-likelihood intervals: calibrated where the Gauss–Newton standard errors are not."""
import math

import pytest
import torch

from torchskin.fitting import fit
from torchskin.measurements import Measurements
from torchskin.fitting.profile import Interval, profile_intervals, student_quantile
from torchskin.models import build_model
from torchskin.studies.age import study_settings

MODEL = "absorptive-exponential"


def _curves(n: int, seed: int = 0, noise: float = 0.01):
    """``n`` curves of the absorptive model at face-like parameters (35 bins, 1–69°, flash beside the
    camera), with Gaussian noise of ``noise`` of the curve's mean."""
    g = torch.Generator().manual_seed(seed)
    truth = {"slope": 0.2 + 0.2 * torch.rand(n, generator=g, dtype=torch.float64),
             "beta": 0.4 + 0.5 * torch.rand(n, generator=g, dtype=torch.float64),
             "absorption": 0.1 + 0.5 * torch.rand(n, generator=g, dtype=torch.float64)}
    th = torch.deg2rad(torch.arange(1.0, 70.0, 2.0, dtype=torch.float64))
    model = build_model(MODEL, batch_shape=(n,), dtype=torch.float64, n=1.37, **truth)
    y = model(th, th, torch.full_like(th, math.pi)).detach()
    y = y + noise * y.mean(-1, keepdim=True) * torch.randn(y.shape, generator=g, dtype=torch.float64)
    return Measurements(th, th, torch.full_like(th, math.pi), y), truth


@pytest.fixture(scope="module")
def fitted():
    data, truth = _curves(160)
    bounds, fixed = study_settings(MODEL)
    res = fit(MODEL, data, normalization="scale", bounds=bounds, fixed=fixed)
    return data, truth, bounds, fixed, res


def test_intervals_hold_the_planted_values_where_the_stderr_does_not(fitted):
    data, truth, bounds, fixed, res = fitted
    intervals = profile_intervals(MODEL, data, res, fixed=fixed)
    ok = torch.as_tensor(res.status == "ok")
    held, wald = {}, {}
    for p, iv in intervals.items():
        assert iv.level == 0.95 and bool((iv.lower <= res.params[p]).all() & (res.params[p] <= iv.upper).all())
        assert bool((iv.lower >= bounds[p][0]).all() & (iv.upper <= bounds[p][1]).all())
        held[p] = float(iv.contains(truth[p])[ok].double().mean())
        wald[p] = float(((res.params[p] - truth[p]).abs() <= 1.96 * res.stderr[p])[ok].double().mean())
    print("profile coverage", held, "±1.96 stderr coverage", wald)
    for p in intervals:
        assert held[p] >= 0.85
    # the curvature alone understates the error of the parameters with bent valleys
    assert min(wald.values()) < min(held.values()) - 0.1


def test_an_end_on_a_bound_stays_there(fitted):
    data, truth, bounds, fixed, res = fitted
    intervals = profile_intervals(MODEL, data, res, fixed=fixed, parameters=("absorption",),
                                  iterations=1, scan=0)
    lo = bounds["absorption"][0]
    on = res.params["absorption"] <= lo + 1e-9
    print("curves fitted on absorption's lower bound:", int(on.sum()))
    assert list(intervals) == ["absorption"]
    assert bool((intervals["absorption"].lower[on] == lo).all())


def test_student_quantile():
    q = student_quantile(0.95, torch.tensor([1.0, 30.0, 1e6]))
    assert q.tolist() == pytest.approx([12.706, 2.042, 1.960], abs=1e-3)


def test_interval_contains():
    iv = Interval(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 2.0]), 0.95)
    assert iv.contains(torch.tensor([0.5, 2.5])).tolist() == [True, False]


@pytest.mark.parametrize("kwargs, match", [({"level": 1.0}, "level"), ({"iterations": 0}, "iterations"),
                                           ({"scan": 1}, "scan"), ({"parameters": ("n",)}, "parameters")])
def test_bad_arguments(fitted, kwargs, match):
    data, _, bounds, fixed, res = fitted
    with pytest.raises(ValueError, match=match):
        profile_intervals(MODEL, data, res, fixed=fixed, **kwargs)


def test_the_fit_keeps_its_ranges(fitted):
    _, _, bounds, _, res = fitted
    assert res.bounds == {p: tuple(bounds[p]) for p in res.free}


def test_data_of_another_batch_is_refused(fitted):
    data, _, bounds, fixed, res = fitted
    other, _ = _curves(3)
    with pytest.raises(ValueError, match="data: batch shape"):
        profile_intervals(MODEL, other, res, fixed=fixed)
