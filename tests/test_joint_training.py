"""Joint training from the two-stage answer: step 0 is it, the anchor keeps the physics within the fit's
noise, the selected epoch is never worse on validation than the start, and a planted age effect is learned
where a null one is not."""
import time

import pytest
import pytorch_lightning as pl
import torch

from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.training import FaceCurvesDataModule, JointAgeModule
from torchskin.training.run import TRAINER_DEFAULTS

pytestmark = pytest.mark.slow  # Lightning training runs


@pytest.fixture(scope="module")
def curves(tmp_path_factory):
    path = synthetic_cohort(tmp_path_factory.mktemp("cohort") / "c",
                            CohortOptions(subjects=12, size=40, age_effect=0.1), progress=False)
    return extract_curves(load_dataset(path), progress=False)


def _dm(curves, seed=0):
    dm = FaceCurvesDataModule(batch_size=4, fractions=(0.5, 0.25, 0.25), loading={"seed": seed})
    dm.load_curves(curves)
    return dm


def _fit(module, dm, epochs):
    pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": epochs, "num_sanity_val_steps": 0}).fit(module, dm)
    return module


def test_step_zero_is_the_two_stage_optimum_and_unmoved_physics_keep_it(curves):
    dm = _dm(curves)
    module = JointAgeModule()
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    tr = dm.train_index
    labels = {"group": dm.tensors["group"][tr], "age": dm.tensors["age"][tr]}
    params = list(module.head.parameters())
    features = module.raw_features(tr).detach()
    objective = module.age_loss_of(module.head_outputs(features, module.has_curve[tr]), labels) + \
        0.5 * module.head_options.weight_decay * sum((p * p).sum() for p in params)
    grads = torch.autograd.grad(objective, params)
    gradient = max(float(g.abs().max()) for g in grads)
    print("gradient at the two-stage head", gradient)
    assert gradient < 1e-5
    # the physics is the fit's: its values where the fit determined them
    now = torch.stack([module.physics.physical()[n] for n in module.anchor_names()], -1)
    determined = module.anchor_weight > 0
    assert bool(determined.any())
    torch.testing.assert_close(now[determined].detach(), module.anchor_value[determined], rtol=1e-9, atol=1e-12)
    # physics that cannot move: every epoch re-solves the same head, and the start is kept
    frozen = JointAgeModule(joint={"physics_lr": 0.0})
    frozen.build(dm.tensors, tr, dm.regions, dm.channels)
    start = frozen(dm.test_index).detach()
    _fit(frozen, dm, epochs=3)
    assert frozen.selected_epoch == 0
    torch.testing.assert_close(frozen(dm.test_index).detach(), start, rtol=0, atol=1e-9)


def test_the_two_stage_mlp_head_tells_subjects_apart(curves):
    # penalized at every layer, the mlp's two-stage optimum is its zero point: one output for all
    dm = _dm(curves)
    module = JointAgeModule(head="mlp")
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    with torch.no_grad():
        spread = float(module(torch.arange(len(dm.subjects))).std(0).mean())
    print("spread of the mlp's logits over the subjects", spread)
    assert spread > 1e-3


def test_the_anchor_keeps_the_physics_within_the_fits_noise(curves):
    dm = _dm(curves)
    ratios = {}
    for name, joint in (("anchored", {"select": False}),
                        ("free", {"select": False, "anchor": 0.0, "fidelity": 0.0})):
        pl.seed_everything(0, verbose=False)
        module = JointAgeModule(lam=1.0, joint=joint)
        module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
        assert module.render_rms_ratio(dm.tensors, dm.train_index) == pytest.approx(1.0, abs=0.01)   # the fit itself
        ratios[name] = _fit(module, dm, epochs=8).render_rms_ratio(dm.tensors, dm.train_index)
    print("render RMS over the fit's", ratios)      # measured anchored 1.02, free 3.1
    assert ratios["anchored"] < 1.1
    assert ratios["free"] > ratios["anchored"] + 0.5


def _val_loss(module, dm) -> float:
    v = dm.val_index
    with torch.no_grad():
        return float(module.age_loss_of(module(v), {"group": dm.tensors["group"][v], "age": dm.tensors["age"][v]}))


@pytest.mark.parametrize("seed", [1, 2])
def test_the_selected_epoch_is_never_worse_on_validation_than_the_start(curves, seed):
    """Physics let loose (no anchor): the kept state's validation age loss is at most the start's,
    and the module holds it at the end of fit."""
    dm = _dm(curves, seed=seed)
    pl.seed_everything(seed, verbose=False)
    module = JointAgeModule(lam=1.0, joint={"physics_lr": 0.05, "anchor": 0.0, "fidelity": 0.0})
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    start = _val_loss(module, dm)
    _fit(module, dm, epochs=6)
    print("start", start, "selected epoch", module.selected_epoch, "validation age loss", module.selection.score)
    assert module.selected_epoch is not None and module.selection.score <= start
    assert _val_loss(module, dm) == pytest.approx(module.selection.score, rel=1e-12)


def test_joint_training_learns_a_planted_age_effect_and_not_a_null_one_fast(tmp_path):
    """Fixed seeds, 24 subjects at 40 px: balanced accuracy over the held-out (validation + test)
    subjects of the planted cohort (slope + 0.2 per decade) beats the null cohort's by a margin."""
    t = time.perf_counter()
    held_out = {}
    for effect in (0.2, 0.0):
        path = synthetic_cohort(tmp_path / f"c{effect}", CohortOptions(subjects=24, size=40, age_effect=effect),
                                progress=False)
        dm = FaceCurvesDataModule(regions=["forehead", "left_cheek", "right_cheek"], batch_size=8,
                                  fractions=(0.5, 0.25, 0.25))
        dm.load_curves(extract_curves(load_dataset(path), progress=False))
        pl.seed_everything(0, verbose=False)
        module = _fit(JointAgeModule(), dm, epochs=5)
        held = torch.cat([dm.val_index, dm.test_index])
        pred, target = module.predict_groups(held), dm.tensors["group"][held]
        recalls = [float((pred[target == k] == k).double().mean()) for k in range(4) if bool((target == k).any())]
        held_out[effect] = sum(recalls) / len(recalls)
    seconds = time.perf_counter() - t
    print("held-out balanced accuracy", held_out, f"{seconds:.1f} s")
    assert held_out[0.2] > held_out[0.0] + 0.25
    assert held_out[0.0] < 0.45
    assert seconds < 60
