import math

import pytest
import torch
from torch.autograd import gradcheck

from torchskin.geometry import beckmann_angles, direction, from_relative_azimuth, from_sample_frame, is_specular


def _vec(*x):
    return torch.tensor(x, dtype=torch.float64)


def test_mirror_and_retro():
    n = _vec(0, 0, 1)
    ti, ts, ps = beckmann_angles(n, _vec(1, 0, 1), _vec(-1, 0, 1))
    assert float(ti) == pytest.approx(math.pi / 4) and float(ts) == pytest.approx(math.pi / 4)
    assert float(ps) == pytest.approx(0.0, abs=1e-12)
    _, _, ps = beckmann_angles(n, _vec(1, 0, 1), _vec(2, 0, 1))
    assert float(ps) == pytest.approx(math.pi)
    _, _, ps = beckmann_angles(n, _vec(1, 0, 1), _vec(0, 1, 1))
    assert float(ps) == pytest.approx(math.pi / 2)


def test_rotation_invariance_and_unnormalized_input():
    g = torch.Generator().manual_seed(0)
    n, l, v = (torch.randn(20, 3, generator=g, dtype=torch.float64) for _ in range(3))
    l = l * torch.sign((l * n).sum(-1, keepdim=True))
    v = v * torch.sign((v * n).sum(-1, keepdim=True))
    q, _ = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64))
    a = beckmann_angles(n, l, v)
    b = beckmann_angles(3 * n @ q.T, l @ q.T, 0.5 * v @ q.T)
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y)


def test_matches_direction_round_trip():
    ti = torch.tensor([0.2, 0.9, 1.3], dtype=torch.float64)
    ts = torch.tensor([0.5, 0.1, 1.0], dtype=torch.float64)
    ps = torch.tensor([0.3, 2.0, 3.0], dtype=torch.float64)
    light = direction(ti, torch.full_like(ti, math.pi))
    view = direction(ts, ps)
    got = beckmann_angles(_vec(0, 0, 1), light, view)
    for x, y in zip(got, (ti, ts, ps)):
        torch.testing.assert_close(x, y)


def test_finite_at_normal_incidence():
    n = _vec(0, 0, 1)
    light = _vec(0, 0, 1).requires_grad_()
    view = _vec(0.3, 0.1, 1.0).requires_grad_()
    out = beckmann_angles(n, light, view)
    assert float(out[0].detach()) == 0.0
    sum(out).backward()
    assert torch.isfinite(light.grad).all() and torch.isfinite(view.grad).all()


def test_gradcheck_generic():
    n = _vec(0.1, 0.2, 1.0).requires_grad_()
    l = _vec(0.5, -0.3, 0.8).requires_grad_()
    v = _vec(-0.2, 0.6, 0.7).requires_grad_()
    assert gradcheck(lambda a, b, c: beckmann_angles(a, b, c), (n, l, v))


def test_shape_errors():
    with pytest.raises(ValueError, match="normal"):
        beckmann_angles(torch.zeros(2), torch.zeros(3), torch.zeros(3))
    with pytest.raises(ValueError, match="light"):
        beckmann_angles(torch.ones(3), torch.tensor([float("nan"), 0, 1]), torch.ones(3))


def test_sample_frame_and_relative_azimuth():
    ti, ts, ps = from_sample_frame(0.4, math.pi + 0.2, 0.4, 0.2)
    assert math.cos(float(ps)) == pytest.approx(1.0)
    assert bool(is_specular(ti, ts, ps))
    ti, ts, ps = from_relative_azimuth(0.5, 0.5, 0.0)   # relative 0 = retro
    assert float(ps) == pytest.approx(math.pi)
    assert not bool(is_specular(ti, ts, ps))
    assert bool(is_specular(torch.tensor(0.0), torch.tensor(0.0), torch.tensor(1.0)))
