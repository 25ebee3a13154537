"""The population head: shapes and errors, its log-likelihood against SciPy's, the weight of an undetermined
feature, gradients, recovery of a planted population, and the joint module built with it."""
import math

import numpy as np
import pytest
import pytorch_lightning as pl
import torch
from scipy.stats import multivariate_normal

from torchskin.errors import ConfigError, InputError
from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.training import FaceCurvesDataModule, JointAgeModule
from torchskin.training.heads import build_head
from torchskin.training.population import SPREAD_FLOOR, PopulationHead
from torchskin.training.run import TRAINER_DEFAULTS

D64 = torch.float64


def _head(G=3, F=2, K=4, seed=0):
    torch.manual_seed(seed)
    head = PopulationHead(G, F, K, dtype=D64)
    with torch.no_grad():
        for p in head.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return head


def test_shapes_and_the_builder():
    head = build_head("population", 12, 4, dtype=D64, per_curve=3)
    assert isinstance(head, PopulationHead) and (head.curves, head.per_curve) == (4, 3)
    out = head(torch.zeros(5, 12, dtype=D64), torch.full((5, 12), 0.01, dtype=D64))
    assert out.shape == (5, 4) and bool(torch.isfinite(out).all())


def test_errors_name_the_argument():
    head = PopulationHead(3, 2, 4, dtype=D64)
    with pytest.raises(InputError, match=r"z expected \(B, 6\)"):
        head(torch.zeros(5, 7, dtype=D64), torch.zeros(5, 6, dtype=D64))
    with pytest.raises(InputError, match=r"variance expected \(B, 6\)"):
        head(torch.zeros(5, 6, dtype=D64), torch.zeros(5, dtype=D64))
    with pytest.raises(ValueError, match="classes ≥ 2"):
        PopulationHead(3, 2, 1)
    with pytest.raises(ConfigError, match="not whole curves of 3"):
        build_head("population", 10, 4, per_curve=3)
    with pytest.raises(ConfigError, match="head 'population' predicts age groups"):
        JointAgeModule(head="population", head_options={"age_loss": "mse"})
    with pytest.raises(ConfigError, match="joint.start: the population head .* got 'fit'"):
        JointAgeModule(head="population", joint={"start": "fit"})


def test_the_class_log_likelihoods_are_scipys_up_to_one_constant():
    head = _head()
    z = torch.randn(4, 6, dtype=D64)
    var = torch.rand(4, 6, dtype=D64) * 0.2
    out = head(z, var).detach()
    means = head.class_means().detach()
    cov = head.covariance(var).detach()
    ref = torch.tensor([[multivariate_normal(means[k].numpy(), cov[b].numpy()).logpdf(z[b].numpy())
                         for k in range(4)] for b in range(4)], dtype=D64)
    shift = ref - out                             # −½ D log 2π, the same for every subject and class
    print("constant", float(shift.mean()), "spread", float(shift.std()))
    assert torch.allclose(shift, torch.full_like(shift, -3 * math.log(2 * math.pi)), atol=1e-9)


def test_a_feature_without_a_stated_error_carries_no_weight():
    head = _head()
    z = torch.randn(3, 6, dtype=D64)
    var = torch.full((3, 6), 0.05, dtype=D64)
    var[:, 2] = torch.inf
    moved = z.clone()
    moved[:, 2] += 5.0
    with torch.no_grad():
        a, b = head(z, var), head(moved, var)
        full = head(moved, torch.full_like(var, 0.05))
    change = float(((a - a.mean(1, keepdim=True)) - (b - b.mean(1, keepdim=True))).abs().max())
    print("logit change from an undetermined feature moved by 5", change)
    assert change < 1e-3 and float((full - full.mean(1, keepdim=True) - a + a.mean(1, keepdim=True)).abs().max()) > 0.5


def test_gradients_in_float64():
    head = _head(G=2, F=2, K=3)
    z = torch.randn(3, 4, dtype=D64, requires_grad=True)
    var = (torch.rand(3, 4, dtype=D64) * 0.2 + 0.01).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: head(a, b), (z, var))
    names = [n for n, _ in head.named_parameters()]

    def of_parameters(*values):
        return torch.func.functional_call(head, dict(zip(names, values)), (z.detach(), var.detach()))

    assert torch.autograd.gradcheck(of_parameters, tuple(p.detach().clone().requires_grad_(True)
                                                         for p in head.parameters()))


def test_the_solve_recovers_a_planted_population():
    G, F, K, N = 4, 2, 3, 3000
    g = torch.Generator().manual_seed(1)
    group = torch.arange(N) % K
    shift = torch.tensor([[0.0, 0.0], [0.5, -0.2], [1.0, 0.3]], dtype=D64)
    subject = torch.randn(N, 1, F, generator=g, dtype=D64) * torch.tensor([0.4, 0.2], dtype=D64)
    spread = 0.3
    stated = torch.rand(N, G, F, generator=g, dtype=D64) * 0.2
    error = torch.randn(N, G, F, generator=g, dtype=D64) * torch.sqrt(2.0 * stated)      # κ = 2
    z = shift[group].unsqueeze(1) + subject + spread * torch.randn(N, G, F, generator=g, dtype=D64) + error
    head = PopulationHead(G, F, K, dtype=D64)
    head.solve(z.flatten(1), stated.flatten(1), group)
    found = head.shift.detach()
    V = (torch.tril(head.subject) @ torch.tril(head.subject).T).detach()
    print("shifts", found.numpy().round(3), "V diag", V.diagonal().numpy().round(3),
          "spread", _spread(head), "κ", torch.exp(head.log_inflation).item())
    assert torch.allclose(found, shift[1:], atol=0.05)
    assert torch.allclose(V.diagonal(), torch.tensor([0.16, 0.04], dtype=D64), atol=0.03)
    assert abs(_spread(head) - spread) < 0.03
    assert abs(torch.exp(head.log_inflation).item() - 2.0) < 0.4
    accuracy = float((head(z.flatten(1), stated.flatten(1)).argmax(-1) == group).double().mean())
    assert accuracy > 1 / K + 0.2


def _spread(head):
    return float(torch.sqrt(torch.exp(2 * head.log_spread.detach()) + SPREAD_FLOOR ** 2).mean())


@pytest.fixture(scope="module")
def curves(tmp_path_factory):
    path = synthetic_cohort(tmp_path_factory.mktemp("cohort") / "c",
                            CohortOptions(subjects=12, size=40, age_effect=0.1), progress=False)
    return extract_curves(load_dataset(path), progress=False)


@pytest.mark.slow
def test_the_joint_module_builds_solves_trains_and_predicts_with_it(curves, tmp_path):
    dm = FaceCurvesDataModule(batch_size=4, fractions=(0.5, 0.25, 0.25))
    dm.load_curves(curves)
    module = JointAgeModule(head="population")
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    assert float(module.head.shift.abs().max()) > 0.1           # solved: the groups' shifts moved off 0
    F = len(module.features)
    std = module.feature_std.view(-1, F)
    assert torch.equal(std, std[:1].expand_as(std))          # one scale per parameter, shared by the curves
    everyone = torch.arange(dm.tensors["radiance"].shape[0])
    stored = module.predict_groups(everyone)
    batch = {"index": everyone, **{k: dm.tensors[k] for k in ("theta_i", "theta_s", "phi_s", "radiance", "weight")}}
    with torch.inference_mode():                               # as under Trainer.predict
        predicted = module.predict_step(batch)
    with torch.no_grad():
        stored_p = torch.softmax(module(everyone), -1)
    gap = float((predicted["probabilities"] - stored_p).abs().max())
    print("new-subject probabilities against the stored subjects'", gap)
    assert torch.equal(predicted["group"], stored) and gap < 1e-9
    assert np.allclose(predicted["probabilities"].sum(-1).numpy(), 1.0)
    trainer = pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": 1, "num_sanity_val_steps": 0,
                            "default_root_dir": str(tmp_path)})
    trainer.fit(module, dm)
    trainer.save_checkpoint(tmp_path / "m.ckpt")
    loaded = JointAgeModule.load_from_checkpoint(tmp_path / "m.ckpt")
    loaded.use_selected()
    with torch.no_grad():
        assert torch.allclose(loaded(everyone), module(everyone), rtol=0, atol=1e-12)
