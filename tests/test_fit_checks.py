"""The fit's and the layer's arguments checked at the door, each error naming the argument and its
value; the layer on an empty batch, as ``fit`` on one."""
import math

import pytest
import torch

from torchskin.fitting import fit
from torchskin.layers.scattering_features import FitSettings, ScatteringFeatures
from torchskin.measurements import Measurements
from torchskin.models.registry import build_model

THETA = torch.linspace(0.1, 1.2, 20, dtype=torch.float64)


def _curves(batch=(2, 3)):
    truth = build_model("oren-nayar", roughness=0.4, albedo=0.6, dtype=torch.float64)
    y = truth(THETA, THETA, torch.full_like(THETA, math.pi)).detach()
    return y.expand(*batch, THETA.numel()).clone()


def _data(batch=(2,)):
    return Measurements(THETA, THETA, torch.full_like(THETA, math.pi), _curves(batch))


def test_the_layer_on_an_empty_batch_gives_an_empty_result_with_a_gradient():
    y = _curves().requires_grad_(True)
    layer = ScatteringFeatures("oren-nayar")
    out, info = layer(y[:0], THETA, return_info=True)
    assert out.shape == (0, 3, 2) and out.dtype == y.dtype and info.status.shape == (0, 3)
    assert layer.last_info is info
    out.sum().backward()
    assert y.grad is not None and y.grad.shape == y.shape and float(y.grad.abs().sum()) == 0
    assert ScatteringFeatures("oren-nayar", parameters=("albedo",))(y[:, :0].detach(), THETA).shape == (2, 0, 1)
    res = fit("oren-nayar", Measurements(THETA, THETA, torch.full_like(THETA, math.pi), y[:0].detach()))
    assert res.params["roughness"].shape == (0, 3)                   # as the fit gives


@pytest.mark.parametrize("options, error, message", [
    ({"method": "bogus"}, ValueError, r"method: expected one of \('grid', 'gradient', 'grid\+gradient'\), got 'bogus'"),
    ({"normalization": "weird"}, ValueError, r"normalization: expected one of \('max', 'scale', 'none'\), got 'weird'"),
    ({"starts": 0}, ValueError, r"starts: expected an integer ≥ 1, got 0"),
    ({"max_iter": 0}, ValueError, r"max_iter: expected an integer ≥ 1, got 0"),
    ({"seed": 2 ** 70}, ValueError, r"seed: expected an integer from -2\*\*63 to 2\*\*64 - 1, got 1180591620717411303424"),
    ({"bounds": {"slope": 0.5}}, ValueError, r"bounds\['slope'\]: expected a pair \(lower, upper\) of finite numbers, got 0.5"),
    ({"bounds": {"slope": (0.1, 0.5, 0.9)}}, ValueError, r"bounds\['slope'\]: expected a pair .* got \(0.1, 0.5, 0.9\)"),
    ({"tolerance": "tight"}, ValueError, r"tolerance: expected a number in \(0, 1\), got 'tight'"),
    ({"tie_slopes": "no"}, TypeError, r"tie_slopes: expected True or False, got 'no'"),
])
def test_the_layer_refuses_bad_settings_by_name(options, error, message):
    with pytest.raises(error, match=message):
        ScatteringFeatures("absorptive-exponential", **options)
    with pytest.raises(error, match=message):
        FitSettings(**options)


@pytest.mark.parametrize("options, message", [
    ({"bounds": {"roughness": 0.5}}, r"bounds\['roughness'\]: expected a pair \(lower, upper\) of finite numbers, got 0.5"),
    ({"bounds": {"roughness": (0.1, 0.5, 0.9)}}, r"bounds\['roughness'\]: expected a pair .* got \(0.1, 0.5, 0.9\)"),
    ({"bounds": {"roughness": "ab"}}, r"bounds\['roughness'\]: expected a pair .* got 'ab'"),
    ({"bounds": {"roughness": (0.1, math.nan)}}, r"bounds\['roughness'\]: expected a pair .* finite numbers"),
    ({"seed": 2 ** 70}, r"seed: expected an integer from -2\*\*63 to 2\*\*64 - 1, got 1180591620717411303424"),
    ({"seed": 1.5}, r"seed: expected an integer .* got 1.5"),
    ({"starts": 0}, r"starts: expected an integer ≥ 1, got 0"),
])
def test_fit_refuses_bad_arguments_by_name(options, message):
    with pytest.raises(ValueError, match=message):
        fit("oren-nayar", _data(), **options)


def test_fit_keeps_good_bounds_and_seeds():
    res = fit("oren-nayar", _data(), method="gradient", starts=2, bounds={"roughness": [0.1, 0.9]}, seed=2 ** 63)
    assert res.params["roughness"].shape == (2,) and bool((res.params["roughness"] - 0.4).abs().max() < 1e-4)


def test_measurements_refuse_a_weight_of_the_wrong_shape():
    with pytest.raises(ValueError, match=r"weight: shape \(7,\) does not broadcast to radiance \(2, 20\)"):
        Measurements(THETA, THETA, THETA, _curves((2,)), torch.ones(7))
    with pytest.raises(ValueError, match=r"weight: shape \(3, 20\) does not broadcast to radiance \(2, 20\)"):
        Measurements(THETA, THETA, THETA, _curves((2,)), torch.ones(3, 20))
    assert Measurements(THETA, THETA, THETA, _curves((2,)), torch.ones(20)).weight.shape == (2, 20)


def test_build_model_refuses_a_dtype_that_is_not_floating():
    for dtype in (torch.int64, torch.bool, "float32"):
        with pytest.raises(TypeError, match=r"dtype: expected a floating torch dtype .* got"):
            build_model("oren-nayar", dtype=dtype)
    assert build_model("oren-nayar", dtype=torch.float32).physical()["roughness"].dtype == torch.float32
