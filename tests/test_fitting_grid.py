"""The grid search returns the exhaustive search's best points, per-curve directions included."""
import math

import pytest
import torch

from torchskin.fitting import SearchSpace
from torchskin.measurements import Measurements
from torchskin.fitting.grid import grid_search
from torchskin.fitting.objective import Objective
from torchskin.models import build_model

SIZES = {"slope": 12, "beta": 11, "n": 3, "absorption": 11}


def _own_directions(C=5, K=50, seed=0, invalid=True):
    """Curves of the absorptive model, each with its own directions, 3 % noise, a few NaN points."""
    g = torch.Generator().manual_seed(seed)
    ti, ts = (torch.rand((C, K), generator=g, dtype=torch.float64) * 1.4 for _ in range(2))
    ps = torch.rand((C, K), generator=g, dtype=torch.float64) * 2 * math.pi
    m = build_model("absorptive-exponential", batch_shape=(C,), dtype=torch.float64)
    m.set(slope=torch.linspace(0.3, 1.5, C, dtype=torch.float64), beta=torch.linspace(0.3, 0.9, C, dtype=torch.float64),
          n=1.4, absorption=torch.linspace(0.1, 0.7, C, dtype=torch.float64))
    with torch.no_grad():
        L = m(ti, ts, ps)
    L = L * (1 + 0.03 * torch.randn(L.shape, generator=g, dtype=torch.float64))
    if invalid:
        L[torch.rand(L.shape, generator=g) < 0.1] = float("nan")
    return Measurements(ti, ts, ps, L)


def _objective(data, normalization):
    model = build_model("absorptive-exponential", batch_shape=data.batch_shape, dtype=torch.float64)
    space = SearchSpace.build(model, normalization, like=data.radiance)
    obj = Objective(model, data, space, normalization)
    axes = space.grid_axes(SIZES, {}, torch.float64, "cpu")
    return obj, axes


def _exhaustive(obj, axes, keep):
    """Every grid point's exact loss through the objective (the model evaluated point by point)."""
    points = torch.cartesian_prod(*axes.values())                                  # (G, P)
    loss = obj.loss({n: points[:, j].expand(obj.C, -1) for j, n in enumerate(axes)})   # (C, G)
    best, idx = torch.topk(torch.nan_to_num(loss, nan=torch.inf), keep, dim=1, largest=False)
    return best, points[idx]


@pytest.mark.parametrize("normalization", ["max", "scale"])
@pytest.mark.parametrize("max_memory", [256e6, 2e5])          # one chunk of the outer grid, or many
def test_per_curve_grid_is_the_exhaustive_search(normalization, max_memory):
    obj, axes = _objective(_own_directions(), normalization)
    assert not obj.shared and not bool(obj.valid.all())
    keep = 6
    top, interrupted = grid_search(obj, axes, keep=keep, max_memory=max_memory)
    want_loss, want_values = _exhaustive(obj, axes, keep)
    err = float((top.loss - want_loss).abs().max())
    print(f"{normalization}, {max_memory:.0e} B: max |loss − exhaustive| {err:.2e}")
    assert not interrupted and bool(top.found.all())
    torch.testing.assert_close(top.loss, want_loss, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(top.values, want_values, rtol=0, atol=0)


def test_per_curve_grid_equals_shared_grid():
    shared = _own_directions(C=4, invalid=False)
    angles = [a[:1].expand_as(shared.radiance).clone() for a in shared.angles()]
    own = Measurements(*angles, shared.radiance)
    shared = Measurements(*(a[0] for a in angles), shared.radiance)
    a, _ = grid_search(*_objective(shared, "max"), keep=10)
    b, _ = grid_search(*_objective(own, "max"), keep=10)
    print(f"max |loss shared − per-curve| {float((a.loss - b.loss).abs().max()):.2e}")
    torch.testing.assert_close(b.loss, a.loss, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(b.values, a.values, rtol=0, atol=0)
