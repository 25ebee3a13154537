"""Chunks, units, dtypes, interrupts and argument errors of ``fit``."""
import math

import pytest
import torch

from conftest import require_data
from torchskin.fitting import fit
from torchskin.measurements import Measurements
from torchskin.models import build_model

TRUTH = dict(slope=0.5, beta=0.75, n=1.38, absorption=0.3)


def _curves(C=7, k=120, seed=0, noise=0.02, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    ti = torch.rand(k, generator=g, dtype=torch.float64) * 1.3
    ts = torch.rand(k, generator=g, dtype=torch.float64) * 1.3
    ps = torch.rand(k, generator=g, dtype=torch.float64) * 2 * math.pi
    m = build_model("absorptive-exponential", batch_shape=(C,), dtype=torch.float64)
    m.set(slope=torch.linspace(0.3, 1.2, C, dtype=torch.float64), beta=torch.linspace(0.4, 0.9, C, dtype=torch.float64),
          n=1.4, absorption=torch.linspace(0.0, 0.6, C, dtype=torch.float64))
    with torch.no_grad():
        L = m(ti, ts, ps)
    L = L * (1 + noise * torch.randn(L.shape, generator=g, dtype=torch.float64))
    return Measurements(ti.to(dtype), ts.to(dtype), ps.to(dtype), L.to(dtype))


@pytest.mark.slow
def test_chunked_fit_equals_one_piece():
    data = _curves()
    whole = fit("absorptive-exponential", data)
    chunked = fit("absorptive-exponential", data, max_memory=3e6)     # a few curves per chunk
    for k in whole.params:
        torch.testing.assert_close(chunked.params[k], whole.params[k], rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(chunked.stderr[k], whole.stderr[k], rtol=1e-6, atol=1e-12)
    torch.testing.assert_close(chunked.delta_rms, whole.delta_rms, rtol=1e-9, atol=1e-12)
    assert (chunked.status == "ok").all()


def test_chunked_fit_per_curve_angles_equals_shared():
    data = _curves(C=4)
    own = Measurements(*(a.expand(data.radiance.shape).clone() for a in data.angles()), data.radiance)
    a = fit("absorptive-exponential", data)
    b = fit("absorptive-exponential", own, max_memory=3e6)
    for k in a.params:
        torch.testing.assert_close(b.params[k], a.params[k], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("unit", [1e-8, 1e8])
def test_max_normalized_fit_is_unit_free(unit, dtype):
    data = _curves(C=2, dtype=dtype)
    scaled = Measurements(data.theta_i, data.theta_s, data.phi_s, data.radiance * unit)
    a = fit("absorptive-exponential", data, dtype=dtype)
    b = fit("absorptive-exponential", scaled, dtype=dtype)
    tol = 1e-3 if dtype == torch.float32 else 1e-6
    for k in a.params:
        torch.testing.assert_close(b.params[k], a.params[k], rtol=0, atol=tol)
    assert not bool(b.at_bound["slope"].any())


def test_float32_standard_errors_match_float64():
    data = _curves(C=3, noise=0.03)
    r64 = fit("absorptive-exponential", data)
    r32 = fit("absorptive-exponential", data.to(torch.float32), dtype=torch.float32)
    for k in ("slope", "beta", "n", "absorption"):
        ok = torch.isfinite(r64.stderr[k]) & ~r64.at_bound[k]
        ratio = (r32.stderr[k].double() / r64.stderr[k])[ok]
        assert ratio.numel() and torch.all((ratio > 0.9) & (ratio < 1.1)), (k, ratio)


def test_float32_standard_errors_on_human_skin():
    from torchskin.data import curet

    ds = curet.load(require_data("curet", "abrdf.dat").parent)
    data = ds.measurements(samples=[39], exclude_specular=True)
    r64 = fit("absorptive-exponential", data)
    r32 = fit("absorptive-exponential", data.to(torch.float32), dtype=torch.float32)
    for k in ("slope", "beta", "n", "absorption"):
        assert float(r32.stderr[k]) == pytest.approx(float(r64.stderr[k]), rel=0.1), k


def test_interrupt_before_the_first_grid_chunk(monkeypatch):
    import torchskin.fitting.losses as losses_mod

    def stop(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(losses_mod, "expanded_sse_no_grad", stop)
    with pytest.warns(UserWarning, match="interrupted"):
        res = fit("absorptive-exponential", _curves(C=3), on_interrupt="return")
    assert res.interrupted and (res.status == "interrupted").all()
    for k in ("slope", "beta", "n", "absorption"):
        assert torch.isnan(res.params[k]).all() and torch.isnan(res.stderr[k]).all()
    assert torch.isnan(res.delta_rms).all()
    torch.testing.assert_close(res.model.physical()["beta"].detach(), torch.full((3,), 0.5, dtype=torch.float64))


def test_interrupt_between_chunks_keeps_only_fitted_curves(monkeypatch):
    import torchskin.fitting.api as api

    data = _curves(C=6)
    whole = fit("absorptive-exponential", data)
    calls = {"n": 0}
    real = api.levenberg_marquardt

    def flaky(*args, **kwargs):        # Ctrl-C in the second chunk's gradient stage
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(api, "levenberg_marquardt", flaky)
    with pytest.warns(UserWarning, match="interrupted"):
        res = fit("absorptive-exponential", data, max_memory=3e6, on_interrupt="return")
    done = res.status == "ok"
    assert 0 < done.sum() < 6 and set(res.status.tolist()) == {"ok", "interrupted"}
    done_t = torch.as_tensor(done)
    assert torch.isfinite(res.params["slope"][done_t]).all() and torch.isnan(res.params["slope"][~done_t]).all()
    assert torch.isfinite(res.delta_rms[done_t]).all() and torch.isnan(res.delta_rms[~done_t]).all()
    torch.testing.assert_close(res.params["beta"][done_t], whole.params["beta"][done_t])


def test_argument_errors():
    data = _curves(C=2)
    with pytest.raises(ValueError, match=r"fixed\['n'\].*finite"):
        fit("absorptive-exponential", data, fixed={"n": float("nan")})
    with pytest.raises(ValueError, match="max_iter"):
        fit("absorptive-exponential", data, max_iter=0)
    with pytest.raises(ValueError, match="random_starts"):
        fit("absorptive-exponential", data, random_starts=-1)
    with pytest.raises(ValueError, match=r"fixed\['n'\].*shape"):
        fit("absorptive-exponential", data, fixed={"n": torch.full((3,), 1.4)})
    with pytest.raises(TypeError, match="dtype"):
        fit("absorptive-exponential", data, dtype=torch.float16)
    with pytest.raises(TypeError, match="dtype"):
        fit("absorptive-exponential", data, dtype=torch.int64)
    with pytest.raises(ValueError, match="max_memory"):
        fit("absorptive-exponential", data, max_memory=0)
    with pytest.raises(ValueError, match="tie_slopes"):
        fit("lambertian", data, tie_slopes=False)
    # a per-curve fixed tensor of the right shape is fine
    res = fit("absorptive-exponential", data, fixed={"n": torch.tensor([1.4, 1.38], dtype=torch.float64)},
              method="gradient")
    assert res.params["n"].tolist() == [1.4, 1.38]


def test_summary_of_many_curves_and_one():
    res = fit("rh-exponential", _curves(C=3), max_iter=5)
    table = res.summary()
    assert "3 curves" in table and "[[" not in table and "status: 3 ok" in table
    one = res.summary((1,))
    assert "status ok," in one and "slope" in one
    with pytest.raises(IndexError, match="one index per batch dimension"):
        res.summary(())
    one_curve = _curves(C=1)
    single = fit("rh-exponential", Measurements(one_curve.theta_i, one_curve.theta_s, one_curve.phi_s,
                                                one_curve.radiance[0]), max_iter=5)
    assert "status ok," in single.summary()


def test_model_instance_bounds_and_frozen_elements():
    data = _curves(C=3)
    m = build_model("absorptive-exponential", batch_shape=(3,), dtype=torch.float64)
    m.set_bounds(beta=(0.2, 0.6))
    m.set(n=1.45, absorption=torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    m.freeze("n")                                                    # every element: held as fixed
    m.freeze("absorption", torch.tensor([True, False, True]))       # per element
    res = fit(m, data)
    assert torch.all(res.params["beta"] <= 0.6 + 1e-12) and torch.all(res.params["beta"] >= 0.2 - 1e-12)
    torch.testing.assert_close(res.params["n"], torch.full((3,), 1.45, dtype=torch.float64))
    assert "n" not in res.free
    a = res.params["absorption"]
    torch.testing.assert_close(a[[0, 2]], torch.tensor([0.1, 0.3], dtype=torch.float64))
    assert float(res.stderr["absorption"][0]) == 0.0 and float(res.stderr["absorption"][1]) > 0
    free = fit("absorptive-exponential", data, bounds={"beta": (0.2, 0.6)}, fixed={"n": 1.45})
    assert abs(float(a[1]) - float(free.params["absorption"][1])) < 1e-3    # the free element is fitted
    with pytest.raises(ValueError, match="frozen"):
        fit(build_model("absorptive-exponential", batch_shape=(2,)).set(n=1.2).freeze("n", torch.tensor([True, False])),
            _curves(C=2))
