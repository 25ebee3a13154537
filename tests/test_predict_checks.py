"""Training and predicting on curves without data, and the checks of ``torchskin predict``'s inputs."""
import csv
import math
import os
import subprocess
import sys

import pytest
import pytorch_lightning as pl
import torch

from torchskin.cli import main
from torchskin.faces import REGION_NAMES, write_dataset
from torchskin.models import build_model
from torchskin.training import FaceCurvesDataModule, JointAgeModule
from torchskin.training.run import TRAINER_DEFAULTS, fit_and_test

AGES = [22, 27, 33, 36, 44, 47, 55, 61, 24, 38, 42, 58, 29, 31, 49, 52]


def _dataset(path, nose=True, subjects=16, size=40):
    """A small capture dataset: sphere normals, a flash frame shaded by them, four regions (no nose
    label with ``nose=False``)."""
    g = torch.Generator().manual_seed(0)
    y, x = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    inside = x ** 2 + y ** 2 < 0.97
    z = torch.sqrt((1 - x ** 2 - y ** 2).clamp_min(0))
    normals = torch.where(inside, torch.stack([x, -y, z]), torch.zeros(3, size, size))
    regions = torch.zeros(size, size, dtype=torch.int64)
    regions[(y < -0.3) & inside] = 1
    regions[(y >= -0.3) & (x < -0.2) & inside] = 2
    regions[(y >= -0.3) & (x > 0.2) & inside] = 3
    if nose:
        regions[(y >= -0.3) & (x.abs() <= 0.2) & inside] = 4
    rows, frames = [], {}
    for i in range(subjects):
        sid = f"s{i:02d}"
        rows.append({"subject": sid, "age": AGES[i], "gender": "F", "skin_type": 3, "cosmetics": "no"})
        albedo = 0.3 + 0.4 * torch.rand(3, 1, 1, generator=g)
        flash = (albedo * z ** (1.0 + 0.5 * torch.rand(1, generator=g))).clamp(0, 0.95) * inside
        frames[sid] = {"flash_cross": flash, "normals": normals, "regions": regions}
    return write_dataset(path, rows, frames)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(checkpoint path, dataset with a nose region, the same subjects without one)."""
    root = tmp_path_factory.mktemp("predict")
    data = _dataset(root / "faces")
    pl.seed_everything(0, verbose=False)
    dm = FaceCurvesDataModule(dataset=str(data), batch_size=4, fractions=(0.5, 0.25, 0.25))
    trainer = pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": 1, "enable_checkpointing": True,
                            "default_root_dir": str(root / "run")})
    trainer.fit(JointAgeModule(lam=0.5), dm)
    return trainer.checkpoint_callback.best_model_path, data, _dataset(root / "no_nose", nose=False)


def _curves(nose_points, K=35, seed=0):
    """Curves ``(S, 4, 3, K)`` of the absorptive model; subject s's nose has its first
    ``nose_points[s]`` points (the rest weight 0, as a region of few pixels)."""
    S = len(nose_points)
    g = torch.Generator().manual_seed(seed)
    truth = build_model("absorptive-exponential", batch_shape=(S, 4, 3), dtype=torch.float64)
    with torch.no_grad():
        truth.set(slope=0.2 + 0.3 * torch.rand(S, 4, 3, generator=g, dtype=torch.float64),
                  beta=0.3 + 0.5 * torch.rand(S, 4, 3, generator=g, dtype=torch.float64), n=1.37)
    theta = torch.deg2rad(torch.linspace(1, 69, K, dtype=torch.float64)).expand(S, 4, 3, K).contiguous()
    phi = torch.full_like(theta, math.pi)
    with torch.no_grad():
        radiance = truth(theta, theta, phi)
    weight = torch.ones_like(radiance)
    for s, n in enumerate(nose_points):
        weight[s, 3, :, n:] = 0
    radiance = torch.where(weight > 0, radiance, torch.zeros_like(radiance))
    ages = torch.tensor(AGES[:S], dtype=torch.float64)
    return {"radiance": radiance, "weight": weight, "theta_i": theta, "theta_s": theta, "phi_s": phi, "age": ages,
            "group": torch.div(ages.clamp(20, 59) - 20, 10, rounding_mode="floor").long()}


def test_curves_without_data_are_masked_in_the_head_not_passed_off_as_defaults():
    # the nose of the size-48 demo cohort: most subjects have no bin of it, the others 1 to 4
    points = [4, 2, 0, 0, 0, 3, 2, 0, 0, 1, 0, 9]
    tensors = _curves(points)
    module = JointAgeModule(lam=0.5)
    train = torch.arange(8)
    module.build(tensors, train, REGION_NAMES, ("R", "G", "B"))
    fitted = torch.tensor([n >= 4 for n in points])       # 3 free parameters: 4 points at least
    assert torch.equal(module.has_curve[:, 3], fitted[:, None].expand(-1, 3))
    assert bool(module.has_curve[:, :3].all())
    nose_slope = module.physics.physical()["slope"][:, 3, 1].detach()
    print("nose slope", nose_slope.tolist())
    # the training mean of a feature is over the subjects whose curve was fitted
    index = module.features.index("slope") + 3 * (3 * len(module.features)) + len(module.features)
    assert module.feature_mean[index] == pytest.approx(float(nose_slope[0]), rel=1e-12)
    everyone = torch.arange(len(points))
    before = module(everyone).detach()
    with torch.no_grad():   # what the physics holds where there was no data does not reach the head
        slope = module.physics.physical()["slope"]
        missing = ~module.has_curve
        module.physics.set(slope=torch.where(missing, torch.full_like(slope, 1.9), slope))
    torch.testing.assert_close(module(everyone).detach(), before, rtol=0, atol=1e-12)
    out = module.predict_step({"index": everyone, **tensors})
    assert torch.equal(out["missing"], missing)


def test_predict_reports_a_region_without_data_per_subject(trained, tmp_path):
    ckpt, _, no_nose = trained
    assert main(["predict", "--checkpoint", ckpt, "--data", str(no_nose), "--out", str(tmp_path / "p")]) == 0
    rows = list(csv.DictReader((tmp_path / "p" / "predictions.csv").open()))
    assert list(rows[0]) == ["subject", "age_group", "p_20", "p_30", "p_40", "p_50", "without_data"]
    assert len(rows) == 16 and {r["without_data"] for r in rows} == {"nose"}
    assert main(["predict", "--checkpoint", ckpt, "--data", str(trained[1]), "--out", str(tmp_path / "q")]) == 0
    assert {r["without_data"] for r in csv.DictReader((tmp_path / "q" / "predictions.csv").open())} == {""}


def _torch_file(path, obj):
    torch.save(obj, path)
    return path


NOT_CHECKPOINTS = {
    "text": (lambda p: (p.write_text("epoch 3\n"), p)[1], "not a torch checkpoint (it starts with b'epoch 3"),
    "empty": (lambda p: (p.write_bytes(b""), p)[1], "an empty file, not a checkpoint"),
    "png": (lambda p: (p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64)), p)[1], "not a torch checkpoint"),
    "state dict": (lambda p: _torch_file(p, {"weight": torch.zeros(3)}), "missing state_dict, hyper_parameters"),
    "folder": (lambda p: (p.mkdir(), p)[1], "is a folder, not a checkpoint file"),
    "no layout": (lambda p: _torch_file(p, {"state_dict": {}, "hyper_parameters": {}, "epoch": 1}),
                  "missing joint_layout"),
    "truncated": (lambda p: (p.write_bytes(_torch_file(p, {"x": torch.zeros(1000)}).read_bytes()[:3000]), p)[1],
                  "a truncated or damaged torch file"),
}


@pytest.mark.parametrize("kind", list(NOT_CHECKPOINTS))
def test_predict_refuses_what_is_not_a_checkpoint_in_one_line(trained, tmp_path, capsys, kind):
    make, words = NOT_CHECKPOINTS[kind]
    path = make(tmp_path / "model.ckpt")
    code = main(["predict", "--checkpoint", str(path), "--data", str(trained[1]), "--out", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("torchskin predict: error: --checkpoint:") and words in err, err
    assert not (tmp_path / "p").exists()


def test_predict_refuses_batch_size_zero(trained, tmp_path, capsys):
    ckpt, data, _ = trained
    assert main(["predict", "--checkpoint", ckpt, "--data", str(data), "--out", str(tmp_path / "p"),
                 "--batch-size", "0"]) == 2
    err = capsys.readouterr().err
    assert err == "torchskin predict: error: --batch-size: expected at least 1 subject, got 0\n"
    assert not (tmp_path / "p").exists()


def test_predict_one_level_too_high_names_the_datasets_inside(trained, tmp_path, capsys):
    ckpt, data, _ = trained
    assert main(["predict", "--checkpoint", ckpt, "--data", str(data.parent), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing subjects.csv" in err, err
    assert "holds datasets (faces, no_nose)" in err and f"--data {data}" in err, err


class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_checkpoints_load_weights_only_even_when_the_environment_says_otherwise(trained, tmp_path):
    ckpt, data, _ = trained
    marker = tmp_path / "ran"
    bad = _torch_file(tmp_path / "bad.ckpt", {"state_dict": {}, "hyper_parameters": _Payload(marker),
                                              "joint_layout": {}, "pytorch-lightning_version": pl.__version__})
    env = {**os.environ, "TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD": "1"}
    run = subprocess.run([sys.executable, "-m", "torchskin.cli", "predict", "--checkpoint", str(bad), "--data",
                          str(data), "--out", str(tmp_path / "p")], env=env, capture_output=True, text=True)
    assert run.returncode == 2 and "refused: it holds Python objects" in run.stderr, run.stderr
    assert not marker.exists()
    # resuming training from it: Lightning's loader, weights-only too
    os.environ["TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD"] = "1"
    try:
        with pytest.raises(Exception, match="Weights only load failed"):
            fit_and_test({"data": {"dataset": str(data), "fractions": [0.5, 0.25, 0.25]},
                          "trainer": {"max_epochs": 1}, "ckpt_path": str(bad)})
    finally:
        del os.environ["TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD"]
    assert not marker.exists()


@pytest.mark.slow
def test_the_demo_size_cohort_passes_no_default_physics_to_the_head(tmp_path):
    from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort

    path = synthetic_cohort(tmp_path / "c", CohortOptions(subjects=12, size=48), progress=False)
    dm = FaceCurvesDataModule(dataset=str(path), batch_size=4, fractions=(0.5, 0.25, 0.25))
    dm.load_curves(extract_curves(load_dataset(path), progress=False))
    module = JointAgeModule()
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    params = module.physics.physical()
    at_default = (params["slope"] == 0.5) & (params["beta"] == 0.5)
    print("curves at the defaults", int(at_default.sum()), "without data", int((~module.has_curve).sum()))
    assert bool((~module.has_curve).any())
    # every curve still at the model's defaults is one the head does not see
    assert not bool((at_default & module.has_curve).any())
