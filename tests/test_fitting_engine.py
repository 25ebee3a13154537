"""One engine for the fit and the layer: the unit box of the search space, one rule for the starts and one
for "at a bound", and the solve to a tolerance that both reach through torchskin.fitting."""
import math

import pytest
import torch

from torchskin.fitting import FitSettings, SearchSpace, fit
from torchskin.measurements import Measurements
from torchskin.models import build_model

from study_curves import noisy_flash_curves


def _space(dtype=torch.float64):
    model = build_model("absorptive-exponential", dtype=dtype)
    return SearchSpace.build(model, "scale", {"slope": (0.01, 2.0)}, {"n": 1.4}), model


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_unit_box_maps_are_inverse_and_clamp(dtype):
    space, _ = _space(dtype)
    assert space.names == ("slope", "beta", "absorption")
    values = torch.tensor([[0.5, 0.3, 0.2], [2.0, 0.01, 0.0]], dtype=dtype)
    z = space.to_z(values)
    assert z.dtype == dtype and float(z.min()) >= 0 and float(z.max()) <= 1
    back = torch.stack([space.to_x(z)[n] for n in space.names], -1)
    torch.testing.assert_close(back, values)
    outside = space.to_z(torch.tensor([5.0, -1.0, 0.5], dtype=dtype))
    assert outside.tolist()[:2] == [1.0, 0.0]
    with pytest.raises(ValueError, match=r"z: expected 3 unit-box coordinates"):
        space.to_x(torch.zeros(2, 4, dtype=dtype))


def test_the_bound_rule_is_a_millionth_of_the_range():
    space, _ = _space()
    z = torch.tensor([[0.0, 1e-6, 2e-6], [1.0, 1 - 1e-6, 1 - 2e-6]], dtype=torch.float64)
    assert space.at_bound(z).tolist() == [[True, True, False], [True, True, False]]


def test_fit_and_the_layer_draw_the_same_starts():
    import torchskin.fitting.api as api

    theta, y = noisy_flash_curves(5)
    data = Measurements(theta, theta, torch.full_like(theta, math.pi), y)
    settings = FitSettings(fixed={"n": 1.4}, starts=3, seed=7)
    obj = settings.objective(data)
    layer = settings._starts(obj, data)
    fitted = api._extra_starts(obj, obj.model, "gradient", 3, 0, None, None, 7)
    torch.testing.assert_close(layer, fitted, rtol=0, atol=0)
    defaults = torch.tensor([obj.model.spec(n).default for n in obj.space.names], dtype=torch.float64)
    torch.testing.assert_close(layer[:, 0], obj.space.to_z(defaults).expand(5, -1), rtol=0, atol=0)


def test_fit_and_the_solve_to_a_tolerance_flag_the_same_bounds():
    theta, y = noisy_flash_curves(3)
    model = build_model("absorptive-exponential", batch_shape=(3,), dtype=torch.float64)
    model.set(slope=0.4, beta=0.6, n=1.4, absorption=0.0)
    with torch.no_grad():
        y = model(theta, theta, torch.full_like(theta, math.pi))
    data = Measurements(theta, theta, torch.full_like(theta, math.pi), y)
    settings = FitSettings(fixed={"n": 1.4})
    values, at_bound, info = settings.converge(data)
    res = fit(settings.model, data, normalization="scale", method="gradient", fixed={"n": 1.4}, starts=1,
              random_starts=0, max_iter=200)
    assert bool(info.converged.all())
    flags = torch.stack([res.at_bound[n] for n in settings.space().names], -1)
    assert flags.tolist() == at_bound.tolist()
    assert at_bound[:, -1].all() and not at_bound[:, 0].any()          # absorption on 0, the slope inside


def test_the_layer_and_the_fit_share_one_engine():
    import torchskin.fitting as fitting
    import torchskin.layers as layers

    assert layers.FitSettings is fitting.FitSettings and layers.CurveInfo is fitting.CurveInfo


def test_a_fit_recovery_trial_fits_through_fit(monkeypatch):
    import torchskin.sweep.trials as trials

    calls = []

    def counted(*args, **kwargs):
        calls.append(kwargs)
        return fit(*args, **kwargs)

    monkeypatch.setattr(trials, "fit", counted)
    metrics = trials.fit_recovery({"model": "rh-exponential", "curves": 4, "bins": 10, "fixed": {"n": 1.4}})
    assert len(calls) == 1 and calls[0]["method"] == "gradient" and calls[0]["starts"] == 1
    assert math.isfinite(metrics["delta_rms"]) and metrics["slope_abs_error"] < 0.1


def test_measurements_are_exported_from_one_place():
    import torchskin.fitting as fitting
    import torchskin.measurements as measurements

    assert not hasattr(fitting, "Measurements") and "Measurements" not in fitting.__all__
    assert measurements.Measurements is Measurements


def _face_objective(curves=6):
    settings = FitSettings(bounds={"slope": (0.01, 2.0)}, fixed={"n": 1.37})
    theta, y = noisy_flash_curves(curves)
    data = Measurements(theta, theta, torch.full_like(theta, math.pi), y)
    return settings.objective(data), settings._starts(settings.objective(data), data)


def test_a_start_that_meets_a_lower_one_is_not_followed():
    from torchskin.fitting.levenberg_marquardt import SAME_POINT, minimize

    obj, z0 = _face_objective()
    alone = minimize(obj, z0, max_iter=60)
    twin = (z0 + 0.1 * SAME_POINT).clamp(0, 1)
    both = minimize(obj, torch.cat([z0, twin], 1), max_iter=60)
    # the start behind leaves at once, unconverged; the one ahead goes on as it would alone
    assert (both.iterations.amin(1) == 1).all() and not both.converged.all(1).any()
    best = both.sse.amin(1)
    twin_alone = minimize(obj, twin, max_iter=60)
    # measured: within 2e-11 of the better lone run
    torch.testing.assert_close(best, torch.minimum(alone.sse[:, 0], twin_alone.sse[:, 0]), rtol=1e-9, atol=0)


def test_each_iteration_evaluates_the_trial_point_with_its_jacobian_only(monkeypatch):
    from torchskin.fitting import levenberg_marquardt as lm
    from torchskin.fitting.objective import Objective

    obj, z0 = _face_objective()
    calls = {"stencil": 0, "loss": 0}
    stencil, loss = Objective.residuals_and_jacobian, Objective.loss

    def counted(name, f):
        def g(*args, **kwargs):
            calls[name] += 1
            return f(*args, **kwargs)
        return g

    monkeypatch.setattr(Objective, "residuals_and_jacobian", counted("stencil", stencil))
    monkeypatch.setattr(Objective, "loss", counted("loss", loss))
    monkeypatch.setattr(lm, "_extrapolate", lambda *args: None)
    sol = lm.minimize(obj, z0, max_iter=8, ftol=0.0, xtol=0.0, gtol=0.0)
    assert int(sol.iterations.max()) == 8
    # one stencil at the starts, one per iteration at the trial points, and no separate loss evaluation
    assert calls == {"stencil": 9, "loss": 0}



def _curves_with_a_probe_across_a_kink(obj, z):
    """How many curves have a polish probe (±0.05 of the unit box along a parameter) at which the prediction's
    peak is at another point than at ``z``."""
    lower, width = obj.space.lower_bounds(z), obj.space.widths(z)
    count = 0
    for c in range(z.shape[0]):
        points = [z[c]] + [(z[c] + sign * 0.05 * torch.eye(z.shape[1], dtype=z.dtype)[j]).clamp(0, 1)
                           for j in range(z.shape[1]) for sign in (1, -1)]
        sub = obj.subset([c])
        x = {n: torch.stack([lower[j] + width[j] * p[j] for p in points]).reshape(1, -1)
             for j, n in enumerate(obj.space.names)}
        peaks = sub.predict(x)[0].argmax(-1)                       # CUReT's points are all valid
        count += bool((peaks[1:] != peaks[0]).any())
    return count


def test_the_polish_probes_again_only_the_curves_its_last_round_moved(monkeypatch):
    import torchskin.fitting.api as api
    import torchskin.fitting.levenberg_marquardt as lm
    from torchskin.data import curet
    from conftest import require_data

    data = curet.load(require_data("curet")).measurements(exclude_specular=True)
    runs, losses = [], {}
    real_lm, real_polish = lm.levenberg_marquardt, lm.polish

    def recorded_lm(obj, z0, max_iter=50, **kw):
        runs.append((obj.C, max_iter))
        return real_lm(obj, z0, max_iter=max_iter, **kw)

    def recorded_polish(obj, z, sse, **kw):
        runs.clear()
        losses["before"] = sse.clone()
        losses["across"] = _curves_with_a_probe_across_a_kink(obj, z)
        out = real_polish(obj, z, sse, **kw)
        losses["after"] = out[1]
        return out

    monkeypatch.setattr(lm, "levenberg_marquardt", recorded_lm)
    monkeypatch.setattr(api, "polish", recorded_polish)
    fit("rh-exponential", data)
    probes = [c for c, it in runs if it == lm.PROBE_ITER]
    moved = [c for c, it in runs if it != lm.PROBE_ITER]
    print("curves probed per round:", probes, "curves run on from a better probe:", moved)
    print("curves with a probe across a kink:", losses["across"])
    assert 0 < probes[0] == losses["across"] < data.num_curves   # the first round probes those curves alone
    assert len(probes) >= 2                                     # some curve moved, so a second round ran
    for later, last in zip(probes[1:], moved):
        assert later <= last < data.num_curves                  # and it probed only curves the last round moved
    assert bool((losses["after"] <= losses["before"]).all())
