import itertools
import math

import numpy as np
import pytest
import torch

from torchskin.fitting import chi2_per_dof, delta_rms, fit, rmse
from torchskin.measurements import Measurements
from torchskin.models import build_model, reference

from study_curves import noisy_flash_curves

TRUTH = {
    "lambertian": dict(albedo=0.6),
    "oren-nayar": dict(roughness=0.5, albedo=0.7),
    "jensen": dict(sigma_s=0.8, sigma_a=0.2, eta=1.4),
    "rh-gaussian": dict(slope=0.6, beta=0.7, n=1.42),
    "rh-exponential": dict(slope=0.4, beta=0.55, n=1.35),
    "absorptive-gaussian": dict(slope=0.7, beta=0.8, n=1.45, absorption=0.35),
    "absorptive-exponential": dict(slope=0.5, beta=0.75, n=1.38, absorption=0.3),
}


def _directions(k=150, seed=0):
    g = torch.Generator().manual_seed(seed)
    ti = torch.rand(k, generator=g, dtype=torch.float64) * 1.3
    ts = torch.rand(k, generator=g, dtype=torch.float64) * 1.3
    ps = torch.rand(k, generator=g, dtype=torch.float64) * 2 * math.pi
    return ti, ts, ps


def _synthetic(name, truth, batch=(), **kw):
    ti, ts, ps = _directions()
    m = build_model(name, batch_shape=batch, dtype=torch.float64, **kw)
    m.set(**truth)
    with torch.no_grad():
        L = m(ti, ts, ps)
    return Measurements(ti, ts, ps, L)


@pytest.mark.parametrize("name", list(TRUTH))
def test_recovers_true_parameters(name):
    normalization = "none" if name in ("lambertian", "oren-nayar", "jensen") else "max"
    data = _synthetic(name, TRUTH[name], batch=(2,))
    res = fit(name, data, normalization=normalization)
    assert (res.status == "ok").all()
    assert torch.all(res.delta_rms < 1e-4)
    if name == "jensen":
        # only α' and η are identified; the fit says so
        want = TRUTH[name]["sigma_s"] / (TRUTH[name]["sigma_s"] + TRUTH[name]["sigma_a"])
        torch.testing.assert_close(res.summaries["alpha_prime"], torch.full((2,), want, dtype=torch.float64),
                                   atol=1e-3, rtol=0)
        torch.testing.assert_close(res.params["eta"], torch.full((2,), 1.4, dtype=torch.float64), atol=1e-3, rtol=0)
        assert any("alpha" in n for n in res.notes)
        assert not bool(res.identifiable()["sigma_s"].any())
        return
    for k, v in TRUTH[name].items():
        torch.testing.assert_close(res.params[k], torch.full((2,), v, dtype=torch.float64), atol=1e-3, rtol=0,
                                   msg=f"{name}.{k}")
        assert torch.all(torch.isfinite(res.stderr[k]))


def test_recovers_with_scale_normalization_and_untied_slopes():
    truth = dict(slope=0.3, sub_slope=0.9, beta=0.6, n=1.4, absorption=0.2)
    data = _synthetic("absorptive-exponential", truth, tie_slopes=False)
    scaled = Measurements(data.theta_i, data.theta_s, data.phi_s, 7.5 * data.radiance)
    res = fit("absorptive-exponential", scaled, normalization="scale", tie_slopes=False,
              bounds={"sub_slope": (0.12, 2.0)}, starts=6)
    for k, v in truth.items():
        assert float(res.params[k]) == pytest.approx(v, abs=1e-3), k
    assert float(res.scale) == pytest.approx(7.5, rel=1e-3)


def test_gradient_method_alone():
    data = _synthetic("rh-gaussian", TRUTH["rh-gaussian"])
    res = fit("rh-gaussian", data, method="gradient", starts=8, seed=3)
    for k, v in TRUTH["rh-gaussian"].items():
        assert float(res.params[k]) == pytest.approx(v, abs=1e-3)


def test_deterministic_given_seed():
    data = _synthetic("rh-exponential", TRUTH["rh-exponential"], batch=(3,))
    a = fit("rh-exponential", data, method="gradient", seed=5)
    b = fit("rh-exponential", data, method="gradient", seed=5)
    for k in a.params:
        assert torch.equal(a.params[k], b.params[k])


def _numpy_grid_argmin(ti, ts, ps, data, axes):
    best, arg = np.inf, None
    for s, beta, n, a in itertools.product(*axes):
        p = reference.layered(ti, ts, ps, s, s, beta, n, a, "exponential")
        loss = ((data / data.max() - p / p.max()) ** 2).sum()
        if loss < best:
            best, arg = loss, (s, beta, n, a)
    return arg


def test_grid_is_the_brute_force_argmin():
    ti, ts, ps = _directions(60, seed=2)
    rng = np.random.default_rng(0)
    clean = reference.layered(ti.numpy(), ts.numpy(), ps.numpy(), 0.45, 0.45, 0.62, 1.37, 0.27, "exponential")
    noisy = clean * (1 + 0.05 * rng.standard_normal(clean.shape))
    sizes = {"slope": 7, "beta": 6, "n": 3, "absorption": 5}
    res = fit("absorptive-exponential", Measurements(ti, ts, ps, torch.tensor(noisy)), method="grid", grid=sizes)
    bounds = {"slope": (0.12, 4.1), "beta": (0.01, 1.0), "n": (1.3, 1.5), "absorption": (0.0, 1.0)}
    axes = [np.linspace(*bounds[k], sizes[k]) for k in ("slope", "beta", "n", "absorption")]
    want = _numpy_grid_argmin(ti.numpy(), ts.numpy(), ps.numpy(), noisy, axes)
    got = tuple(float(res.params[k]) for k in ("slope", "beta", "n", "absorption"))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_generic_grid_matches_layered_fast_path():
    data = _synthetic("absorptive-gaussian", TRUTH["absorptive-gaussian"], batch=(2,))
    fast = fit("absorptive-gaussian", data, method="grid", grid={"slope": 6, "beta": 5, "n": 3, "absorption": 4})
    # different directions per curve force the generic elementwise path
    ti, ts, ps = (a.expand(2, -1).clone() for a in (data.theta_i, data.theta_s, data.phi_s))
    slow = fit("absorptive-gaussian", Measurements(ti, ts, ps, data.radiance), method="grid",
               grid={"slope": 6, "beta": 5, "n": 3, "absorption": 4})
    for k in fast.params:
        torch.testing.assert_close(fast.params[k], slow.params[k])
    torch.testing.assert_close(fast.delta_rms, slow.delta_rms)


def test_metrics_by_hand():
    d = torch.tensor([1.0, 0.5, 0.25, 0.8])
    p = torch.tensor([0.9, 0.6, 0.25, 0.8])
    sse = 0.01 + 0.01
    assert float(delta_rms(d, p)) == pytest.approx(100 / 4 * math.sqrt(sse))
    assert float(rmse(d, p)) == pytest.approx(math.sqrt(sse / 4))
    assert float(chi2_per_dof(d, p, 1)) == pytest.approx((0.01 / 1.0 + 0.01 / 0.5) / 3)
    valid = torch.tensor([True, True, False, False])
    assert float(delta_rms(d, p, valid)) == pytest.approx(100 / 2 * math.sqrt(sse))


def test_metrics_reported_match_definitions():
    data = _synthetic("rh-exponential", TRUTH["rh-exponential"])
    noisy = Measurements(data.theta_i, data.theta_s, data.phi_s,
                         data.radiance * (1 + 0.03 * torch.randn(data.radiance.shape, generator=torch.Generator()
                                                                 .manual_seed(1), dtype=torch.float64)))
    res = fit("rh-exponential", noisy)
    d, p = res.data, res.prediction
    K = d.shape[-1]
    assert float(res.delta_rms) == pytest.approx(100 / K * float(((d - p) ** 2).sum().sqrt()))
    assert float(res.chi2_dof) == pytest.approx(float((((p - d) ** 2) / d).sum() / (K - 3)))
    assert float(d.max()) == 1.0 and float(p.max()) == pytest.approx(1.0)
    assert 0 < float(res.stderr["slope"]) < 1


def test_masking_excludes_invalid_points_and_keeps_non_positive_ones():
    data = _synthetic("rh-gaussian", TRUTH["rh-gaussian"], batch=(2,))
    bad = data.radiance.clone()
    bad[0, :10] = float("nan")
    bad[1, 5:20] = 0.0           # true zeros: dark directions, measured
    res = fit("rh-gaussian", Measurements(data.theta_i, data.theta_s, data.phi_s, bad))
    assert res.num_points.tolist() == [140, 150]
    assert res.chi2_points.tolist() == [140, 135]
    assert any("data > 0" in n for n in res.notes)
    torch.testing.assert_close(res.params["beta"][0], torch.tensor(0.7, dtype=torch.float64), atol=1e-3, rtol=0)
    assert float(res.delta_rms[1]) > 1e-3           # the zeros are fitted, not dropped
    w = torch.ones_like(data.radiance)
    w[:, :50] = 0
    res_w = fit("rh-gaussian", Measurements(data.theta_i, data.theta_s, data.phi_s, data.radiance, weight=w))
    assert res_w.num_points.tolist() == [100, 100]


def test_non_positive_points_count_in_delta_rms():
    """Δ_RMS and RMSE over every finite point (a negative one included), χ²/ν over data > 0."""
    ti, ts, ps = _directions(40)
    L = torch.cos(ti) * torch.cos(ts) / math.pi
    noisy = L.clone()
    noisy[:3] = -0.01
    res = fit("lambertian", Measurements(ti, ts, ps, noisy), normalization="none")
    p, d = res.prediction, res.data
    assert int(res.num_points) == 40 and int(res.chi2_points) == 37
    assert float(res.delta_rms) == pytest.approx(100 / 40 * float(((d - p) ** 2).sum().sqrt()))
    assert float(res.rmse) == pytest.approx(float(((d - p) ** 2).mean().sqrt()))
    keep = d > 0
    assert float(res.chi2_dof) == pytest.approx(float((((p - d) ** 2)[keep] / d[keep]).sum() / (37 - 1)))


def test_curves_without_signal_get_no_data_and_nan_parameters():
    data = _synthetic("absorptive-exponential", TRUTH["absorptive-exponential"], batch=(6,))
    rad = data.radiance.clone()
    rad[1, 2:] = float("nan")                     # too few valid points
    rad[2, 3:] = float("nan")
    rad[3] = 0.0                                  # zero
    rad[4] = -rad[4]                              # negative
    rad[5] = 0.25                                 # constant
    res = fit("absorptive-exponential", Measurements(data.theta_i, data.theta_s, data.phi_s, rad),
              normalization="scale")
    print(res.status.tolist())
    assert res.status.tolist() == ["ok"] + ["no_data"] * 5
    for n in res.free:
        assert torch.isfinite(res.params[n][0]) and torch.isnan(res.params[n][1:]).all()
        assert torch.isnan(res.stderr[n][1:]).all()
    assert torch.isnan(res.delta_rms[1:]).all() and torch.isfinite(res.delta_rms[0])
    assert res.to_records()[3]["status"] == "no_data"


def test_interrupt_raises_by_default_and_returns_the_partial_result_on_request(monkeypatch):
    import warnings

    import torchskin.fitting.api as api

    data = _synthetic("lambertian", {}, batch=(2,))

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "_fit_chunk", stop)
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # no "interrupted" warning when it raises
        with pytest.raises(KeyboardInterrupt):
            fit("lambertian", data, normalization="none")
    with pytest.warns(UserWarning, match="interrupted"):
        res = fit("lambertian", data, normalization="none", on_interrupt="return")
    assert res.interrupted and res.status.tolist() == ["interrupted", "interrupted"]
    with pytest.raises(ValueError, match="on_interrupt"):
        fit("lambertian", data, on_interrupt="ignore")


def test_at_bound_and_fixed_and_errors():
    data = _synthetic("absorptive-exponential", dict(slope=0.5, beta=0.75, n=1.38, absorption=0.0))
    res = fit("absorptive-exponential", data, fixed={"n": 1.38})
    assert bool(res.at_bound["absorption"]) and not bool(res.at_bound["slope"])
    assert float(res.params["n"]) == 1.38 and float(res.stderr["n"]) == 0.0
    assert float(res.params["absorption"]) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="normalization"):
        fit("rh-gaussian", data, normalization="mean")
    with pytest.raises(ValueError, match="method"):
        fit("rh-gaussian", data, method="anneal")
    with pytest.raises(KeyError, match="albedo"):
        fit("rh-gaussian", data, bounds={"albedo": (0, 1)})
    with pytest.raises(ValueError, match="bounds"):
        fit("rh-gaussian", data, bounds={"beta": (0.5, 2.0)})
    with pytest.raises(ValueError, match="sub_slope"):
        fit("rh-gaussian", data, fixed={"sub_slope": 0.3})


def test_scale_only_parameters_are_reported_not_fitted():
    data = _synthetic("lambertian", dict(albedo=0.3))
    res = fit("lambertian", data, normalization="max")
    assert res.free == () and "albedo" in res.notes[0]
    assert math.isinf(float(res.stderr["albedo"]))
    assert float(res.delta_rms) < 1e-10


def test_result_model_and_records():
    data = _synthetic("rh-exponential", TRUTH["rh-exponential"], batch=(2, 3))
    res = fit("rh-exponential", data)
    assert res.model.batch_shape == (2, 3)
    torch.testing.assert_close(res.model.physical()["beta"].detach(), res.params["beta"])
    rows = res.to_records()
    assert len(rows) == 6 and rows[4]["index"] == (1, 1)
    assert {"delta_rms", "rmse", "chi2_dof", "slope", "slope_stderr", "slope_at_bound"} <= set(rows[0])


def test_measurements_errors():
    with pytest.raises(ValueError, match="theta_s"):
        Measurements(torch.zeros(3), torch.full((3,), 2.0), torch.zeros(3), torch.ones(3))
    with pytest.raises(ValueError, match="phi_s"):
        Measurements(torch.zeros(3), torch.zeros(3), torch.zeros(4), torch.ones(3))
    with pytest.raises(ValueError, match="weight"):
        Measurements(torch.zeros(3), torch.zeros(3), torch.zeros(3), torch.ones(3), weight=-torch.ones(3))


def test_interrupted_grid_returns_best_so_far(monkeypatch):
    import torchskin.fitting.losses as losses_mod

    data = _synthetic("rh-exponential", TRUTH["rh-exponential"])
    calls = {"n": 0}
    real = losses_mod.expanded_sse_no_grad

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(losses_mod, "expanded_sse_no_grad", flaky)
    with pytest.warns(UserWarning, match="interrupted"):
        res = fit("rh-exponential", data, method="grid", max_memory=2e6, on_interrupt="return")
    assert res.interrupted and res.status.tolist() == "interrupted"
    assert torch.isfinite(res.delta_rms).all()


@pytest.mark.parametrize("mode", ["max", "scale", "none"])
def test_the_grids_in_place_loss_is_the_loss_to_the_bit(mode):
    from torchskin.fitting.losses import expanded_sse, expanded_sse_no_grad

    g = torch.Generator().manual_seed(3)
    dwd = torch.rand(7, generator=g, dtype=torch.float64)
    pwd = torch.randn(5, 4, 7, generator=g, dtype=torch.float64)
    pwp = torch.randn(5, 4, 7, generator=g, dtype=torch.float64)      # some Σ w p² ≤ 0: the guards' branch
    for peak in (torch.randn(5, 4, 7, generator=g, dtype=torch.float64), torch.randn(5, 4, 1, generator=g,
                                                                                    dtype=torch.float64)):
        a = expanded_sse(dwd, pwd, pwp, peak, mode)
        b = expanded_sse_no_grad(dwd, pwd, pwp, peak, mode)
        assert torch.equal(a, b) and bool((pwp <= 0).any()) and bool((peak <= 0).any())


@pytest.mark.parametrize("method", ["grid", "gradient", "grid+gradient"])
def test_no_free_parameter_fits_with_every_method(method):
    # Lambert under scale normalization has nothing left to fit (its albedo only scales)
    ti = torch.linspace(0.1, 1.2, 20, dtype=torch.float64)
    ps = torch.full_like(ti, math.pi)
    m = build_model("lambertian", albedo=0.5, dtype=torch.float64)
    data = Measurements(ti, ti, ps, m(ti, ti, ps).detach().expand(3, -1))
    res = fit("lambertian", data, normalization="scale", method=method,
              init=None if method == "grid" else {"albedo": 0.5})
    assert (res.status == "ok").all()
    assert torch.allclose(res.delta_rms, torch.zeros(3, dtype=torch.float64))


def _noisy_face_curves(curves=48, seed=3):
    """Flash curves of the absorptive model (35 bins, 1 % noise) and their "scale" objective, n free."""
    from torchskin.fitting.objective import Objective
    from torchskin.fitting.space import SearchSpace

    theta, y = noisy_flash_curves(curves, seed)
    phi = torch.full_like(theta, math.pi)
    model = build_model("absorptive-exponential", batch_shape=(curves,), dtype=torch.float64)
    space = SearchSpace.build(model, "scale", {"slope": (0.01, 2.0)}, None)
    return Objective(model, Measurements(theta, theta, phi, y), space, "scale"), model, (theta, phi, y)


def test_the_rounding_test_ends_the_iterations_at_the_noise_floor_on_the_same_optimum():
    """MINPACK's ftol test at the loss's rounding (``rtol``) stops the iterations that a forward-difference
    gradient spends at its noise floor while the damping climbs, and lands where the long run does."""
    from torchskin.fitting.levenberg_marquardt import LOSS_RESOLUTION, minimize

    obj, model, _ = _noisy_face_curves()
    start = torch.tensor([model.spec(n).default for n in obj.space.names], dtype=torch.float64)
    z0 = obj.space.to_z(start).expand(obj.C, 1, -1)
    opts = dict(max_iter=300, ftol=0.0, xtol=1e-9, gtol=1e-9)
    long, short = minimize(obj, z0, **opts), minimize(obj, z0, rtol=LOSS_RESOLUTION, **opts)
    saved = 1 - short.iterations.sum() / long.iterations.sum()
    loss_gap = float(((short.sse - long.sse) / long.sse).abs().max())
    moved = float((short.z - long.z).abs().amax(-1).max())
    print(f"iterations {int(long.iterations.sum())} → {int(short.iterations.sum())} ({float(saved):.0%} fewer); "
          f"loss gap {loss_gap:.1e}, largest move {moved:.1e} (unit box)")
    assert bool(long.converged.all()) and bool(short.converged.all())
    assert float(saved) > 0.1
    # measured: gap 1.9e-12, move 8.1e-6; rtol = 1e-10 would move 1.2e-4
    assert loss_gap < 1e-10 and moved < 1e-4


def test_nielsen_s_damping_update_saves_iterations_and_keeps_the_minima(monkeypatch):
    """After GAIN_RATIO_AFTER iterations the damping follows the gain ratio (Nielsen): fewer iterations
    than Marquardt's λ/3, 10λ throughout, to the same minima."""
    import sys

    from torchskin.fitting.levenberg_marquardt import LOSS_RESOLUTION, minimize

    lm = sys.modules["torchskin.fitting.levenberg_marquardt"]
    obj, model, _ = _noisy_face_curves(curves=96)
    start = torch.tensor([model.spec(n).default for n in obj.space.names], dtype=torch.float64)
    z0 = obj.space.to_z(start).expand(obj.C, 1, -1)
    opts = dict(max_iter=300, ftol=0.0, xtol=1e-9, gtol=1e-9, rtol=LOSS_RESOLUTION)
    nielsen = minimize(obj, z0, **opts)
    monkeypatch.setattr(lm, "GAIN_RATIO_AFTER", 10**9)
    marquardt = minimize(obj, z0, **opts)
    gap = (nielsen.sse - marquardt.sse) / marquardt.sse
    ratio = float(nielsen.iterations.sum() / marquardt.iterations.sum())
    print(f"iterations {int(marquardt.iterations.sum())} → {int(nielsen.iterations.sum())} ({ratio:.2f}); "
          f"max {int(marquardt.iterations.max())} → {int(nielsen.iterations.max())}; "
          f"loss gap {float(gap.min()):.1e} … {float(gap.max()):.1e}")
    assert bool(nielsen.converged.all()) and bool(marquardt.converged.all())
    # measured: 0.87 of the iterations (the slowest curve 88 → 73), every loss within 3e-10
    assert ratio < 0.95
    assert float(gap.abs().max()) < 1e-7


def test_minimize_with_every_parameter_held_returns_the_loss_at_the_start():
    from torchskin.fitting.levenberg_marquardt import minimize
    from torchskin.fitting.objective import Objective
    from torchskin.fitting.space import SearchSpace

    obj, model, (theta, phi, y) = _noisy_face_curves(curves=4)
    held = SearchSpace.build(model, "scale", None, {n: model.spec(n).default for n in obj.space.names})
    assert held.names == ()
    none_free = Objective(model, Measurements(theta, theta, phi, y), held, "scale")
    sol = minimize(none_free, torch.zeros(4, 2, 0, dtype=torch.float64))
    assert sol.z.shape == (4, 2, 0) and bool(sol.converged.all()) and int(sol.iterations.max()) == 0
    torch.testing.assert_close(sol.sse, none_free.loss({}).expand(4, 2))


def test_a_batched_product_rounds_each_matrix_as_it_would_alone():
    """The normal equations' product A Aᵀ, padded by batch_independent_rows, gives each matrix the same
    bits wherever it sits in the batch (unpadded, BLAS kernels can round by the matrix's address)."""
    from torchskin.fitting.levenberg_marquardt import normal_equations, batch_independent_rows

    g = torch.Generator().manual_seed(0)
    for dtype in (torch.float64, torch.float32):
        A = torch.randn(48, 5, 35, generator=g, dtype=dtype)
        padded = batch_independent_rows(A)
        assert padded.shape[-1] * A.element_size() % 64 == 0 and torch.equal(padded[..., :35], A)
        full = padded @ padded.transpose(-1, -2)
        for start, n in [(1, 1), (3, 3), (7, 5), (20, 13)]:
            part = batch_independent_rows(A[start:start + n].clone())
            assert torch.equal(part @ part.transpose(-1, -2), full[start:start + n])
        torch.testing.assert_close(full, A @ A.transpose(-1, -2))
    # and so do the normal equations, for rows copied out of a batch (other addresses)
    J = torch.randn(48, 35, 4, generator=g, dtype=torch.float64)
    r = torch.randn(48, 35, generator=g, dtype=torch.float64)
    whole = normal_equations(r, J)
    for start, n in [(1, 1), (3, 3), (7, 5)]:
        part = normal_equations(r[start:start + n].clone(), J[start:start + n].clone())
        assert all(torch.equal(a, b[start:start + n]) for a, b in zip(part, whole))


def test_scale_residuals_of_the_objective_are_the_losses_module_s():
    from torchskin.fitting import losses
    from torchskin.fitting.objective import Objective

    obj, model, (theta, phi, y) = _noisy_face_curves(curves=6)
    g = torch.Generator().manual_seed(1)
    weight = torch.rand(6, 35, generator=g, dtype=torch.float64) + 0.5
    weight[0, :5] = 0.0
    radiance = y.clone()
    radiance[1, 3] = torch.nan
    masked = Objective(model, Measurements(theta, theta, phi, radiance, weight), obj.space, "scale")
    x = {n: torch.full((6, 2), model.spec(n).default, dtype=torch.float64) for n in obj.space.names}
    x["slope"] = x["slope"] * torch.tensor([0.7, 1.3], dtype=torch.float64)
    expected = losses.residuals(masked.predict(x), radiance.unsqueeze(1), weight=weight.unsqueeze(1), mode="scale")
    got = masked.residuals(x)
    assert not masked.all_valid
    torch.testing.assert_close(got, expected, rtol=1e-13, atol=1e-15)
    # a prediction that is not finite where the data are masked leaves the residual there 0
    pred = masked.predict(x).clone()
    pred[0, :, 2] = torch.inf
    r = masked.residuals_of(pred, 1)
    assert float(r[0, :, 2].abs().max()) == 0.0 and bool(torch.isfinite(r[1:]).all())


def test_a_fixed_value_every_curve_shares_enters_once_with_the_same_residuals():
    from torchskin.fitting.objective import Objective
    from torchskin.fitting.space import SearchSpace

    obj, model, (theta, phi, y) = _noisy_face_curves(curves=5)
    x = {n: torch.full((5, 2), model.spec(n).default, dtype=torch.float64) for n in ("slope", "beta", "absorption")}
    for n_fixed, shared in ((1.37, True), (torch.linspace(1.3, 1.5, 5, dtype=torch.float64), False)):
        space = SearchSpace.build(model, "scale", None, {"n": n_fixed})
        held = Objective(model, Measurements(theta, theta, phi, y), space, "scale")
        assert ("n" in held.shared_fixed) == shared
        assert held.params(x)["n"].shape == ((1, 1, 1) if shared else (5, 2, 1))
        r = held.residuals(x)
        held.shared_fixed = {}                                   # every curve its own copy
        torch.testing.assert_close(r, held.residuals(x), rtol=0, atol=0)
        assert r.shape == (5, 2, 35)
