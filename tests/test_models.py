import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.autograd import gradcheck

from conftest import DEVICES
from torchskin.models import (AbsorptiveRaghebHancock, JensenDiffuse, OrenNayar, RaghebHancock,
                              absorptive_radiance, available_models, build_model, jensen_radiance,
                              lambertian_radiance, oren_nayar_radiance, ragheb_hancock_radiance, reference)
from torchskin.models.parameters import to_free, to_physical

ALL = ("lambertian", "oren-nayar", "jensen", "rh-gaussian", "rh-exponential",
       "absorptive-gaussian", "absorptive-exponential")
HALF_PI = math.pi / 2


def _angles(k=40, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    ti = torch.rand(k, generator=g, dtype=dtype) * HALF_PI
    ts = torch.rand(k, generator=g, dtype=dtype) * HALF_PI
    ps = torch.rand(k, generator=g, dtype=dtype) * 2 * math.pi
    # the special directions: normal incidence, grazing, specular, retro
    ti[:4] = torch.tensor([0.0, HALF_PI, 0.6, 0.6], dtype=dtype)
    ts[:4] = torch.tensor([0.3, HALF_PI, 0.6, 0.6], dtype=dtype)
    ps[:4] = torch.tensor([1.0, 0.0, 0.0, math.pi], dtype=dtype)
    return ti, ts, ps


def test_registry_has_every_model():
    assert set(ALL) <= set(available_models())
    for name in ALL:
        m = build_model(name, batch_shape=(3, 2))
        assert m.registry_name == name
        assert all(v.shape == (3, 2) for v in m.physical().values())
    with pytest.raises(KeyError, match="unknown model"):
        build_model("phong")


def test_parameter_metadata():
    assert AbsorptiveRaghebHancock.parameter_names() == ("slope", "sub_slope", "beta", "n", "absorption")
    assert OrenNayar.units()["roughness"] == "rad"
    assert RaghebHancock.bounds()["beta"] == (0.0, 1.0)
    assert JensenDiffuse.defaults()["eta"] == 1.3
    m = AbsorptiveRaghebHancock("exponential", tie_slopes=True)
    assert m.free_names() == ("slope", "beta", "n", "absorption")
    assert AbsorptiveRaghebHancock("gaussian", tie_slopes=False).free_names()[1] == "sub_slope"


@pytest.mark.parametrize("bound_map", ["sigmoid", "sin"])
def test_reparameterization_round_trip_and_bounds_exact(bound_map):
    x = torch.tensor([0.0, 0.25, 0.5, 1.0], dtype=torch.float64)
    torch.testing.assert_close(to_physical(to_free(x, 0.0, 1.0, bound_map), 0.0, 1.0, bound_map), x)
    for u in (-1e6, 1e6):
        v = to_physical(torch.tensor(u), 0.12, 4.1, bound_map)
        assert torch.tensor(0.12) <= v <= torch.tensor(4.1)
    assert float(to_physical(to_free(torch.tensor(0.0), 0.0, 1.0, bound_map), 0.0, 1.0, bound_map)) == 0.0
    assert float(to_physical(to_free(torch.tensor(1.0), 0.0, 1.0, bound_map), 0.0, 1.0, bound_map)) == 1.0
    with pytest.raises(ValueError, match="bound_map"):
        to_physical(torch.tensor(0.0), 0.0, 1.0, "tanh")
    with pytest.raises(ValueError, match="bound_map"):
        build_model("lambertian", bound_map="tanh")


def test_interface_from_the_issue():
    m = AbsorptiveRaghebHancock(correlation="exponential", batch_shape=(4, 3), tie_slopes=True)
    m.set(slope=0.15, beta=0.66, n=1.37, absorption=0.25)
    p = m.physical()
    assert set(p) == {"slope", "sub_slope", "beta", "n", "absorption"}
    assert all(v.shape == (4, 3) for v in p.values())
    torch.testing.assert_close(p["sub_slope"], p["slope"])
    ti, ts, ps = _angles(198, torch.float32)
    assert m(ti, ts, ps).shape == (4, 3, 198)
    assert m(ti.expand(4, 3, 198), ts, ps).shape == (4, 3, 198)


def test_set_refuses_bad_values():
    m = AbsorptiveRaghebHancock("gaussian", batch_shape=(2,))
    with pytest.raises(ValueError, match="absorption"):
        m.set(absorption=1.5)
    with pytest.raises(ValueError, match="sub_slope"):
        m.set(sub_slope=0.3)
    with pytest.raises(ValueError, match="batch_shape"):
        m.set(beta=torch.ones(3) * 0.5)
    with pytest.raises(ValueError, match="beta"):
        m.set(beta=float("nan"))
    with pytest.raises(KeyError, match="albedo"):
        m.set(albedo=0.3)


def test_forward_refuses_bad_angles():
    m = RaghebHancock("gaussian", batch_shape=(2,))
    ti, ts, ps = _angles(5, torch.float32)
    with pytest.raises(ValueError, match="theta_s"):
        m(ti, ts + 2.0, ps)
    with pytest.raises(ValueError, match="theta_i"):
        m(torch.full((5,), float("nan")), ts, ps)
    with pytest.raises(ValueError, match="batch_shape"):
        m(torch.zeros(3, 5), ts, ps)
    with pytest.raises(ValueError, match="correlation"):
        RaghebHancock("lorentzian")


def test_absorption_zero_is_rh_bit_for_bit():
    ti, ts, ps = _angles(200)
    for corr in ("gaussian", "exponential"):
        a = AbsorptiveRaghebHancock(corr, batch_shape=(3,), dtype=torch.float64)
        r = RaghebHancock(corr, batch_shape=(3,), dtype=torch.float64)
        vals = dict(slope=torch.tensor([0.15, 0.5, 2.0]), beta=torch.tensor([0.1, 0.66, 1.0]), n=1.37)
        a.set(absorption=0.0, **vals)
        r.set(**vals)
        assert torch.equal(a(ti, ts, ps), r(ti, ts, ps))
        assert torch.equal(absorptive_radiance(ti, ts, ps, 0.3, 0.9, 0.5, 1.4, 0.0, corr),
                           ragheb_hancock_radiance(ti, ts, ps, 0.3, 0.9, 0.5, 1.4, corr))


def test_oren_nayar_zero_roughness_is_lambert():
    ti, ts, ps = _angles(200)
    torch.testing.assert_close(oren_nayar_radiance(ti, ts, ps, 0.0, 0.7), lambertian_radiance(ti, ts, ps, 0.7),
                               rtol=0, atol=0)


@pytest.mark.parametrize("corr", ["gaussian", "exponential"])
def test_beta_zero_is_surface_term(corr):
    ti, ts, ps = _angles(100)
    got = ragheb_hancock_radiance(ti, ts, ps, 0.4, 1.1, 0.0, 1.5, corr)
    vx = torch.sin(ti) - torch.sin(ts) * torch.cos(ps)
    vy = -torch.sin(ts) * torch.sin(ps)
    vz = -(torch.cos(ti) + torch.cos(ts))
    q = (vx ** 2 + vy ** 2) / vz ** 2
    f = torch.exp(-q / (4 * 0.16)) if corr == "gaussian" else (1 + q / 0.16) ** -1.5
    want = torch.cos(ti) / vz ** 2 * f / 0.16
    ok = vz.abs() > 1e-3
    torch.testing.assert_close(got[ok], want[ok])


@pytest.mark.parametrize("corr", ["gaussian", "exponential"])
def test_layered_matches_numpy_reference(corr):
    ti, ts, ps = _angles(300)
    keep = (ti < 1.55) & (ts < 1.55)
    ti, ts, ps = ti[keep], ts[keep], ps[keep]
    for a in (0.0, 0.4, 1.0):
        got = absorptive_radiance(ti, ts, ps, 0.3, 0.8, 0.6, 1.45, a, corr).numpy()
        want = reference.layered(ti.numpy(), ts.numpy(), ps.numpy(), 0.3, 0.8, 0.6, 1.45, a, corr)
        np.testing.assert_allclose(got, want, rtol=1e-9)


def test_comparison_models_match_numpy_reference():
    ti, ts, ps = _angles(300)
    keep = (ti < 1.55) & (ts < 1.55)
    ti, ts, ps = ti[keep], ts[keep], ps[keep]
    a = (ti.numpy(), ts.numpy(), ps.numpy())
    np.testing.assert_allclose(oren_nayar_radiance(ti, ts, ps, 0.6, 0.8).numpy(), reference.oren_nayar(*a, 0.6, 0.8),
                               rtol=1e-9)
    np.testing.assert_allclose(jensen_radiance(ti, ts, ps, 0.7, 0.2, 1.4).numpy(), reference.jensen(*a, 0.7, 0.2, 1.4),
                               rtol=1e-9)


def test_absorption_decreases_radiance_monotonically():
    ti, ts, ps = _angles(100)
    a = torch.linspace(0, 1, 21, dtype=torch.float64).unsqueeze(-1)
    L = absorptive_radiance(ti, ts, ps, 0.3, 0.3, 0.8, 1.37, a, "exponential")
    assert torch.all(L[1:] <= L[:-1])
    strict = torch.cos(ti) > 0.1
    assert torch.all(L[1:, strict] < L[:-1, strict])


def test_exponential_peaks_near_specular():
    # Figure 3.6: for the Exponential variant the peak sits very close to θ_s = θ_i
    ts = torch.linspace(0, HALF_PI, 901, dtype=torch.float64)
    for ti in (0.3, 0.6):
        L = absorptive_radiance(ti, ts, 0.0, 0.15, 0.95, 0.66, 1.37, 0.25, "exponential")
        assert abs(float(ts[L.argmax()]) - ti) < 0.03


@pytest.mark.parametrize("name", ALL)
def test_broadcast_equals_loop(name):
    torch.manual_seed(1)
    m = build_model(name, batch_shape=(3, 2), dtype=torch.float64)
    with torch.no_grad():
        for p in m.parameters():
            p.uniform_(-1.5, 1.5)
    ti, ts, ps = _angles(30)
    batched = m(ti, ts, ps)
    phys = m.physical()
    for i in range(3):
        for j in range(2):
            single = build_model(name, dtype=torch.float64)
            single.set(**{k: phys[k][i, j] for k in single.free_names()})
            torch.testing.assert_close(batched[i, j], single(ti, ts, ps).squeeze(0) if single(ti, ts, ps).dim() > 1
                                       else single(ti, ts, ps), rtol=1e-12, atol=0)


def _bound_settings(cls, which):
    return {s.name: (s.lower if which == "lower" else s.upper) for s in cls.specs}


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("where", ["interior", "lower", "upper"])
@pytest.mark.parametrize("bound_map", ["sigmoid", "sin"])
def test_gradcheck_models(name, where, bound_map):
    m = build_model(name, batch_shape=(2,), dtype=torch.float64, bound_map=bound_map)
    if where == "interior":
        with torch.no_grad():
            for p in m.parameters():
                p.copy_(torch.tensor([-0.4, 0.7]))
    elif bound_map == "sin":  # the bounds themselves, at finite raw values
        m.set(**{k: v for k, v in _bound_settings(type(m), where).items() if k in m.free_names()})
    else:  # the sigmoid saturates on its bounds (zero gradient there): 1e-4 of the range inside them
        with torch.no_grad():
            for p in m.parameters():
                p.fill_(-9.2 if where == "lower" else 9.2)
    ti, ts, ps = _angles(12)
    raws = tuple(m.parameters())
    bounds = m.fit_bounds()

    def f(*r):
        for p, v in zip(m.parameters(), r):
            p.data = v
        params = {k: v.unsqueeze(-1) for k, v in m.complete(
            {s.name: to_physical(v, *bounds[s.name], bound_map) for s, v in zip(m.free_specs(), r)}).items()}
        from torchskin.models import Directions
        return m.evaluate(params, Directions.from_angles(ti, ts, ps))

    inputs = tuple(r.detach().clone().requires_grad_() for r in raws)
    assert gradcheck(f, inputs, eps=1e-7, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("corr", ["gaussian", "exponential"])
def test_gradcheck_wrt_angles_and_physical_params(corr):
    # θ = 0 is a domain edge (one-sided differences halve there); edges are covered below
    ti = torch.tensor([1e-3, 0.4, 0.6, 1.2], dtype=torch.float64, requires_grad=True)
    ts = torch.tensor([0.3, 0.6, 0.6, 1.4], dtype=torch.float64, requires_grad=True)
    ps = torch.tensor([1.0, 0.0, 0.01, 3.0], dtype=torch.float64, requires_grad=True)
    p = [torch.tensor(v, dtype=torch.float64, requires_grad=True) for v in (0.3, 0.7, 0.6, 1.4, 0.3)]
    assert gradcheck(lambda a, b, c, *q: absorptive_radiance(a, b, c, *q, correlation=corr), (ti, ts, ps, *p))


SPEC_FOR = {name: build_model(name).specs for name in ALL}


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(ALL), dtype=st.sampled_from([torch.float32, torch.float64]),
       angles=st.lists(st.tuples(st.floats(0, HALF_PI), st.floats(0, HALF_PI), st.floats(0, 2 * math.pi)),
                       min_size=1, max_size=8),
       raw=st.lists(st.floats(-10, 10), min_size=5, max_size=5))
def test_never_nan_or_inf(name, dtype, angles, raw):
    m = build_model(name, dtype=dtype)
    with torch.no_grad():
        for p, r in zip(m.parameters(), raw):
            p.fill_(r)
    a = torch.tensor(angles, dtype=dtype)
    L = m(a[:, 0], a[:, 1], a[:, 2])
    assert torch.isfinite(L).all() and (L >= 0).all()
    L.sum().backward()
    for p in m.parameters():
        assert torch.isfinite(p.grad).all()


@settings(max_examples=30, deadline=None)
@given(corr=st.sampled_from(["gaussian", "exponential"]),
       ti=st.sampled_from([0.0, 1e-8, 0.7, HALF_PI - 1e-7, HALF_PI]),
       ts=st.sampled_from([0.0, 1e-8, 0.7, HALF_PI - 1e-7, HALF_PI]),
       ps=st.sampled_from([0.0, 1e-8, math.pi]),
       which=st.sampled_from(["lower", "upper"]))
def test_angle_gradients_finite_at_edges(corr, ti, ts, ps, which):
    b = _bound_settings(AbsorptiveRaghebHancock, which)
    args = [torch.tensor(v, dtype=torch.float32, requires_grad=True) for v in (ti, ts, ps)]
    params = [torch.tensor(b[k], dtype=torch.float32, requires_grad=True)
              for k in ("slope", "sub_slope", "beta", "n", "absorption")]
    L = absorptive_radiance(*args, *params, correlation=corr)
    L.backward()
    assert torch.isfinite(L)
    assert all(torch.isfinite(t.grad) for t in args + params)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_device_and_dtype(device, dtype):
    m = build_model("absorptive-exponential", batch_shape=(2,), dtype=dtype, device=device)
    ti, ts, ps = (x.to(device=device, dtype=dtype) for x in _angles(10))
    L = m(ti, ts, ps)
    assert L.dtype == dtype and L.device.type == device
    ref = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)(*_angles(10))
    # column 1 is the doubly grazing corner, where float32 and float64 round cos(π/2) differently
    torch.testing.assert_close(L.double().cpu()[:, 2:], ref[:, 2:], rtol=1e-4, atol=1e-5)
    assert torch.isfinite(L).all()


@pytest.mark.parametrize("tie_slopes", [False, True])
@pytest.mark.parametrize("name", ["absorptive-exponential", "rh-gaussian"])
def test_layered_stencil_equals_pointwise_evaluation(name, tie_slopes):
    from torchskin.models import Directions
    from torchskin.models.base import ScatteringModel

    m = build_model(name, dtype=torch.float64, tie_slopes=tie_slopes)
    d = Directions.from_angles(*_angles(20))
    params = {k: torch.tensor([[0.4], [0.9]], dtype=torch.float64) if k in ("slope", "sub_slope") else
              torch.tensor([[s.default], [s.default]], dtype=torch.float64) for k, s in
              ((s.name, s) for s in m.specs)}
    params["beta"] = params["beta"] + 0.2
    steps = {k: 1e-3 for k in m.free_names()}
    fast = m.evaluate_perturbed(params, d, steps)
    generic = ScatteringModel.evaluate_perturbed(m, params, d, steps)
    assert fast.shape == (2, 1 + len(steps), 20)
    torch.testing.assert_close(fast, generic, rtol=1e-12, atol=0)


def test_layered_model_evaluates_the_directions_it_is_given_when_it_keeps_their_terms():
    from torchskin.models import Directions, absorptive_radiance

    m = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)
    m.set(slope=torch.tensor([0.3, 0.8], dtype=torch.float64), absorption=0.4)
    p = {k: v.detach().unsqueeze(-1) for k, v in m.physical().items()}
    args = [p[k] for k in ("slope", "sub_slope", "beta", "n", "absorption")]
    ti, ts, ps = _angles(20)
    d, other = Directions.from_angles(ti, ts, ps), Directions.from_angles(ts, ti, ps)
    # the same directions again (their terms kept), then others, then the first again
    for dirs, angles in ((d, (ti, ts)), (d, (ti, ts)), (other, (ts, ti)), (d, (ti, ts))):
        assert torch.equal(m.evaluate(p, dirs), absorptive_radiance(*angles, ps, *args, "exponential"))
    # directions a gradient flows to: the gradient of every evaluation reaches the angles
    for _ in range(2):
        leaf = ti.clone().requires_grad_(True)
        got = torch.autograd.grad(m.evaluate(p, Directions.from_angles(leaf, ts, ps)).sum(), leaf)[0]
        want = torch.autograd.grad(absorptive_radiance(leaf, ts, ps, *args, "exponential").sum(), leaf)[0]
        torch.testing.assert_close(got, want, rtol=1e-12, atol=0)
    # a gradient switched on for directions already kept reaches them through every term
    kept = Directions.from_angles(ti, ts, ps)
    m.evaluate(p, kept)
    kept.cos_i.requires_grad_(True)
    got = torch.autograd.grad(m.evaluate(p, kept).sum(), kept.cos_i)[0]
    fresh = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)
    want = torch.autograd.grad(fresh.evaluate(p, kept).sum(), kept.cos_i)[0]
    torch.testing.assert_close(got, want, rtol=1e-12, atol=0)
    # terms computed under inference mode are not kept for a later evaluation that autograd records
    with torch.inference_mode():
        m.evaluate(p, d)
    slope = p["slope"].clone().requires_grad_(True)
    assert torch.isfinite(torch.autograd.grad(m.evaluate({**p, "slope": slope}, d).sum(), slope)[0]).all()


@pytest.mark.skipif(not any(__import__("shutil").which(c) for c in ("gcc", "cc", "clang")),
                    reason="torch.compile's CPU backend needs a C compiler")
@pytest.mark.slow
def test_fused_matches_eager_values_and_gradients():
    eager = build_model("absorptive-exponential", batch_shape=(8,), dtype=torch.float32)
    with torch.no_grad():
        for p in eager.parameters():
            p.uniform_(-1.2, 1.2)
    fused = build_model("absorptive-exponential", batch_shape=(8,), dtype=torch.float32)
    fused.load_state_dict(eager.state_dict())
    fused.fuse()
    ti, ts, ps = (x.float() for x in _angles(64))
    a, b = eager(ti, ts, ps), fused(ti, ts, ps)
    torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    a.sum().backward()
    b.sum().backward()
    for pa, pb in zip(eager.parameters(), fused.parameters()):
        torch.testing.assert_close(pb.grad, pa.grad, rtol=1e-4, atol=1e-5)
