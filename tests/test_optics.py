import math

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torchskin.models import reference
from torchskin.optics import (diffuse_dop, diffuse_dop_closed_form, fresnel, fresnel_amplitudes,
                              fresnel_reflectances, snell, specular_dop)


@pytest.mark.parametrize("n", [1.0, 1.33, 1.5, 2.4])
def test_normal_incidence(n):
    assert float(fresnel(0.0, n)) == pytest.approx(((n - 1) / (n + 1)) ** 2, abs=1e-7)
    r_s, r_p = fresnel_amplitudes(torch.tensor(0.0, dtype=torch.float64), n)
    assert float(r_s) == pytest.approx(-(n - 1) / (n + 1))
    assert float(r_p) == pytest.approx((n - 1) / (n + 1))


def test_matches_sin_tan_form_of_eq_3_7():
    a = torch.linspace(0.05, 1.5, 50, dtype=torch.float64)
    r = 1.45
    t = torch.asin(torch.sin(a) / r)
    eq37 = torch.sin(a - t) ** 2 / (2 * torch.sin(a + t) ** 2) * (1 + torch.cos(a + t) ** 2 / torch.cos(a - t) ** 2)
    torch.testing.assert_close(fresnel(a, r), eq37)


def test_brewster_and_grazing():
    n = 1.5
    R_s, R_p = fresnel_reflectances(torch.atan(torch.tensor(n, dtype=torch.float64)), n)
    assert float(R_p) < 1e-20 and float(R_s) > 0.1
    assert float(fresnel(math.pi / 2, n)) == pytest.approx(1.0, abs=1e-6)


def test_total_internal_reflection():
    n_rel = 1 / 1.5
    critical = math.asin(n_rel)
    theta = torch.tensor([critical - 0.05, critical + 1e-3, 1.2, math.pi / 2], dtype=torch.float64)
    R = fresnel(theta, n_rel)
    assert float(R[0]) < 1
    assert torch.all(R[1:] == 1)
    t, tir = snell(theta, n_rel)
    assert tir.tolist() == [False, True, True, True]
    assert float(t[0]) == pytest.approx(math.asin(math.sin(critical - 0.05) / n_rel))


def test_against_numpy_reference():
    a = np.linspace(0, np.pi / 2 - 1e-3, 40)
    for r in (1.3, 1 / 1.3):
        np.testing.assert_allclose(fresnel(torch.tensor(a), r).numpy(), reference.fresnel(a, r), atol=1e-12)


@pytest.mark.parametrize("n_rel", [1.5, 1 / 1.5, 1.0])
def test_gradcheck(n_rel):
    # n_rel = 1 at grazing sits on the critical angle, a true kink: stop short of it there
    top = 1.2 if n_rel == 1.0 else math.pi / 2 - 1e-4
    theta = torch.tensor([0.0, 0.3, 0.7, 1.0, top], dtype=torch.float64, requires_grad=True)
    n = torch.full((5,), n_rel, dtype=torch.float64, requires_grad=True)
    assert gradcheck(lambda t, m: fresnel(t, m), (theta, n))
    assert gradcheck(lambda t, m: fresnel_reflectances(t, m), (theta, n))


def test_gradients_finite_at_special_points():
    for n_rel in (1.0, 1.5, 0.5):
        theta = torch.tensor([0.0, math.pi / 2, math.asin(min(n_rel, 1.0))], requires_grad=True)
        fresnel(theta, n_rel).sum().backward()
        assert torch.isfinite(theta.grad).all()


def test_errors():
    with pytest.raises(ValueError, match="theta"):
        fresnel(2.0, 1.5)
    with pytest.raises(ValueError, match="theta"):
        fresnel(float("nan"), 1.5)
    with pytest.raises(ValueError, match="n_rel"):
        fresnel(0.1, -1.0)
    with pytest.raises(ValueError, match="broadcast"):
        fresnel(torch.zeros(3), torch.ones(2) * 1.5)


def test_diffuse_dop_closed_form():
    theta = torch.linspace(0, math.pi / 2, 91, dtype=torch.float64)
    for n in (1.2, 1.4, 1.8):
        torch.testing.assert_close(diffuse_dop(theta, n), diffuse_dop_closed_form(theta, n))


def test_specular_dop():
    n = 1.5
    assert float(specular_dop(0.0, n)) == pytest.approx(0.0, abs=1e-7)
    assert float(specular_dop(torch.atan(torch.tensor(n, dtype=torch.float64)), n)) == pytest.approx(1.0)
    theta = torch.linspace(0, math.pi / 2 - 1e-3, 20, dtype=torch.float64)  # central differences need room
    assert gradcheck(lambda t: specular_dop(t, 1.5), (theta[1:-1].detach().requires_grad_(),))
    assert gradcheck(lambda t: diffuse_dop(t, 1.5), (theta.detach().requires_grad_(),))
