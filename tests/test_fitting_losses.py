import math

import pytest
import torch

from torchskin.fitting import losses
from torchskin.fitting.losses import CurveLoss, PairwiseSSE, normalize_data, residuals, sse
from torchskin.models import Directions, build_model

MODES = ("max", "scale", "none")


def _curves(C=3, K=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.rand(C, K, generator=g, dtype=torch.float64) + 0.05
    p = torch.rand(C, K, generator=g, dtype=torch.float64) + 0.05
    return p, d


@pytest.mark.parametrize("mode", MODES)
def test_sse_by_hand(mode):
    p, d = _curves()
    w = torch.rand(d.shape, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    if mode == "max":
        dn, pn = d / d.max(-1, keepdim=True).values, p / p.max(-1, keepdim=True).values
    elif mode == "scale":
        k = (w * d * p).sum(-1, keepdim=True) / (w * p * p).sum(-1, keepdim=True)
        dn, pn = d, k * p
    else:
        dn, pn = d, p
    want = (w * (dn - pn) ** 2).sum(-1)
    torch.testing.assert_close(sse(p, d, weight=w, mode=mode), want)
    torch.testing.assert_close(residuals(p, d, weight=w, mode=mode), w.sqrt() * (dn - pn))


@pytest.mark.parametrize("mode", MODES)
def test_function_equals_module_and_reductions(mode):
    p, d = _curves()
    per_curve = sse(p, d, mode=mode)
    torch.testing.assert_close(CurveLoss(mode, reduction="none")(p, d), per_curve)
    torch.testing.assert_close(CurveLoss(mode)(p, d), per_curve.mean())
    torch.testing.assert_close(CurveLoss(mode, reduction="sum")(p, d), per_curve.sum())
    assert "mode" in repr(CurveLoss(mode))


@pytest.mark.parametrize("mode", MODES)
def test_gradcheck(mode):
    p, d = _curves(2, 5)
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[0, 1] = False
    w = torch.full_like(d, 0.5)
    p = p.requires_grad_()
    assert torch.autograd.gradcheck(lambda q: sse(q, d, valid, w, mode), (p,))


def test_invalid_points_are_masked_and_non_positive_ones_kept():
    p, d = _curves(1, 6)
    d[0, 0] = float("nan")
    d[0, 1] = -0.02
    d[0, 2] = 0.0
    r = residuals(p, d, mode="none")
    assert float(r[0, 0]) == 0.0 and torch.isfinite(r).all()
    assert float(r[0, 1]) == pytest.approx(-0.02 - float(p[0, 1]))
    assert float(r[0, 2]) == pytest.approx(-float(p[0, 2]))
    # weight 0 masks too
    w = torch.ones_like(d)
    w[0, 3] = 0
    assert float(residuals(p, d, weight=w, mode="none")[0, 3]) == 0.0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("unit", [1e-8, 1e8])
def test_max_normalization_is_unit_free(unit, dtype):
    p, d = (t.to(dtype) for t in _curves())
    torch.testing.assert_close(normalize_data(d * unit), normalize_data(d))
    torch.testing.assert_close(sse(p, d * unit), sse(p, d))
    torch.testing.assert_close(sse(p * unit, d, mode="scale"), sse(p, d, mode="scale"))


def test_a_curve_without_positive_values_stays_finite():
    p, d = _curves(1, 4)
    d = -d
    assert torch.isfinite(sse(p, d)).all()
    torch.testing.assert_close(normalize_data(d), d)
    assert torch.isfinite(sse(torch.zeros_like(p), d)).all()


def test_broadcasting_stencil_shapes():
    p, d = _curves(3, 7)
    stencil = p[:, None, None] * torch.linspace(0.5, 1.5, 4, dtype=p.dtype)[None, :, None, None]   # (3, 4, 1, 7)
    out = sse(stencil, d[:, None, None])
    assert out.shape == (3, 4, 1)
    torch.testing.assert_close(out[:, 2, 0], sse(p * stencil[0, 2, 0, 0] / p[0, 0], d))


def test_errors():
    p, d = _curves()
    with pytest.raises(ValueError, match="normalization"):
        sse(p, d, mode="mean")
    with pytest.raises(ValueError, match="K"):
        sse(p[:, :3], d)
    with pytest.raises(TypeError, match="valid"):
        sse(p, d, valid=torch.ones_like(d))
    with pytest.raises(ValueError, match="reduction"):
        CurveLoss("max", reduction="median")
    with pytest.raises(ValueError, match="normalization"):
        CurveLoss("peak")


@pytest.mark.parametrize("mode", MODES)
def test_pairwise_equals_sse_with_different_masks(mode):
    p, d = _curves(4, 9)
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[1, 0] = False
    valid[2, int(p[0].argmax())] = False            # a mask hiding a prediction's argmax
    w = torch.rand(d.shape, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    got = PairwiseSSE(d, valid, w, mode)(p)         # (G=4, C=4)
    want = sse(p[:, None], d[None], valid[None], w[None], mode)
    torch.testing.assert_close(got, want)


@pytest.mark.parametrize("name", ["rh-gaussian", "absorptive-exponential", "oren-nayar"])
def test_linear_basis_hook_rebuilds_the_radiance(name):
    m = build_model(name, batch_shape=(2,), dtype=torch.float64)
    if "beta" in m.parameter_names():
        m.set(beta=torch.tensor([0.3, 0.8]), slope=0.4)
        if "absorption" in m.parameter_names():
            m.set(absorption=torch.tensor([0.1, 0.6]))
    ti = torch.linspace(0, 1.4, 11, dtype=torch.float64)
    d = Directions.from_angles(ti, ti.flip(0), torch.linspace(0, math.pi, 11, dtype=torch.float64))
    phys = {k: v.detach() for k, v in m.physical().items()}
    p = {k: v.unsqueeze(-1) for k, v in phys.items()}
    basis, coef = m.linear_basis(p, d), m.linear_coefficients(phys)
    assert set(m.linear_parameters) <= set(m.parameter_names())
    L = (coef.unsqueeze(-1) * basis).sum(-2)
    torch.testing.assert_close(L, m.evaluate(p, d))
    # the basis does not depend on the linear parameters
    if m.linear_parameters:
        other = {**p, "beta": p["beta"] * 0 + 0.5}
        torch.testing.assert_close(m.linear_basis(other, d), basis)


def test_losses_is_what_the_fit_minimizes():
    from torchskin.fitting import fit
    from torchskin.measurements import Measurements

    ti = torch.linspace(0.1, 1.3, 40, dtype=torch.float64)
    ts, ps = ti.flip(0), torch.zeros_like(ti)
    truth = build_model("rh-exponential", slope=0.4, beta=0.6, n=1.4, dtype=torch.float64)
    L = truth(ti, ts, ps).detach() * (1 + 0.02 * torch.sin(7 * ti))
    res = fit("rh-exponential", Measurements(ti, ts, ps, L))
    pred = res.model(ti, ts, ps).detach()
    torch.testing.assert_close(sse(pred, L, mode="max"), res.sse)
    assert losses.MODES == ("max", "scale", "none")
