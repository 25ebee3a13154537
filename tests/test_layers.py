import math

import numpy as np

import pytest
import torch

from torchskin.fitting import fit
from torchskin.measurements import Measurements
from torchskin.layers import FitSettings, ScatteringFeatures, scattering_features, soft_angle_curves
from torchskin.models import build_model, study_policy
from torchskin.protocol import bin_centers

from study_curves import noisy_flash_curves

PI = math.pi


def _curves(batch, k=20, noise=0.0, seed=0, dtype=torch.float64, **truth):
    g = torch.Generator().manual_seed(seed)
    theta = torch.linspace(0.05, 1.2, k, dtype=dtype)
    m = build_model("absorptive-exponential", batch_shape=batch, dtype=dtype)
    m.set(**truth)
    with torch.no_grad():
        y = m(theta, theta, torch.full_like(theta, PI))
    if noise:
        y = y * (1 + noise * torch.randn(y.shape, generator=g, dtype=dtype))
    return theta, y


def test_shapes_names_and_dtypes():
    layer = ScatteringFeatures(bounds={"slope": (0.01, 2.0)})
    assert layer.names == ("slope", "beta", "n", "absorption")
    for dtype in (torch.float32, torch.float64):
        theta, y = _curves((2, 1, 3), k=12, dtype=dtype, slope=0.4, beta=0.6, absorption=0.2)
        p = layer(y, theta)
        assert p.shape == (2, 1, 3, 4) and p.dtype == dtype


def test_recovers_planted_parameters_and_equals_the_fit():
    slope = torch.tensor([[0.3], [0.6]], dtype=torch.float64)
    theta, y = _curves((2, 1), slope=slope, beta=0.7, absorption=0.25, n=1.4)
    settings = FitSettings(bounds={"slope": (0.01, 2.0)}, fixed={"n": 1.4})
    p = scattering_features(y, theta, settings=settings)
    torch.testing.assert_close(p[..., 0], slope, atol=1e-6, rtol=0)
    torch.testing.assert_close(p[..., 1], torch.full_like(slope, 0.7), atol=1e-6, rtol=0)
    res = fit("absorptive-exponential", Measurements(theta, theta, torch.full_like(theta, PI), y),
              normalization="scale", method="gradient", starts=2, random_starts=0, max_iter=50,
              bounds={"slope": (0.01, 2.0)}, fixed={"n": 1.4})
    torch.testing.assert_close(p[..., 2], res.params["absorption"])


def test_function_equals_module():
    theta, y = _curves((3,), k=10, slope=0.5, beta=0.5, absorption=0.1)
    layer = ScatteringFeatures("rh-exponential", ("slope", "sub_slope", "beta"), fixed={"n": 1.37})
    settings = FitSettings("rh-exponential", fixed={"n": 1.37})
    p = scattering_features(y, theta, settings=settings, parameters=("slope", "sub_slope", "beta"))
    torch.testing.assert_close(layer(y, theta), p)
    torch.testing.assert_close(p[:, 0], p[:, 1])          # sub_slope is tied to slope


@pytest.mark.slow
def test_gradcheck_against_re_solved_fits():
    # radiance → parameters: finite differences re-run the whole fit; the analytic side is the IFT.
    # Each re-solved fit stops ~1e-7 from its exact optimum, which central differences at eps 1e-4
    # see as an error of up to ~2.3e-3 beyond rtol (measured); smaller steps see more of it, not less
    slope = torch.tensor([0.3, 0.5], dtype=torch.float64)
    theta, y = _curves((2,), k=12, noise=0.02, slope=slope, beta=torch.tensor([0.4, 0.7]), absorption=0.3)
    settings = FitSettings(fixed={"n": 1.4}, starts=1, max_iter=200)
    y = y.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda r: scattering_features(r, theta, settings=settings), (y,),
                                    eps=1e-4, atol=5e-3, rtol=1e-3)


@pytest.mark.slow
def test_gradient_through_the_angles_matches_finite_differences():
    # the solver stops ~1e-7 from the exact optimum (its forward-difference Jacobian), and that
    # offset moves with the angles: re-solved fits differ from the exact derivative by ~1 %
    theta, y = _curves((1,), k=12, noise=0.02, slope=0.4, beta=0.6, absorption=0.2)
    settings = FitSettings(fixed={"n": 1.4, "absorption": 0.2}, starts=1, max_iter=200)
    t = theta.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: scattering_features(y, a, settings=settings), (t,),
                                    eps=1e-4, atol=2e-2, rtol=1e-2)


def test_parameter_at_a_bound_gets_zero_gradient():
    # curve 0: absorption driven onto its upper bound by the noise; curve 1 inside
    theta, y = _curves((2,), k=12, noise=0.02, slope=torch.tensor([0.3, 0.5]), beta=torch.tensor([0.4, 0.7]),
                       absorption=0.3)
    settings = FitSettings(fixed={"n": 1.4}, starts=1, max_iter=200)
    y = y.clone().requires_grad_(True)
    p = scattering_features(y, theta, settings=settings)
    assert float(p[0, 2].detach()) == pytest.approx(1.0)
    (gy0,) = torch.autograd.grad(p[0, 2], y, retain_graph=True)
    (gy1,) = torch.autograd.grad(p[1, 2], y, retain_graph=True)
    (gs0,) = torch.autograd.grad(p[0, 0], y)
    assert float(gy0.abs().max()) == 0.0
    assert float(gy1.abs().max()) > 0.1 and float(gs0[0].abs().max()) > 0.1


def test_fixed_parameter_is_a_constant_column():
    theta, y = _curves((2,), k=10, slope=0.4, beta=0.6, absorption=0.2)
    y = y.clone().requires_grad_(True)
    layer = ScatteringFeatures(parameters=("slope", "n"), fixed={"n": 1.4, "absorption": 0.2})
    p = layer(y, theta)
    assert torch.equal(p[:, 1], torch.full((2,), 1.4, dtype=torch.float64))
    p[:, 0].sum().backward()
    assert torch.isfinite(y.grad).all() and float(y.grad.abs().max()) > 0


def test_valid_mask_drops_points():
    theta, y = _curves((1,), k=16, slope=0.4, beta=0.6, absorption=0.2)
    corrupted = y.clone()
    corrupted[0, 3] = 50.0
    valid = torch.ones_like(y, dtype=torch.bool)
    valid[0, 3] = False
    settings = FitSettings(fixed={"n": 1.37})
    clean = scattering_features(y, theta, settings=settings)
    masked = scattering_features(corrupted, theta, valid=valid, settings=settings)
    torch.testing.assert_close(masked, clean, atol=1e-6, rtol=0)
    assert (scattering_features(corrupted, theta, settings=settings) - clean).abs().max() > 1e-3


def test_errors_name_the_argument():
    theta, y = _curves((2,), k=10, slope=0.4)
    layer = ScatteringFeatures()
    with pytest.raises(ValueError, match="radiance"):
        layer(y[0], theta)
    with pytest.raises(TypeError, match="valid"):
        layer(y, theta, valid=torch.ones_like(y))
    with pytest.raises(ValueError, match="theta_i"):
        layer(y, torch.linspace(0, 1, 7, dtype=torch.float64))
    with pytest.raises(ValueError, match="parameters"):
        ScatteringFeatures(parameters=("roughness",))
    with pytest.raises(ValueError, match="bounds"):
        ScatteringFeatures(bounds={"slope": (2.0, 1.0)})


def _sphere(size=48, dtype=torch.float64):
    """Normals of a camera-facing hemisphere filling the image (zero outside)."""
    ax = torch.linspace(-1, 1, size, dtype=dtype)
    y, x = torch.meshgrid(-ax, ax, indexing="ij")
    r2 = x * x + y * y
    inside = r2 < 0.999
    z = torch.sqrt((1 - r2).clamp_min(0))
    n = torch.stack([x, y, z]) * inside
    return n.unsqueeze(0), inside


def test_soft_curves_values_and_masks():
    n, inside = _sphere()
    flash = torch.ones(1, 3, 48, 48, dtype=torch.float64) * torch.tensor([1.0, 2.0, 3.0]).view(1, 3, 1, 1)
    masks = torch.stack([inside, inside & (torch.arange(48) < 24).view(1, -1)]).unsqueeze(0)
    c = soft_angle_curves(flash, n, masks, bins=7)
    assert c.radiance.shape == (1, 2, 3, 7) and c.valid.all()
    torch.testing.assert_close(c.radiance[0, 0, :, 0], torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    assert float(c.count[0, 1].sum()) < float(c.count[0, 0].sum())
    with pytest.raises(ValueError, match="normals"):
        soft_angle_curves(flash, n[:, :2], masks)
    with pytest.raises(ValueError, match="region_masks"):
        soft_angle_curves(flash, n, masks[..., :10])


@pytest.mark.slow
def test_soft_curves_are_differentiable_in_normals_and_image():
    n, inside = _sphere(12)
    flash = (n[:, 2:3] + 0.1).expand(1, 2, 12, 12).clone().requires_grad_(True)
    masks = inside.view(1, 1, 12, 12).to(torch.float64)
    normals = (n + 0.05 * inside).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda f, nn_: soft_angle_curves(f, nn_, masks, bins=4, max_angle=80.0,
                                                                      min_count=0.0).radiance, (flash, normals))


def test_from_images_recovers_a_rendered_sphere():
    n, inside = _sphere(64)
    cos = n[0, 2].clamp(0, 1)
    theta = torch.acos(cos)
    truth = build_model("absorptive-exponential", dtype=torch.float64, slope=0.45, beta=0.6, absorption=0.2)
    with torch.no_grad():
        img = truth(theta.reshape(-1), theta.reshape(-1), torch.full((64 * 64,), PI, dtype=torch.float64))
    flash = (img.reshape(1, 1, 64, 64) * inside).expand(1, 3, 64, 64)
    masks = inside.view(1, 1, 64, 64)
    layer = ScatteringFeatures(fixed={"n": 1.37, "absorption": 0.2}, bounds={"slope": (0.01, 2.0)})
    p = layer.from_images(flash, n, masks, bins=35, width=0.5)
    assert p.shape == (1, 1, 3, 2)
    assert float((p[..., 0] - 0.45).abs().max()) < 0.03 and float((p[..., 1] - 0.6).abs().max()) < 0.05


# ---- the scikit-learn transformer ------------------------------------------------------------
from sklearn.model_selection import cross_val_score  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.svm import SVC  # noqa: E402
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402

from torchskin.layers import ScatteringParameterTransformer, curve_matrix  # noqa: E402

# Skipped: fit() learns nothing that iterates; ``max_iter`` caps the inner solve of each transform.
SKIPPED_CHECKS = {"check_transformer_n_iter": "fit() does not iterate: max_iter bounds each transform's inner solve"}


@parametrize_with_checks([ScatteringParameterTransformer("oren-nayar", max_iter=10)],
                         expected_failed_checks=lambda est: SKIPPED_CHECKS)
@pytest.mark.slow
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def _cohort(n=24, seed=0):
    """Two groups whose slope differs; curves (n, 2 curves, K) flattened; labels."""
    g = torch.Generator().manual_seed(seed)
    labels = torch.arange(n) % 2
    slope = (0.3 + 0.25 * labels + 0.03 * torch.randn(n, generator=g)).view(n, 1).expand(n, 2)
    beta = 0.4 + 0.4 * torch.rand(n, 2, generator=g)
    theta, y = _curves((n, 2), k=14, noise=0.01, seed=seed, slope=slope.double(), beta=beta.double(), absorption=0.2)
    m = Measurements(theta, theta, torch.full_like(theta, PI), y)
    return m, labels.numpy()


@pytest.mark.slow
def test_transformer_in_a_pipeline_with_svc():
    m, labels = _cohort()
    X, theta = curve_matrix(m)
    assert X.shape == (24, 28)
    tr = ScatteringParameterTransformer(theta=theta, parameters=("slope", "beta"), fixed={"n": 1.37},
                                        curve_names=["forehead_R", "nose_R"])
    pipe = make_pipeline(tr, StandardScaler(), SVC(kernel="linear"))
    scores = cross_val_score(pipe, X, labels, cv=3)
    assert scores.mean() >= 0.9
    feats = tr.fit(X).transform(X)
    assert feats.shape == (24, 4)
    assert tr.get_feature_names_out().tolist() == ["forehead_R_slope", "forehead_R_beta", "nose_R_slope", "nose_R_beta"]
    # each row is its own fit: the features of a subset are the same rows
    np_rows = tr.transform(X[5:9])
    assert abs(np_rows - feats[5:9]).max() < 1e-9


def test_transformer_errors():
    m, _ = _cohort(4)
    X, theta = curve_matrix(m)
    with pytest.raises(ValueError, match="multiple of K"):
        ScatteringParameterTransformer(theta=theta[:5]).fit(X)
    with pytest.raises(ValueError, match="curve_names"):
        ScatteringParameterTransformer(theta=theta, curve_names=["a"]).fit(X)
    with pytest.raises(ValueError, match="theta"):
        ScatteringParameterTransformer(theta=[3.0]).fit(X)
    with pytest.raises(TypeError, match="measurements"):
        curve_matrix(X)


def _reference_curves():
    """Noise-free curves of the independent NumPy implementation: 35 bins, θ_i = θ_s, β 0.6, n 1.4, a 0.3."""
    import numpy as np

    from torchskin.models import reference

    theta = (np.arange(35) + 0.5) * math.radians(2.0)
    slopes = np.linspace(0.25, 0.9, 8)
    y = np.stack([reference.layered(theta, theta, np.full(35, PI), s, s, 0.6, 1.4, 0.3, correlation="exponential")
                  for s in slopes])
    return torch.tensor(theta), torch.tensor(y), torch.tensor(slopes)


def test_defaults_converge_on_the_reference_curves():
    theta, y, slopes = _reference_curves()
    layer = ScatteringFeatures("absorptive-exponential")
    p, info = layer(y, theta, return_info=True)
    err = ((p[:, 0] - slopes) / slopes).abs().max()
    print(f"slope rel. error {float(err):.2e}, iterations {info.iterations.tolist()}")
    assert bool(info.converged.all()) and list(info.status) == ["converged"] * 8
    assert float(err) < 1e-3
    torch.testing.assert_close(p[:, 1:], torch.tensor([0.6, 1.4, 0.3], dtype=torch.float64).expand(8, 3),
                               atol=1e-3, rtol=0)
    assert int(info.iterations.max()) < layer.settings.max_iter
    assert layer.last_info is info


def test_capped_curves_are_flagged_warned_and_get_zero_gradient():
    theta, y, _ = _reference_curves()
    layer = ScatteringFeatures("absorptive-exponential", max_iter=5)
    yy = y.clone().requires_grad_(True)
    with pytest.warns(RuntimeWarning, match="max_iter") as record:
        p, info = layer(yy, theta, return_info=True)
    assert len(record) == 1 and not bool(info.converged.any()) and set(info.status) == {"max_iter"}
    (g,) = torch.autograd.grad(p.sum(), yy)
    assert float(g.abs().max()) == 0.0


def test_curves_without_signal_are_no_data_with_nan_parameters():
    theta, y, _ = _reference_curves()
    y = y[:6].clone()
    y[0] = torch.nan
    y[1] = 0.0
    y[2] = -y[2]
    valid = torch.ones_like(y, dtype=torch.bool)
    valid[3] = False
    yy = y.clone().requires_grad_(True)
    p, info = scattering_features(yy, theta, valid=valid, return_info=True)
    assert list(info.status) == ["no_data"] * 4 + ["converged"] * 2
    assert bool(torch.isnan(p[:4]).all()) and bool(torch.isfinite(p[4:]).all())
    (g,) = torch.autograd.grad(p[4:].sum(), yy)
    assert bool(torch.isfinite(g).all()) and float(g[:4].abs().max()) == 0.0
    # K = 1 is too few points for four parameters
    _, one = scattering_features(y[4:, :1], theta[:1], return_info=True)
    assert list(one.status) == ["no_data"] * 2


def test_the_curve_scale_does_not_change_the_fit():
    theta, y, _ = _reference_curves()
    p, info = scattering_features(y[:2], theta, return_info=True)
    tiny, info_tiny = scattering_features(y[:2] * 1e-30, theta, return_info=True)
    assert bool(info_tiny.converged.all())
    torch.testing.assert_close(tiny, p, atol=1e-8, rtol=0)


def test_transformer_gives_nan_for_curves_without_signal():
    from torchskin.layers import ScatteringParameterTransformer

    theta, y, _ = _reference_curves()
    X = y[:3].numpy().copy()
    X[1] = 0.0
    out = ScatteringParameterTransformer(theta=theta.numpy(), parameters=("slope", "beta")).fit_transform(X)
    assert out.shape == (3, 2)
    assert bool(np.isnan(out[1]).all()) and bool(np.isfinite(out[[0, 2]]).all())


def test_double_backward_is_refused_clearly():
    theta, y, _ = _reference_curves()
    yy = y[:1].clone().requires_grad_(True)
    p = scattering_features(yy, theta, settings=FitSettings(fixed={"n": 1.4}))
    with pytest.raises(RuntimeError, match="double backward"):
        torch.autograd.grad(p.sum(), yy, create_graph=True)
    (g,) = torch.autograd.grad(p.sum(), yy)
    assert float(g.abs().max()) > 0


def test_soft_curves_refuse_a_zero_view_and_mixed_dtypes():
    n, inside = _sphere()
    flash = torch.ones(1, 3, 48, 48, dtype=torch.float64)
    masks = inside[None, None]
    with pytest.raises(ValueError, match="view"):
        soft_angle_curves(flash, n, masks, view=(0.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="flash, normals"):
        soft_angle_curves(flash.float(), n, masks)


def test_for_study_takes_the_models_declared_study_settings():
    layer = ScatteringFeatures.for_study("rh-gaussian")
    policy = study_policy("rh-gaussian")
    assert layer.settings.fixed == dict(policy.fixed) and "n" in layer.settings.fixed
    assert layer.settings.bounds == dict(policy.bounds)
    assert "n" not in layer.names
    assert ScatteringFeatures.for_study("rh-gaussian", fixed={}).settings.fixed == {}


def test_soft_curves_in_bands_of_rows_match_one_piece_and_keep_gradients(monkeypatch):
    import torchskin.layers.soft_curves as sc

    g = torch.Generator().manual_seed(3)
    flash = torch.rand(1, 2, 9, 6, generator=g, dtype=torch.float64)
    n = torch.randn(1, 3, 9, 6, generator=g, dtype=torch.float64)
    n[:, 2] = n[:, 2].abs()
    masks = torch.rand(1, 2, 9, 6, generator=g, dtype=torch.float64)
    whole = soft_angle_curves(flash, n, masks, bins=5, max_angle=80.0)
    monkeypatch.setattr(sc, "CHUNK_VALUES", 5 * 6 * 2)            # bands of 2 rows
    banded = soft_angle_curves(flash, n, masks, bins=5, max_angle=80.0)
    torch.testing.assert_close(banded.radiance, whole.radiance)
    torch.testing.assert_close(banded.count, whole.count)
    f, nn_ = flash.clone().requires_grad_(), n.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: soft_angle_curves(a, b, masks, bins=5, max_angle=80.0).radiance,
                                    (f, nn_))


def test_curve_scale_does_not_change_the_fit_in_float32_under_max_and_the_transformer():
    from torchskin.layers import ScatteringParameterTransformer

    theta, y, _ = _reference_curves()
    for normalization in ("scale", "max"):
        settings = FitSettings(normalization=normalization, fixed={"n": 1.4})
        for dtype in (torch.float32, torch.float64):
            p = scattering_features(y[:2].to(dtype), theta.to(dtype), settings=settings)
            tiny, info = scattering_features((y[:2] * 1e-30).to(dtype), theta.to(dtype), settings=settings,
                                             return_info=True)
            err = float((tiny - p).abs().max())
            print(normalization, dtype, f"max |Δ| {err:.1e}", list(info.status))
            assert list(info.status) == ["converged"] * 2
            # rounding of the rescaled data can end the two solves an iteration apart, each within the
            # tolerance (steps of 1e-9 of the unit box, along a flat direction): measured ≤ 1.2e-8 in float64
            assert err < (1e-4 if dtype == torch.float32 else 5e-8)
    tr = ScatteringParameterTransformer(theta=theta.numpy(), parameters=("slope", "beta"), fixed={"n": 1.4})
    X = y[:2].numpy()
    assert abs(tr.fit_transform(X * 1e-30) - tr.fit_transform(X)).max() < 1e-8


@pytest.mark.slow
def test_newton_finish_reaches_the_levenberg_marquardt_optimum(monkeypatch):
    # the default solve hands slow curves to Newton's method after NEWTON_AFTER iterations; a
    # Levenberg–Marquardt run alone with a large cap is the reference
    import sys

    theta, y = noisy_flash_curves(96)
    settings = dict(bounds={"slope": (0.01, 2.0)}, fixed={"n": 1.38})
    sf = sys.modules["torchskin.fitting.converge"]
    # switched early, so that the curves this sample holds that are slow to finish reach Newton's method
    after = 15
    monkeypatch.setattr(sf, "NEWTON_AFTER", after)
    fast, info = scattering_features(y, theta, settings=FitSettings(**settings), return_info=True)
    monkeypatch.setattr(sf, "NEWTON_AFTER", 2000)
    slow, ref = scattering_features(y, theta, settings=FitSettings(**settings, max_iter=2000), return_info=True)
    err = float((fast - slow).abs().max())
    reached = info.iterations > after
    finished = float((info.iterations[reached] <= after + sf.NEWTON_ITER).float().mean())
    taken, alone = int(info.iterations[reached].sum()), int(ref.iterations[reached].sum())
    print(f"max |Δparam| {err:.1e}; {int(reached.sum())} curves reached Newton's method, {finished:.0%} of them "
          f"finished there; their iterations {taken} against {alone} with Levenberg–Marquardt alone")
    assert bool(info.converged.all()) and bool(ref.converged.all())
    # measured: 30–32 curves, 94–97 % of them finished by Newton's steps, in 0.90–1.03 times the iterations
    # Levenberg–Marquardt alone takes (1 or 2 torch threads)
    assert int(reached.sum()) >= 10 and finished > 0.6
    assert taken < 1.15 * alone
    assert err < 1e-4


def test_projected_objective_is_the_full_loss_minimized_over_beta():
    from torchskin.fitting.objective import Objective
    from torchskin.fitting.projection import ProjectedObjective, projectable

    theta, y = noisy_flash_curves(4)
    settings = FitSettings(bounds={"slope": (0.01, 2.0)})
    fitted = scattering_features(y, theta, settings=settings)                 # (slope, β, n, a), β inside
    y = torch.cat([y, y])
    model = build_model("absorptive-exponential", batch_shape=(8,), dtype=torch.float64)
    data = Measurements(theta, theta, torch.full_like(theta, PI), y)
    full = Objective(model, data, settings.space(like=y), "scale")
    assert projectable(full) and not projectable(Objective(model, data, settings.space(like=y), "max"))
    proj = ProjectedObjective(full)
    assert proj.space.names == ("slope", "n", "absorption")
    # curves 0–3 at their fitted optimum; 4–7 at points where the best β sits on a bound of the cone
    other = torch.tensor([[0.3, 1.4, 0.2], [0.5, 1.4, 0.2], [0.8, 1.4, 0.2], [0.2, 1.4, 0.2]], dtype=torch.float64)
    points = torch.cat([fitted[:, [0, 2, 3]], other])
    x = {n: points[:, j:j + 1] for j, n in enumerate(proj.space.names)}
    projected = proj.loss(x)[:, 0]
    beta = proj.beta(x, 0.5)
    betas = torch.linspace(0.01, 1.0, 2001, dtype=torch.float64)
    grid = full.loss({**{k: v.expand(8, 2001) for k, v in x.items()}, "beta": betas.expand(8, 2001)}).amin(1)
    print(f"projected {projected.tolist()}\nβ-grid min {grid.tolist()}\nβ {beta[:, 0].tolist()}")
    assert bool((projected <= grid * (1 + 1e-12)).all()) and bool((grid - projected <= 1e-4 * grid).all())
    torch.testing.assert_close(full.loss({**x, "beta": beta})[:, 0], projected, rtol=1e-10, atol=0)
    torch.testing.assert_close(beta[:4, 0], fitted[:, 1], atol=1e-6, rtol=0)
    assert bool(((beta[4:, 0] == 0.01) | (beta[4:, 0] == 1.0)).all())


def test_a_curve_s_fit_does_not_depend_on_the_rest_of_the_batch():
    # the solver's per-curve state (damping, cached normal equations, the steps its extrapolation
    # compares) must not change with which other curves are still moving
    theta, y = noisy_flash_curves(48)
    layer = ScatteringFeatures(bounds={"slope": (0.01, 2.0)})
    alone = torch.cat([layer(y[i:i + 6], theta) for i in range(0, 48, 6)])
    assert torch.equal(layer(y, theta), alone)
    assert torch.equal(layer(y.flip(0), theta).flip(0), alone)


def test_transformer_and_soft_curves_default_to_the_protocols_bin_centres():
    """Without angles the transformer reads its K features at the centres of K equal bins over 0–70°,
    the angles the sweep and the soft curves use, not at the end-points."""
    X = np.full((2, 35), 0.5)
    theta = ScatteringParameterTransformer("oren-nayar").fit(X).theta_
    np.testing.assert_allclose(theta, bin_centers().numpy(), rtol=0, atol=1e-15)
    assert math.degrees(theta[0]) == pytest.approx(1.0) and math.degrees(theta[-1]) == pytest.approx(69.0)
    n = torch.zeros(1, 3, 4, 4, dtype=torch.float64)
    n[:, 2] = 1.0
    curves = soft_angle_curves(torch.ones(1, 1, 4, 4, dtype=torch.float64), n, torch.ones(1, 1, 4, 4))
    torch.testing.assert_close(curves.theta, torch.as_tensor(theta), rtol=0, atol=1e-15)
