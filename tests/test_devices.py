"""The fit and the layer on every device torch has here (CUDA where a GPU exists), float32 and float64:
planted parameters come back, every result lives on the input's device, and a GPU's answer is the CPU's."""
import math

import pytest
import torch

from torchskin.fitting import fit
from torchskin.layers import FitSettings, scattering_features
from torchskin.measurements import Measurements
from torchskin.models import build_model

from conftest import DEVICES

TRUTH = dict(slope=torch.tensor([0.3, 0.6]), beta=torch.tensor([0.7, 0.5]), n=1.38, absorption=0.25)


def _curves(device, dtype, k=60):
    theta = torch.linspace(0.05, 1.25, k, dtype=torch.float64)
    m = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)
    m.set(**TRUTH)
    with torch.no_grad():
        y = m(theta, theta, torch.full_like(theta, math.pi))
    return theta.to(device, dtype), y.to(device, dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("device", DEVICES)
def test_fit_recovers_planted_parameters_on_the_inputs_device(device, dtype):
    theta, y = _curves(device, dtype)
    res = fit("absorptive-exponential", Measurements(theta, theta, torch.full_like(theta, math.pi), y), dtype=dtype)
    tol = 2e-3 if dtype == torch.float32 else 1e-8
    for name in ("slope", "beta", "n", "absorption"):
        got = res.params[name]
        assert got.device.type == device and got.dtype == dtype, name
        assert res.stderr[name].device.type == device, name
        want = torch.as_tensor(TRUTH[name], dtype=torch.float64).expand(2)
        err = float((got.double().cpu() - want).abs().max())
        print(device, dtype, name, f"{err:.1e}")
        assert err < tol, name
    assert res.delta_rms.device.type == device


@pytest.mark.parametrize("device", DEVICES)
def test_the_layer_runs_forward_and_backward_on_the_inputs_device(device):
    theta, y = _curves(device, torch.float64, k=35)
    y = y.clone().requires_grad_(True)
    settings = FitSettings(fixed={"n": 1.38})
    p = scattering_features(y, theta, settings=settings)
    assert p.device.type == device
    torch.testing.assert_close(p[..., 0].detach().cpu(), TRUTH["slope"].double(), atol=1e-5, rtol=0)
    p[..., 1].sum().backward()
    assert y.grad.device.type == device and bool(torch.isfinite(y.grad).all())
    assert float(y.grad.abs().sum()) > 0


@pytest.mark.skipif("cuda" not in DEVICES, reason="no CUDA device")
def test_a_gpu_fit_is_the_cpu_fit():
    cpu, gpu = (fit("absorptive-exponential", Measurements(t, t, torch.full_like(t, math.pi), y))
                for t, y in (_curves("cpu", torch.float64), _curves("cuda", torch.float64)))
    for name in cpu.params:
        torch.testing.assert_close(gpu.params[name].cpu(), cpu.params[name], atol=1e-8, rtol=1e-8)
