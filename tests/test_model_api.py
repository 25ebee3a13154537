"""The model API that training builds on: live gradients, indexed evaluation, instance bounds,
freezing, configuration and serialization."""
import copy
import io
import json
import math
import shutil

import pytest
import torch
import yaml

from torchskin.models import (AbsorptiveRaghebHancock, ParameterSpec, ScatteringModel, StudyPolicy, available_models,
                              build_model, register_model, roughness_name, study_policy)

ALL = ("lambertian", "oren-nayar", "jensen", "rh-gaussian", "rh-exponential",
       "absorptive-gaussian", "absorptive-exponential")


def _angles(k, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(k, generator=g, dtype=dtype) * 1.4, torch.rand(k, generator=g, dtype=dtype) * 1.4,
            torch.rand(k, generator=g, dtype=dtype) * 2 * math.pi)


def _randomize(m, seed=0):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.rand(p.shape, generator=g, dtype=p.dtype) * 3 - 1.5)
    return m


# ---- 1. no dead gradients at the defaults -----------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_defaults_inside_bounds_with_live_gradient(name):
    m = build_model(name, dtype=torch.float64)
    phys = m.physical()
    for s in m.free_specs():
        assert s.lower < s.default < s.upper
        v = phys[s.name]
        assert v.item() == pytest.approx(s.default, rel=1e-12)
        (dv,) = torch.autograd.grad(v, getattr(m, f"raw_{s.name}"))
        # the sigmoid map's slope at the default, relative to the range: ≥ 8% for every parameter
        assert float(dv) / (s.upper - s.lower) > 0.08, s.name


def _raw_gradients(**kw):
    m = build_model("absorptive-exponential", batch_shape=(1,), dtype=torch.float64, **kw)
    data = build_model("absorptive-exponential", batch_shape=(1,), dtype=torch.float64,
                       slope=0.3, beta=0.6, n=1.5, absorption=0.6)
    ti, ts, ps = _angles(60)
    ((m(ti, ts, ps) - data(ti, ts, ps).detach()) ** 2).sum().backward()
    return {k: abs(getattr(m, f"raw_{k}").grad.item()) for k in m.free_names()}


def test_absorption_gradient_at_default_comparable_to_others():
    # the issue's symptom: absorption's default on its bound under the sine map, gradient ~1e-8 of the others'
    old = _raw_gradients(bound_map="sin", absorption=0.0)
    assert old["absorption"] < 1e-6 * max(old.values()), old
    new = _raw_gradients()
    assert new["absorption"] > 0.01 * max(new.values()), new


def _planted(values, name, k=100):
    truth = build_model(name, batch_shape=(len(values["slope"]),), dtype=torch.float64,
                        **{k_: torch.tensor(v) for k_, v in values.items()})
    ti, ts, ps = _angles(k)
    data = truth(ti, ts, ps).detach()

    def loss(m):
        r = (m(ti, ts, ps) - data) / data.amax(-1, keepdim=True)
        return (r * r).mean()

    return truth.physical(), loss


@pytest.mark.slow
@pytest.mark.parametrize("name", ["absorptive-exponential", "absorptive-gaussian"])
@pytest.mark.parametrize("bound_map", ["sigmoid", "sin"])
def test_lbfgs_from_defaults_recovers_planted_parameters(name, bound_map):
    # one curve at a time (L-BFGS couples the curves of a summed loss through its line search);
    # the thesis's Figure 3.6 values first, a slow valley for first-order methods
    planted = dict(slope=[0.15, 0.35, 0.3, 0.25], beta=[0.66, 0.7, 0.6, 0.5], n=[1.37, 1.45, 1.5, 1.6],
                   absorption=[0.4, 0.45, 0.1, 0.7])
    for i in range(4):
        truth, loss = _planted({k: v[i:i + 1] for k, v in planted.items()}, name)
        m = build_model(name, batch_shape=(1,), dtype=torch.float64, bound_map=bound_map)
        opt = torch.optim.LBFGS(m.parameters(), max_iter=100, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-15)

        def closure():
            opt.zero_grad()
            v = loss(m)
            v.backward()
            return v

        opt.step(closure)
        got = m.physical()
        for k in m.free_names():
            torch.testing.assert_close(got[k].detach(), truth[k], rtol=0, atol=1e-5, msg=f"curve {i}: {k}")


@pytest.mark.slow
def test_adam_from_defaults_recovers_planted_parameters():
    truth, loss = _planted(dict(slope=[0.35, 0.3, 0.4], beta=[0.7, 0.6, 0.55], n=[1.45, 1.5, 1.3],
                                absorption=[0.45, 0.1, 0.3]), "absorptive-exponential")
    m = build_model("absorptive-exponential", batch_shape=(3,), dtype=torch.float64)
    opt = torch.optim.Adam(m.parameters(), lr=0.1)
    for _ in range(400):
        opt.zero_grad()
        loss(m).backward()
        opt.step()
    got = m.physical()
    for k in m.free_names():
        torch.testing.assert_close(got[k].detach(), truth[k], rtol=0, atol=0.01, msg=k)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_value_on_a_bound_is_exact_finite_and_pinned(dtype):
    # a = 0 exactly (R–H) and β = 1 under the sigmoid: exact values from finite raws, zero gradient there
    m = build_model("absorptive-exponential", batch_shape=(2,), dtype=dtype, absorption=0.0, beta=1.0)
    assert torch.equal(m.physical()["absorption"], torch.zeros(2, dtype=dtype))
    assert torch.equal(m.physical()["beta"], torch.ones(2, dtype=dtype))
    assert all(torch.isfinite(p).all() for p in m.parameters())
    m(*_angles(10, dtype=dtype)).sum().backward()
    assert torch.equal(m.raw_absorption.grad, torch.zeros(2, dtype=dtype))
    assert torch.equal(m.raw_beta.grad, torch.zeros(2, dtype=dtype))
    assert all(torch.isfinite(p.grad).all() for p in m.parameters())


# ---- 2. indexed evaluation ------------------------------------------------------------------

INDEXES = {
    "long over dim 0": torch.tensor([1, 0, 1]),
    "per-pixel gather": (torch.tensor([0, 1, 1, 0, 1]), torch.tensor([2, 0, 1, 1, 2]), torch.tensor([3, 1, 0, 0, 2])),
    "slice": (slice(None), slice(1, 3)),
    "int": 1,
    "bool mask": torch.arange(24).reshape(2, 3, 4) % 5 == 0,
}


@pytest.mark.parametrize("name", ["absorptive-exponential", "oren-nayar", "jensen"])
@pytest.mark.parametrize("which", list(INDEXES) + ["ellipsis"])
def test_indexed_physical_equals_slice_of_full(name, which):
    index = INDEXES.get(which, (..., 2))
    m = _randomize(build_model(name, batch_shape=(2, 3, 4), dtype=torch.float64))
    full = m.physical()
    part = m.physical(index)
    want_shape = torch.empty(2, 3, 4)[index].shape
    for k in full:
        assert part[k].shape == want_shape
        torch.testing.assert_close(part[k], full[k][index], rtol=1e-15, atol=0)
        assert part[k].requires_grad


@pytest.mark.parametrize("which", list(INDEXES))
def test_indexed_forward_values_and_gradients(which):
    index = INDEXES[which]
    m = _randomize(build_model("absorptive-gaussian", batch_shape=(2, 3, 4), dtype=torch.float64))
    ti, ts, ps = _angles(7)
    full = m(ti, ts, ps).detach()
    part = m(ti, ts, ps, index=index)
    assert part.shape == full[index].shape
    torch.testing.assert_close(part, full[index], rtol=1e-14, atol=0)
    part.sum().backward()
    selected = torch.zeros(2, 3, 4, dtype=torch.bool)
    selected[index] = True
    for p in m.parameters():
        assert torch.equal(p.grad != 0, selected)


def test_indexed_gradients_skip_frozen_elements():
    m = _randomize(build_model("absorptive-exponential", batch_shape=(2, 3, 4), dtype=torch.float64))
    frozen = torch.zeros(2, 3, 4, dtype=torch.bool)
    frozen[0, 2, 3] = frozen[1, 1, 2] = True
    m.freeze("absorption", frozen)
    index = INDEXES["per-pixel gather"]
    m(*_angles(7), index=index).sum().backward()
    selected = torch.zeros(2, 3, 4, dtype=torch.bool)
    selected[index] = True
    assert torch.equal(m.raw_absorption.grad != 0, selected & ~frozen)
    assert torch.equal(m.raw_slope.grad != 0, selected)


def test_per_pixel_gather_with_per_pixel_angles():
    m = _randomize(build_model("rh-exponential", batch_shape=(2, 3, 4), dtype=torch.float64))
    idx = INDEXES["per-pixel gather"]
    ti, ts, ps = (a.reshape(5, 7) for a in _angles(35))
    got = m(ti, ts, ps, index=idx)
    assert got.shape == (5, 7)
    for p in range(5):
        one = m(ti[p], ts[p], ps[p])[idx[0][p], idx[1][p], idx[2][p]]
        torch.testing.assert_close(got[p], one, rtol=1e-14, atol=0)


def test_index_errors():
    m = build_model("lambertian", batch_shape=(2, 3))
    with pytest.raises(IndexError, match="index"):
        m.physical(torch.tensor([5]))
    with pytest.raises(IndexError, match="index"):
        m.physical((0, 0, 0))
    with pytest.raises(ValueError, match="batch_shape"):
        m(torch.zeros(4, 5), torch.zeros(4, 5), torch.zeros(4, 5), index=torch.tensor([0, 1]))


# ---- 3. per-instance bounds and freezing -------------------------------------------------

def test_fit_bounds_default_and_narrowed():
    m = build_model("absorptive-exponential", batch_shape=(3,), dtype=torch.float64)
    assert m.fit_bounds() == {k: AbsorptiveRaghebHancock.bounds()[k] for k in m.free_names()}
    before = m.physical()
    m.set_bounds(beta=(0.2, 0.9), absorption=[0.1, 0.6])
    assert m.fit_bounds()["beta"] == (0.2, 0.9) and m.fit_bounds()["absorption"] == (0.1, 0.6)
    after = m.physical()
    for k in before:
        torch.testing.assert_close(after[k], before[k], rtol=1e-12, atol=0)
    with torch.no_grad():  # any raw value now maps inside the narrowed range
        m.raw_beta.copy_(torch.tensor([-50.0, 0.0, 50.0]))
    b = m.physical()["beta"]
    assert bool((b >= 0.2).all() and (b <= 0.9).all())
    with pytest.raises(ValueError, match=r"beta: expected values in \[0.2, 0.9\]"):
        m.set(beta=0.95)
    m.set_bounds(beta=None)
    assert m.fit_bounds()["beta"] == (0.0, 1.0)
    torch.testing.assert_close(m.physical()["beta"], b)


def test_set_bounds_errors_and_clamp():
    m = build_model("rh-gaussian", batch_shape=(2,), beta=torch.tensor([0.3, 0.8]))
    with pytest.raises(ValueError, match="within the class bounds"):
        m.set_bounds(n=(0.9, 2.0))
    with pytest.raises(ValueError, match="lo < hi"):
        m.set_bounds(n=(1.6, 1.2))
    with pytest.raises(ValueError, match="pair"):
        m.set_bounds(n=1.5)
    with pytest.raises(ValueError, match="sub_slope: follows slope"):
        m.set_bounds(sub_slope=(0.1, 1.0))
    with pytest.raises(KeyError, match="absorption"):
        m.set_bounds(absorption=(0.0, 0.5))
    with pytest.raises(ValueError, match="1 current value"):
        m.set_bounds(beta=(0.4, 0.9))
    assert m.fit_bounds()["beta"] == (0.0, 1.0)  # nothing changed by the refused call
    m.set_bounds(beta=(0.4, 0.9), clamp=True)
    torch.testing.assert_close(m.physical()["beta"], torch.tensor([0.4, 0.8]))


def test_constructor_bounds_and_start_inside_them():
    m = build_model("absorptive-gaussian", bounds={"absorption": (0.5, 0.9)}, dtype=torch.float64)
    assert m.physical()["absorption"].item() == pytest.approx(0.7)  # the default 0.25 lies outside
    with pytest.raises(ValueError, match="absorption"):
        build_model("absorptive-gaussian", bounds={"absorption": (0.5, 0.9)}, absorption=0.3)


@pytest.mark.parametrize("optimizer", ["adam", "sgd-momentum", "lbfgs"])
def test_frozen_elements_unchanged_bit_for_bit(optimizer):
    m = _randomize(build_model("absorptive-exponential", batch_shape=(2, 3), dtype=torch.float64))
    mask = torch.tensor([[True, False, True], [False, False, True]])
    m.freeze("beta", mask).freeze("n")
    assert torch.equal(m.frozen()["beta"], mask)
    assert bool(m.frozen()["n"].all()) and not bool(m.frozen()["slope"].any())
    before = {k: v.detach().clone() for k, v in m.physical().items()}
    ti, ts, ps = _angles(30)
    target = 1.2 * m(ti, ts, ps).detach()
    opt = {"adam": lambda p: torch.optim.Adam(p, lr=0.05),
           "sgd-momentum": lambda p: torch.optim.SGD(p, lr=0.01, momentum=0.9),
           "lbfgs": lambda p: torch.optim.LBFGS(p, max_iter=5)}[optimizer](m.parameters())

    def closure():
        opt.zero_grad()
        v = ((m(ti, ts, ps) - target) ** 2).mean()
        v.backward()
        return v

    for _ in range(3):
        opt.step(closure)
    assert torch.equal(m.raw_beta.grad[mask], torch.zeros(3, dtype=torch.float64))
    after = m.physical()
    assert torch.equal(after["beta"][mask], before["beta"][mask])
    assert bool((after["beta"][~mask] != before["beta"][~mask]).all())
    assert torch.equal(after["n"], before["n"])
    assert bool((after["slope"] != before["slope"]).all())


def test_freeze_unfreeze_and_errors():
    m = build_model("rh-exponential", batch_shape=(2, 3))
    m.freeze("beta", torch.tensor([True, False, False]))  # broadcast over the first dim
    m.freeze("beta", torch.tensor([[False, True, False], [False, False, False]]))
    assert m.frozen()["beta"].tolist() == [[True, True, False], [True, False, False]]
    m.unfreeze("beta", torch.tensor([[True, False, False], [False, False, False]]))
    assert m.frozen()["beta"].tolist() == [[False, True, False], [True, False, False]]
    m.unfreeze("beta")
    assert not bool(m.frozen()["beta"].any()) and "frozen_beta" not in m.state_dict()
    with pytest.raises(ValueError, match="sub_slope: follows slope"):
        m.freeze("sub_slope")
    with pytest.raises(KeyError, match="albedo"):
        m.freeze("albedo")
    with pytest.raises(TypeError, match="mask: expected a bool"):
        m.freeze("n", torch.ones(2, 3))
    with pytest.raises(ValueError, match="mask: shape"):
        m.freeze("n", torch.ones(4, dtype=torch.bool))


# ---- 4. configuration and serialization ----------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_config_round_trip(name):
    kw = {"tie_slopes": False} if name.startswith(("rh", "absorptive")) else {}
    m = _randomize(build_model(name, batch_shape=(2, 3), dtype=torch.float64, bound_map="sin", **kw))
    first = m.free_names()[0]
    lo, hi = m.fit_bounds()[first]
    m.set_bounds(**{first: (lo + 0.1 * (hi - lo), hi)}, clamp=True)
    m.freeze(m.free_names()[-1], torch.tensor([True, False, True]))
    cfg = m.config()
    assert cfg["name"] == name and cfg["batch_shape"] == [2, 3] and cfg["bound_map"] == "sin"
    assert cfg["frozen"] == [m.free_names()[-1]] and list(cfg["bounds"]) == [first]
    if kw:
        assert cfg["tie_slopes"] is False and cfg["correlation"] == name.split("-")[1]
    assert json.loads(json.dumps(cfg)) == cfg
    assert yaml.safe_load(yaml.safe_dump(cfg)) == cfg
    rebuilt = build_model(**json.loads(json.dumps(cfg)), dtype=torch.float64)
    rebuilt.load_state_dict(m.state_dict())
    assert rebuilt.config() == cfg
    ti, ts, ps = _angles(20)
    assert torch.equal(rebuilt(ti, ts, ps), m(ti, ts, ps))
    for k, v in m.frozen().items():
        assert torch.equal(rebuilt.frozen()[k], v)


def test_state_dict_decides_what_is_frozen():
    src = build_model("jensen", batch_shape=(3,)).freeze("eta", torch.tensor([False, True, False]))
    plain = build_model("jensen", batch_shape=(3,))
    plain.load_state_dict(src.state_dict())
    assert torch.equal(plain.frozen()["eta"], src.frozen()["eta"])
    frozen_all = build_model("jensen", batch_shape=(3,), frozen=["sigma_a", "eta"])
    frozen_all.load_state_dict(src.state_dict())
    assert frozen_all.config()["frozen"] == ["eta"]
    assert torch.equal(frozen_all.frozen()["eta"], src.frozen()["eta"])


def test_config_defaults_and_correlation_mismatch():
    cfg = build_model("absorptive-gaussian", batch_shape=(4,)).config()
    assert cfg == {"name": "absorptive-gaussian", "batch_shape": [4], "correlation": "gaussian",
                   "tie_slopes": True, "bound_map": "sigmoid", "bounds": {}, "frozen": []}
    with pytest.raises(ValueError, match="correlation"):
        build_model("rh-gaussian", correlation="exponential")


def test_torch_save_load_and_deepcopy():
    m = _randomize(build_model("absorptive-exponential", batch_shape=(3,), dtype=torch.float64))
    m.freeze("n", torch.tensor([True, False, False]))
    buf = io.BytesIO()
    torch.save(m, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=False)
    ti, ts, ps = _angles(12)
    assert torch.equal(loaded(ti, ts, ps), m(ti, ts, ps))
    assert torch.equal(loaded.frozen()["n"], m.frozen()["n"])
    assert torch.equal(copy.deepcopy(m)(ti, ts, ps), m(ti, ts, ps))


@pytest.mark.skipif(not any(shutil.which(c) for c in ("gcc", "cc", "clang")),
                    reason="torch.compile's CPU backend needs a C compiler")
@pytest.mark.slow
def test_torch_save_load_of_a_fused_model():
    eager = _randomize(build_model("absorptive-exponential", batch_shape=(4,), dtype=torch.float32))
    ti, ts, ps = (a.float() for a in _angles(16))
    want = eager(ti, ts, ps)
    m = copy.deepcopy(eager).fuse()  # compiled once, by the loaded copy's first call
    buf = io.BytesIO()
    torch.save(m, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=False)
    assert loaded.fused and loaded.config() == m.config()
    torch.testing.assert_close(loaded(ti, ts, ps), want, rtol=1e-5, atol=1e-6)
    state = io.BytesIO()
    torch.save(m.state_dict(), state)
    state.seek(0)
    fresh = build_model(**m.config(), dtype=torch.float32)
    fresh.load_state_dict(torch.load(state))
    torch.testing.assert_close(fresh(ti, ts, ps), want, rtol=1e-5, atol=1e-6)


def test_study_attributes_are_the_thesis_set_up():
    """Each model declares what it means to the face study (thesis §5.2, conventions: Faces and age), within its bounds."""
    assert [roughness_name(m) for m in ALL if m != "lambertian"] == [
        "roughness", "sigma_s", "slope", "slope", "slope", "slope"]
    with pytest.raises(ValueError, match="'lambertian' has no roughness"):
        roughness_name("lambertian")
    with pytest.raises(KeyError, match="unknown model"):
        roughness_name("lambert")
    for name in ALL:
        m, policy = build_model(name), study_policy(name)
        for k, (lo, hi) in policy.bounds.items():
            assert m.bounds()[k][0] <= lo < hi <= m.bounds()[k][1], (name, k)
        assert set(policy.fixed) <= set(m.free_names())
    assert study_policy("absorptive-gaussian").bounds["slope"] == (0.01, 2.0)
    assert study_policy("rh-gaussian").bounds["slope"] == (0.01, 4.0)
    assert study_policy("oren-nayar").bounds["roughness"] == (0.0, math.pi)
    # one held n for every layered model, and each absorptive model contains its R–H model
    assert {study_policy(m).fixed["n"] for m in ALL if "-" in m and m != "oren-nayar"} == {1.37}
    assert [study_policy(m).nested for m in ALL if study_policy(m).nested] == ["rh-gaussian", "rh-exponential"]
    with pytest.raises(KeyError, match="unknown model"):
        study_policy("lambert")


def test_study_policy_is_read_only_data():
    """The policy is data on the registry: reading it builds no module, and nobody can change it in place."""
    policy = study_policy("rh-gaussian")
    with pytest.raises(TypeError):
        policy.fixed["n"] = 1.5
    with pytest.raises(AttributeError):
        policy.nested = "jensen"
    assert not hasattr(build_model("rh-gaussian"), "study_fixed")


def test_study_policy_is_checked_where_registered():
    spec = ParameterSpec("albedo", 0.0, 1.0, 0.5, "1", "albedo")
    factory = type("Bad", (ScatteringModel,), {"specs": (spec,), "evaluate": None})
    with pytest.raises(ValueError, match="bad-a: roughness: 'slope'"):
        register_model("bad-a", factory, StudyPolicy("slope"))
    with pytest.raises(ValueError, match=r"bad-b: study bounds\['albedo'\]"):
        register_model("bad-b", factory, StudyPolicy(bounds={"albedo": (0.0, 2.0)}))
    with pytest.raises(ValueError, match=r"bad-c: study fixed\['n'\]"):
        register_model("bad-c", factory, StudyPolicy(fixed={"n": 1.37}))
    assert not {"bad-a", "bad-b", "bad-c"} & set(available_models())
