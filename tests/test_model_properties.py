"""Properties every model shares: reciprocity, function = module, parameter tables, checked pure functions."""
import math

import pytest
import torch

from torchskin.models import (absorptive_radiance, available_models, build_model, jensen_radiance,
                              lambertian_radiance, oren_nayar_radiance, ragheb_hancock_radiance)

ALL = ("lambertian", "oren-nayar", "jensen", "rh-gaussian", "rh-exponential",
       "absorptive-gaussian", "absorptive-exponential")


def _functional(name):
    """The pure function of a registered model, taking its physical parameters by name."""
    if name == "lambertian":
        return lambda a, p, **kw: lambertian_radiance(*a, p["albedo"], **kw)
    if name == "oren-nayar":
        return lambda a, p, **kw: oren_nayar_radiance(*a, p["roughness"], p["albedo"], **kw)
    if name == "jensen":
        return lambda a, p, **kw: jensen_radiance(*a, p["sigma_s"], p["sigma_a"], p["eta"], **kw)
    corr = name.split("-")[1]
    if name.startswith("rh"):
        return lambda a, p, **kw: ragheb_hancock_radiance(*a, p["slope"], p["sub_slope"], p["beta"], p["n"],
                                                          corr, **kw)
    return lambda a, p, **kw: absorptive_radiance(*a, p["slope"], p["sub_slope"], p["beta"], p["n"],
                                                  p["absorption"], corr, **kw)


def _random_model(name, batch=(3,), seed=0, **kw):
    m = build_model(name, batch_shape=batch, dtype=torch.float64, **kw)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.rand(p.shape, generator=g, dtype=p.dtype) * 4 - 2)
    return m


def _angles(k=200, seed=1):
    g = torch.Generator().manual_seed(seed)
    ti = torch.rand(k, generator=g, dtype=torch.float64) * 1.5
    ts = torch.rand(k, generator=g, dtype=torch.float64) * 1.5
    ps = torch.rand(k, generator=g, dtype=torch.float64) * 2 * math.pi
    ti[:3] = torch.tensor([0.0, 0.6, 0.6], dtype=torch.float64)  # normal incidence, specular, retro
    ts[:3] = torch.tensor([0.4, 0.6, 0.6], dtype=torch.float64)
    ps[:3] = torch.tensor([1.0, 0.0, math.pi], dtype=torch.float64)
    return ti, ts, ps


@pytest.mark.parametrize("name", ALL)
def test_reciprocity(name):
    # radiance for unit irradiance is f · cos θ_i, so f reciprocal ⇔ L(i, s) cos θ_s = L(s, i) cos θ_i
    m = _random_model(name, tie_slopes=False) if name.startswith(("rh", "absorptive")) else _random_model(name)
    ti, ts, ps = _angles()
    with torch.no_grad():
        forward = m(ti, ts, ps) * torch.cos(ts)
        swapped = m(ts, ti, ps) * torch.cos(ti)
    rel = ((forward - swapped).abs() / forward.abs().clamp_min(1e-300)).max()
    assert float(rel) <= 4e-15, float(rel)  # measured ≤ 5e-16 for every model


@pytest.mark.parametrize("name", ALL)
def test_function_equals_module(name):
    m = _random_model(name, batch=(2, 3))
    ti, ts, ps = _angles(50)
    p = {k: v.detach().unsqueeze(-1) for k, v in m.physical().items()}
    with torch.no_grad():
        module = m(ti, ts, ps)
    torch.testing.assert_close(_functional(name)((ti, ts, ps), p), module, rtol=1e-15, atol=0)
    torch.testing.assert_close(_functional(name)((ti, ts, ps), p, check=False), module, rtol=1e-15, atol=0)


@pytest.mark.parametrize("name", available_models())
def test_docstring_has_parameter_table(name):
    cls = type(build_model(name))
    doc = cls.__doc__
    assert "Parameters (``specs``)" in doc
    for s in cls.specs:
        row = next((line for line in doc.splitlines() if line.strip().startswith(s.name + " ")), None)
        assert row is not None, s.name
        for cell in (f"[{s.lower!r}, {s.upper!r}]", repr(s.default), s.unit, s.description, s.smoothness):
            assert cell in row, (s.name, cell)


BAD = {  # model → (parameter, bad value, message)
    "lambertian": [("albedo", 1.5, "albedo: expected values <= 1.0")],
    "oren-nayar": [("roughness", -0.1, "roughness: expected values >= 0.0"),
                   ("albedo", float("nan"), "albedo: expected finite")],
    "jensen": [("sigma_s", 0.0, "sigma_s: expected values >= 0.01"), ("eta", 3.0, "eta: expected values <= 2.5")],
    "rh-gaussian": [("slope", 5.0, "slope: expected values <= 4.1"), ("sub_slope", 0.001, "sub_slope"),
                    ("beta", -0.2, "beta: expected values >= 0.0"), ("n", 0.9, "n: expected values >= 1.0")],
    "absorptive-exponential": [("absorption", 1.2, "absorption: expected values <= 1.0"),
                               ("absorption", float("inf"), "absorption: expected finite")],
}


@pytest.mark.parametrize("name", list(BAD))
def test_pure_functions_check_parameter_ranges(name):
    ti, ts, ps = _angles(10)
    good = {k: torch.tensor(v, dtype=torch.float64) for k, v in build_model(name).defaults().items()}
    f = _functional(name)
    assert torch.isfinite(f((ti, ts, ps), good)).all()
    for key, value, message in BAD[name]:
        bad = {**good, key: torch.tensor([float(good[key]), value], dtype=torch.float64).unsqueeze(-1)}
        with pytest.raises(ValueError, match=message):
            f((ti, ts, ps), bad)
    with pytest.raises(ValueError, match="theta_s"):
        f((ti, ts + 2.0, ps), good)
    # check=False skips the checks: the hot path computes whatever the maths gives
    key, value, _ = BAD[name][0]
    assert f((ti, ts, ps), {**good, key: torch.tensor(value, dtype=torch.float64)}, check=False).shape == (10,)
