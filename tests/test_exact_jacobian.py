"""The exact Jacobian of the fit residuals (forward-mode AD) against central differences, for every model."""
import math

import pytest
import torch
from torch.autograd import forward_ad

from torchskin.fitting import fit
from torchskin.fitting.levenberg_marquardt import jacobian_step
from torchskin.fitting.objective import Objective
from torchskin.fitting.space import SearchSpace
from torchskin.fitting.uncertainty import standard_errors
from torchskin.measurements import Measurements
from torchskin.models import available_models, build_model
from torchskin.models.oren_nayar import OrenNayar

LAYERED = tuple(n for n in available_models() if n.startswith(("rh-", "absorptive-")))
K = 35


def _geometry(kind: str):
    """``(theta_i, theta_s, phi_s)`` ``(K,)`` of one kind of directions."""
    phi = torch.linspace(0.0, math.pi, K, dtype=torch.float64)
    if kind == "interior":
        return (torch.linspace(0.1, 1.2, K, dtype=torch.float64), torch.linspace(1.1, 0.2, K, dtype=torch.float64),
                phi)
    if kind == "normal":                                 # θ_i = 0, θ_s = 0 at the first bin
        ts = torch.linspace(0.0, 1.2, K, dtype=torch.float64)
        return torch.zeros(K, dtype=torch.float64), ts, phi
    if kind == "grazing":                                # 87°–89.5° in and out
        g = torch.linspace(math.radians(87.0), math.radians(89.5), K, dtype=torch.float64)
        return g, g.flip(0), phi
    raise ValueError(kind)


def _objective(name, kind, normalization="scale", fixed=None, curves=3, dtype=torch.float64, **model_kw):
    model = build_model(name, dtype=dtype, **model_kw)
    g = torch.Generator().manual_seed(7)
    rad = (0.5 + torch.rand((curves, K), generator=g, dtype=torch.float64)).to(dtype)
    angles = [a.to(dtype) for a in _geometry(kind)]
    space = SearchSpace.build(model, normalization, fixed=fixed)
    return Objective(model, Measurements(*angles, rad), space, normalization, dtype=dtype)


def _point(obj, where="interior", seed=3):
    """Free values ``(C, 1)``: random interior ones, or every curve on its lower/upper bounds."""
    g = torch.Generator().manual_seed(seed)
    out = {}
    for n in obj.space.names:
        lo, hi = obj.space.bounds[n]
        u = {"lower": torch.zeros((obj.C, 1), dtype=torch.float64),
             "upper": torch.ones((obj.C, 1), dtype=torch.float64),
             "interior": 0.1 + 0.8 * torch.rand((obj.C, 1), generator=g, dtype=torch.float64)}[where]
        out[n] = (lo + (hi - lo) * u).to(obj.dtype)
    return out


def _widths(obj):
    return torch.tensor([hi - lo for lo, hi in (obj.space.bounds[n] for n in obj.space.names)], dtype=obj.dtype)


STEPS = (1e-4, jacobian_step(torch.float64, central=True), 1e-6)    # difference steps, in the unit box


def _central(obj, x, step):
    return obj.residuals_and_jacobian(x, {n: step * (hi - lo) for n, (lo, hi) in obj.space.bounds.items()},
                                      central=True)


def _inward(obj, x, step, side):
    """One-sided second-order differences (−3 r(x) + 4 r(x ± h) − r(x ± 2h)) / (±2h), stepping into the box
    from the ``side`` ("lower": +h, "upper": −h) where the model may clamp outside it."""
    sign = 1.0 if side == "lower" else -1.0
    r0 = obj.residuals(x)
    cols = []
    for n, w in zip(obj.space.names, _widths(obj)):
        h = sign * step * float(w)
        r1, r2 = obj.residuals({**x, n: x[n] + h}), obj.residuals({**x, n: x[n] + 2 * h})
        cols.append((-3 * r0 + 4 * r1 - r2) / (2 * h))
    return r0, torch.stack(cols, -1)


def _assert_matches(obj, x, side=None):
    """The exact Jacobian against central differences (inward one-sided ones on a bound ``side``), each
    column in unit-box units, relative to the curve's largest entry (at least 1e-5 of its largest residual,
    for curves whose Jacobian vanishes). The differences' error, truncation against rounding, depends on the
    curvature, which grazing angles and the narrowest lobes raise: the best of :data:`STEPS` counts."""
    r, J = obj.residuals_and_exact_jacobian(x)
    assert J.shape == r.shape + (len(obj.space.names),)
    assert bool(torch.isfinite(J).all())
    w = _widths(obj)
    errors = []
    for step in STEPS:
        rc, Jc = _central(obj, x, step) if side is None else _inward(obj, x, step, side)
        assert torch.equal(r, rc)                                     # the same residuals, bit for bit
        scale = torch.maximum((Jc * w).abs().amax(dim=(-1, -2)), 1e-5 * r.abs().amax(-1))
        errors.append(((J - Jc) * w).abs().amax(dim=(-1, -2)) / scale.clamp_min(1e-300))     # (C, S)
    err = float(torch.stack(errors).amin(0).max())
    assert err < 1e-6, err                                     # measured ≤ 4e-7 for every model and geometry


@pytest.mark.parametrize("normalization", ("scale", "max", "none"))
@pytest.mark.parametrize("name", available_models())
def test_interior_points(name, normalization):
    obj = _objective(name, "interior", normalization)
    if not obj.space.names:
        pytest.skip("no free parameter")
    _assert_matches(obj, _point(obj))


@pytest.mark.parametrize("normalization", ("scale", "none"))
@pytest.mark.parametrize("where", ("lower", "upper"))
@pytest.mark.parametrize("name", available_models())
def test_at_the_bounds(name, where, normalization):
    obj = _objective(name, "interior", normalization)
    if not obj.space.names:
        pytest.skip("no free parameter")
    x = _point(obj, where)
    if normalization == "scale" and not bool(obj.predict(x).abs().amax(-1).gt(0).all()):
        # a prediction that vanishes (albedo 0) has no direction to scale: the "scale" residuals jump
        # there, from √w d to d's part orthogonal to the prediction's limit, and no difference quotient holds
        assert bool(torch.isfinite(obj.residuals_and_exact_jacobian(x)[1]).all())
        return
    _assert_matches(obj, x, where)


@pytest.mark.parametrize("kind", ("normal", "grazing"))
@pytest.mark.parametrize("name", available_models())
def test_normal_incidence_and_grazing_angles(name, kind):
    obj = _objective(name, kind)
    if not obj.space.names:
        pytest.skip("no free parameter")
    _assert_matches(obj, _point(obj))


@pytest.mark.parametrize("name", LAYERED)
def test_total_internal_reflection(name):
    # a layer of index n < 1 reflects totally from sin θ = n on: θ_i from 30° to 85° at n ∈ [0.80, 0.85]
    # crosses it (sin 53° = 0.80, sin 58° = 0.85); no bin lies within a degree of the edge
    theta = torch.linspace(math.radians(30.5), math.radians(85.5), 12, dtype=torch.float64)
    model = build_model(name, dtype=torch.float64, tie_slopes=False)
    space = SearchSpace.build(model, "scale")
    space = SearchSpace(space.names, {**space.bounds, "n": (0.80, 0.85)})      # below the fits' range of n
    rad = torch.ones((4, theta.numel()), dtype=torch.float64)
    obj = Objective(model, Measurements(theta, theta, torch.full_like(theta, math.pi), rad), space, "scale")
    x = _point(obj)
    x["n"] = torch.tensor([[0.805], [0.82], [0.835], [0.845]], dtype=torch.float64)
    inside = torch.sin(theta) > x["n"]
    assert bool(inside.any()) and bool((~inside).any())
    _assert_matches(obj, x)


@pytest.mark.parametrize("name", available_models())
def test_gradcheck_of_the_model_in_forward_mode(name):
    obj = _objective(name, "interior", curves=2)
    names = obj.space.names
    if not names:
        pytest.skip("no free parameter")
    x = _point(obj)

    def residuals(*values):
        return obj.residuals({n: v for n, v in zip(names, values)})

    inputs = tuple(x[n].clone().requires_grad_(True) for n in names)
    assert torch.autograd.gradcheck(residuals, inputs, check_forward_ad=True, check_backward_ad=False,
                                    check_batched_grad=False, atol=1e-6, rtol=1e-4)


def test_no_free_parameter_gives_an_empty_jacobian():
    obj = _objective("lambertian", "interior")
    r, J = obj.residuals_and_exact_jacobian({})
    assert J.shape == r.shape + (0,) and torch.equal(r, obj.residuals({}))


def test_fixed_untied_per_curve_angles_and_several_starts():
    obj = _objective("absorptive-exponential", "interior", fixed={"n": torch.tensor([1.3, 1.4, 1.5])})
    per_curve = Objective(obj.model, Measurements(*(a.expand(3, K).clone() for a in _geometry("interior")),
                                                  obj.D.clone()), obj.space, "scale")
    x = {n: v.expand(-1, 2).clone() for n, v in _point(obj).items()}      # two starts per curve
    x = {n: v + torch.tensor([0.0, 0.01], dtype=torch.float64) for n, v in x.items()}
    _assert_matches(obj, x)
    _assert_matches(per_curve, x)
    untied = _objective("absorptive-exponential", "interior", tie_slopes=False)
    assert "sub_slope" in untied.space.names
    _assert_matches(untied, _point(untied))


@pytest.mark.parametrize("name", LAYERED)
def test_the_layered_models_memo_is_left_as_it_was(name):
    obj = _objective(name, "interior")
    x = _point(obj)
    before = obj.residuals(x)
    obj.residuals_and_exact_jacobian(x)
    memo = obj.model.__dict__["_angle_memo"]
    assert memo[0] is obj.dirs
    for t in memo[1][0]:
        assert forward_ad.unpack_dual(t).tangent is None             # no dual number kept past its level
    assert torch.equal(obj.residuals(x), before)
    r, J = obj.residuals_and_exact_jacobian(x)
    r2, J2 = obj.residuals_and_exact_jacobian(x)
    assert torch.equal(J, J2) and torch.equal(r, before)


def test_float32_matches_float64():
    J = {}
    for dtype in (torch.float32, torch.float64):
        obj = _objective("absorptive-gaussian", "interior", dtype=dtype)
        J[dtype] = obj.residuals_and_exact_jacobian(_point(obj))[1]
    assert J[torch.float32].dtype == torch.float32
    scale = J[torch.float64].abs().amax()
    assert float((J[torch.float32].double() - J[torch.float64]).abs().max() / scale) < 1e-4


def test_standard_errors_exact_against_central_differences():
    obj = _objective("absorptive-exponential", "interior", curves=4)
    values = torch.cat([v for v in _point(obj).values()], -1)
    exact, cond = standard_errors(obj, values)
    central, cond_c = standard_errors(obj, values, exact=False)
    torch.testing.assert_close(exact, central, rtol=1e-5, atol=0)
    torch.testing.assert_close(cond, cond_c, rtol=1e-4, atol=0)


def test_fit_standard_errors_in_float32_from_the_exact_jacobian():
    theta = (torch.arange(K, dtype=torch.float64) + 0.5) * math.radians(2.0)
    m = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)
    m.set(slope=torch.tensor([0.3, 0.5]), beta=torch.tensor([0.4, 0.7]), absorption=torch.tensor([0.2, 0.3]))
    with torch.no_grad():
        y = m(theta, theta, torch.full_like(theta, math.pi))
    y = y * (1 + 0.02 * torch.randn(y.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64))
    data = Measurements(theta, theta, torch.full_like(theta, math.pi), y)
    r64 = fit("absorptive-exponential", data, normalization="scale", fixed={"n": 1.38})
    r32 = fit("absorptive-exponential", data.to(torch.float32), normalization="scale", fixed={"n": 1.38},
              dtype=torch.float32)
    for k in ("slope", "beta", "absorption"):
        ok = torch.isfinite(r64.stderr[k]) & ~r64.at_bound[k]
        assert bool(ok.any())
        ratio = (r32.stderr[k].double() / r64.stderr[k])[ok]
        assert torch.all((ratio > 0.95) & (ratio < 1.05)), (k, ratio)


def test_standard_errors_under_inference_mode_are_those_outside_it():
    # Trainer.predict runs in inference mode, which turns forward-mode AD off
    ti = torch.linspace(0.1, 1.2, 30, dtype=torch.float64)
    ts = torch.linspace(1.2, 0.1, 30, dtype=torch.float64)
    truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
    y = truth(ti, ts, torch.zeros(30, dtype=torch.float64)).detach()
    y = y * (1 + 0.01 * torch.sin(7 * ti))
    data = Measurements(ti, ts, torch.zeros(30, dtype=torch.float64), y)
    outside = fit("oren-nayar", data, normalization="none").stderr
    with torch.inference_mode():
        inside = fit("oren-nayar", data, normalization="none").stderr
    for name, se in outside.items():
        assert bool(torch.isfinite(se)) and torch.equal(inside[name], se), name


@pytest.mark.parametrize("detached", [("roughness", "albedo"), ("roughness",)])
def test_a_model_forward_mode_cannot_follow_gets_central_difference_errors_with_a_warning(monkeypatch, detached):
    ti = torch.linspace(0.1, 1.2, 30, dtype=torch.float64)
    ts = torch.linspace(1.2, 0.1, 30, dtype=torch.float64)
    truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
    y = truth(ti, ts, torch.zeros(30, dtype=torch.float64)).detach() * (1 + 0.01 * torch.sin(7 * ti))
    data = Measurements(ti, ts, torch.zeros(30, dtype=torch.float64), y)
    exact = fit("oren-nayar", data, normalization="none").stderr
    evaluate = OrenNayar.evaluate
    # a plugin model that leaves torch's graph (here: detaches its parameters) carries no tangents
    monkeypatch.setattr(OrenNayar, "evaluate", lambda self, p, d: evaluate(
        self, {k: v.detach() if k in detached else v for k, v in p.items()}, d))
    with pytest.warns(RuntimeWarning, match="OrenNayar: forward-mode AD carried no tangent.*central differences"):
        central = fit("oren-nayar", data, normalization="none").stderr
    for name, se in exact.items():
        assert bool(torch.isfinite(central[name])), name
        assert float(abs(central[name] / se - 1)) < 1e-6, (name, float(central[name]), float(se))
