"""The models' kernels: the Fresnel transmission they evaluate per element, and how much full-size
work one forward and backward pass does (the measure of their speed that does not depend on the host)."""
import math

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from torchskin.models import build_model
from torchskin.models.transmission import refracted_cosine, transmission
from torchskin.optics import fresnel

THETA = torch.cat([torch.linspace(0, math.pi / 2, 91, dtype=torch.float64), torch.tensor([1e-9, math.pi / 2 - 1e-9],
                                                                                          dtype=torch.float64)])


@pytest.mark.parametrize("n", [1.0, 1.0001, 1.37, 2.5])
def test_transmission_is_one_minus_the_fresnel_reflectance(n):
    n = torch.tensor(n, dtype=torch.float64)
    cos_t = refracted_cosine(torch.sin(THETA), 1 / n ** 2, 1e-12)
    cos = torch.cos(THETA).clamp_min(0)
    T = transmission(cos, cos_t, n)
    # at n = 1 within 1e-6 of grazing both sides meet their floors (and rounding makes it TIR there for fresnel)
    kept = (cos > 1e-6) | (n > 1)
    torch.testing.assert_close(T[kept], (1 - fresnel(THETA, n))[kept], rtol=0, atol=1e-12)
    assert bool((T >= 0).all()) and bool((T <= 1 + 1e-12).all()) and float(T[THETA == math.pi / 2].max()) < 1e-9


def test_transmission_is_the_same_from_inside():
    n = torch.tensor(1.45, dtype=torch.float64)
    theta = THETA[THETA < math.pi / 2]
    inside = torch.asin(torch.sin(theta) / n)
    outward = transmission(torch.cos(inside), torch.cos(theta), 1 / n)     # from the layer out, index 1/n
    torch.testing.assert_close(outward, transmission(torch.cos(theta), torch.cos(inside), n), rtol=1e-13, atol=0)
    torch.testing.assert_close(outward[theta < 1.5], (1 - fresnel(inside, 1 / n))[theta < 1.5], rtol=0, atol=1e-12)


def test_refracted_cosine_is_snells_with_its_floor():
    n = torch.tensor([1.0, 1.5], dtype=torch.float64)[:, None]
    c = refracted_cosine(torch.sin(THETA), 1 / n ** 2, 1e-12)
    torch.testing.assert_close(c[1], torch.cos(torch.asin(torch.sin(THETA) / 1.5)), rtol=0, atol=1e-12)
    assert float(c[0, THETA == math.pi / 2].min()) == pytest.approx(1e-6, rel=1e-6)   # √floor where it grazes


class _FullSize(TorchDispatchMode):
    """Counts the tensors of ``numel`` elements that the operators produce."""

    def __init__(self, numel: int):
        super().__init__()
        self.numel, self.count = numel, 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        self.count += sum(isinstance(t, torch.Tensor) and t.numel() == self.numel for t in tree_flatten(out)[0])
        return out


# full-size (batch × angles) tensors of one forward and backward pass, measured 3, 12, 73, 125, 139, 139, 153
FULL_SIZE = {"lambertian": 4, "oren-nayar": 20, "jensen": 100, "rh-gaussian": 170, "rh-exponential": 185,
             "absorptive-gaussian": 185, "absorptive-exponential": 200}


@pytest.mark.parametrize("name", sorted(FULL_SIZE))
def test_one_forward_and_backward_pass_makes_few_full_size_tensors(name):
    B, K = 64, 50
    g = torch.Generator().manual_seed(0)
    ti, ts, ps = torch.rand(K, generator=g) * 1.4, torch.rand(K, generator=g) * 1.4, torch.rand(K, generator=g) * 6
    m = build_model(name, batch_shape=(B,))
    with _FullSize(B * K) as counted:
        m(ti, ts, ps).sum().backward()
    assert 0 < counted.count <= FULL_SIZE[name]
