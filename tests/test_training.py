import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import pytorch_lightning as pl
import torch

from torchskin.cli import main
from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.fitting.losses import normalize, normalize_data
from torchskin.fitting.metrics import delta_rms
from torchskin.training import FaceCurvesDataModule, JointAgeModule, age_group_index, stratified_split
from torchskin.training.cohorts import cohort_folder
from torchskin.training.run import TRAINER_DEFAULTS, fit_and_test

pytestmark = pytest.mark.slow  # Lightning training runs

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    options = CohortOptions(subjects=12, size=48, age_effect=0.05)
    path = synthetic_cohort(tmp_path_factory.mktemp("cohort") / "c", options, progress=False)
    return path, extract_curves(load_dataset(path), progress=False)


def _dm(cohort, **kw):
    path, curves = cohort
    dm = FaceCurvesDataModule(dataset=str(path), **{"batch_size": 4, "fractions": (0.5, 0.25, 0.25), **kw})
    dm.load_curves(curves)
    return dm


def _trainer(tmp_path=None, epochs=3, **kw):
    return pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": epochs, **kw})


def test_age_groups_and_stratified_split():
    ages = torch.tensor([21.0, 29.9, 30.0, 39.0, 45.0, 50.0, 64.0, 25.0, 33.0, 41.0, 52.0, 58.0])
    assert age_group_index(ages).tolist() == [0, 0, 1, 1, 2, 3, 3, 0, 1, 2, 3, 3]
    tr, va, te = stratified_split(ages, (0.5, 0.25, 0.25), seed=3)
    assert sorted(tr.tolist() + va.tolist() + te.tolist()) == list(range(12))
    assert set(age_group_index(ages[tr]).tolist()) == {0, 1, 2, 3}
    assert all(torch.equal(a, b) for a, b in zip((tr, va, te), stratified_split(ages, (0.5, 0.25, 0.25), seed=3)))
    assert not torch.equal(tr, stratified_split(ages, (0.5, 0.25, 0.25), seed=4)[0])
    with pytest.raises(ValueError, match="fractions"):
        stratified_split(ages, (0.5, 0.5, 0.5))


@pytest.mark.parametrize("workers", [0, 2])
def test_datamodule_batches_subjects(cohort, workers):
    dm = _dm(cohort, loading={"num_workers": workers}, regions=["forehead", "nose"], channels=["G"])
    batch = next(iter(dm.train_dataloader()))
    assert batch["radiance"].shape == (4, 2, 1, dm.num_angles) and batch["theta_i"].shape == batch["radiance"].shape
    seen = torch.cat([b["index"] for b in dm.train_dataloader()])
    assert sorted(seen.tolist()) == dm.train_index.tolist()
    val = torch.cat([b["index"] for b in dm.val_dataloader()])
    assert not set(val.tolist()) & set(dm.train_index.tolist())
    with pytest.raises(ValueError, match="regions"):
        _dm(cohort, regions=["chin"])


def _macro_recall(pred, target, classes=4) -> float:
    """Mean recall over the classes present in the targets or the predictions."""
    recalls = [float((pred[target == k] == k).double().mean()) if bool((target == k).any()) else 0.0
               for k in range(classes) if bool((target == k).any() or (pred == k).any())]
    return sum(recalls) / len(recalls)


def test_joint_training_logs_metrics_and_holds_held_out_physics(cohort):
    pl.seed_everything(0, verbose=False)
    dm = _dm(cohort)
    module = JointAgeModule(lam=0.5, joint={"select": False})      # the last epoch's state, as logged
    trainer = _trainer(epochs=3)
    trainer.fit(module, dm)
    logged = {k: float(v) for k, v in trainer.callback_metrics.items()}
    print(logged)
    # the epoch metrics are those of the whole validation split, computed here independently
    val = dm.val_index
    with torch.no_grad():
        logp, age = module.age_outputs(module(val))
        pred = module.physics(dm.tensors["theta_i"][val], dm.tensors["theta_s"][val], dm.tensors["phi_s"][val],
                              index=val)
    assert logged["val_balanced_accuracy"] == pytest.approx(_macro_recall(logp.argmax(-1), dm.tensors["group"][val]))
    assert logged["val_mae"] == pytest.approx(float((age - dm.tensors["age"][val]).abs().mean()), rel=1e-9)
    valid = dm.tensors["weight"][val] > 0
    rad = dm.tensors["radiance"][val]
    dr = delta_rms(normalize_data(rad, valid, "scale"), normalize(pred, rad, valid, dm.tensors["weight"][val], "scale"),
                   valid)
    assert logged["val_delta_rms"] == pytest.approx(float(dr.mean()), rel=1e-6)
    # a 1–2 % fit of the noisy synthetic curves (measured 0.012)
    assert 0.002 < logged["val_delta_rms"] < 0.05
    # the physics of validation/test subjects is still their rendering fit; training subjects moved
    fitted = JointAgeModule(lam=0.5)
    fitted.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    now, start = module.physics.physical(), fitted.physics.physical()
    held = torch.cat([dm.val_index, dm.test_index])
    assert torch.equal(now["slope"][held], start["slope"][held])
    assert not torch.equal(now["slope"][dm.train_index], start["slope"][dm.train_index])
    (row,) = trainer.test(module, dm, verbose=False)
    with torch.no_grad():
        test_age = module.age_outputs(module(dm.test_index))[1]
    assert row["test_mae"] == pytest.approx(float((test_age - dm.tensors["age"][dm.test_index]).abs().mean()))


def test_no_label_leak_shuffled_val_ages(cohort):
    def train(shuffle: bool):
        pl.seed_everything(0, verbose=False)
        dm = _dm(cohort)
        if shuffle:
            v = dm.val_index
            for key in ("age", "group"):
                dm.tensors[key][v] = dm.tensors[key][v.flip(0)]
        # no epoch selection: it reads the validation ages (as a model selection does), not through a gradient
        module = JointAgeModule(lam=1.0, head="mlp", joint={"select": False})
        _trainer(epochs=2, num_sanity_val_steps=0).fit(module, dm)
        return module, dm

    (a, dm), (b, dm_shuffled) = train(False), train(True)
    assert not torch.equal(dm.tensors["age"], dm_shuffled.tensors["age"])
    for name, v in a.physics.physical().items():
        assert torch.equal(v, b.physics.physical()[name]), name
    assert torch.equal(a(dm.val_index), b(dm.val_index))


def test_resume_from_checkpoint_equals_an_uninterrupted_run(cohort, tmp_path):
    def run(epochs, ckpt=None, root=None):
        pl.seed_everything(0, verbose=False)
        module = JointAgeModule(head="ordinal", lam=0.5)
        trainer = _trainer(epochs=epochs, enable_checkpointing=True, default_root_dir=str(root or tmp_path / "x"))
        trainer.fit(module, _dm(cohort), ckpt_path=ckpt)
        return module, trainer

    full, _ = run(4, root=tmp_path / "full")
    _, first = run(2, root=tmp_path / "part")
    ckpt = first.checkpoint_callback.best_model_path
    assert Path(ckpt).is_file()
    resumed, _ = run(4, ckpt=ckpt, root=tmp_path / "part")
    sa, sb = full.state_dict(), resumed.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=0, atol=1e-12, msg=k)


def test_module_errors():
    with pytest.raises(ValueError, match="head_options.age_loss: expected one of"):
        JointAgeModule(head_options={"age_loss": "hinge"})
    with pytest.raises(ValueError, match="head_options: unknown key 'lrr'; did you mean 'lr'"):
        JointAgeModule(head_options={"lrr": 0.1})
    with pytest.raises(ValueError, match="joint.start: unknown 'two_stage'; did you mean 'two-stage'"):
        JointAgeModule(joint={"start": "two_stage"})
    with pytest.raises(ValueError, match=r"joint.anchor: expected a number ≥ 0.0, got -1"):
        JointAgeModule(joint={"anchor": -1})
    with pytest.raises(ValueError, match="features"):
        JointAgeModule(features=["roughness"])
    with pytest.raises(ValueError, match="ordinal"):
        JointAgeModule(head="ordinal", head_options={"age_loss": "mse"})
    with pytest.raises(ValueError, match="head"):
        JointAgeModule(head="transformer")


def test_train_command_runs_lightning_cli(cohort, tmp_path):
    path, _ = cohort
    # no --config: the packaged joint.yaml, its relative paths against the working folder
    cmd = [sys.executable, "-m", "torchskin.cli", "train",
           f"--data.dataset={path}", "--data.fractions=[0.5,0.25,0.25]", "--trainer.max_epochs=1",
           f"--trainer.default_root_dir={tmp_path}", "--model.lam=0.3"]
    env = {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    printed = subprocess.run(cmd + ["--print_config"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert printed.returncode == 0, printed.stderr[-2000:]
    assert "lam: 0.3" in printed.stdout and "max_epochs: 1" in printed.stdout
    assert "cohort_dir: out/cohort" in printed.stdout and "log_every_n_steps: 1" in printed.stdout
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "test_balanced_accuracy" in out.stdout
    (ckpt,) = tmp_path.glob("lightning_logs/version_0/checkpoints/*.ckpt")
    assert f"checkpoint {ckpt}" in out.stdout
    assert "Tip" not in out.stderr and "tensorboardX" not in out.stderr and "Seed set" not in out.stderr, out.stderr
    assert list(tmp_path.glob("lightning_logs/version_0/checkpoints/*.ckpt"))


def test_train_command_paths_help_and_config_errors(tmp_path):
    env = {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}

    def train(*args):
        return subprocess.run([sys.executable, "-m", "torchskin.cli", "train", *args], capture_output=True,
                              text=True, env=env, cwd=tmp_path)

    (tmp_path / "cfg").mkdir()
    config = tmp_path / "cfg" / "joint.yaml"
    config.write_text("trainer:\n  default_root_dir: runs\ndata:\n  cohort_dir: cohort\n")
    printed = train("--config", str(config), "--print_config")
    assert printed.returncode == 0, printed.stderr[-2000:]
    # relative paths are against the config's folder, not the working folder
    assert f"default_root_dir: {tmp_path / 'cfg' / 'runs'}" in printed.stdout
    assert f"cohort_dir: {tmp_path / 'cfg' / 'cohort'}" in printed.stdout
    assert train("--help").stdout.startswith("usage: torchskin train ")
    config.write_text("model:\n  color: red\n")
    for args, words in [(["--config", "nope.yaml"], "no such file"), (["--config", str(tmp_path)], "directory"),
                        (["--config", str(config)], "color")]:
        bad = train(*args)
        assert bad.returncode == 2 and bad.stdout == "", bad.stderr
        assert bad.stderr.startswith("torchskin train: error:") and bad.stderr.count("\n") == 1, bad.stderr
        assert words in bad.stderr


def test_checkpoint_loads_alone_and_predicts(cohort, tmp_path):
    pl.seed_everything(0, verbose=False)
    dm = _dm(cohort)
    module = JointAgeModule(head="mlp", lam=0.5)
    trainer = _trainer(epochs=2, enable_checkpointing=True, default_root_dir=str(tmp_path))
    trainer.fit(module, dm)
    ckpt = trainer.checkpoint_callback.best_model_path
    loaded = JointAgeModule.load_from_checkpoint(ckpt)
    everyone = torch.arange(len(dm.subjects))
    assert loaded.layout == {"subjects": 12, "regions": list(dm.regions), "channels": list(dm.channels)}
    # the same to 1e-9 (measured 1.2e-11 with the mlp head's two-stage solve)
    torch.testing.assert_close(loaded(everyone), module(everyone), rtol=0, atol=1e-9)
    for k in ("feature_mean", "feature_std", "group_ages", "class_weight"):
        assert torch.equal(getattr(loaded, k), getattr(module, k)), k
    # predicting re-fits each subject's physics; the held-out subjects' physics are that fit
    # (frozen in training), so their predictions equal the trained module's
    out = _trainer().predict(loaded, datamodule=dm)
    probabilities = torch.cat([o["probabilities"] for o in out])
    held = torch.cat([dm.val_index, dm.test_index])
    with torch.no_grad():
        expected = module.age_outputs(module(held))[0].exp()
    torch.testing.assert_close(probabilities[held], expected, rtol=0, atol=1e-9)
    torch.testing.assert_close(probabilities.sum(1), torch.ones(12, dtype=torch.float64))
    with pytest.raises(ValueError, match="layout"):
        loaded.on_load_checkpoint({})

    # the command: predictions.csv with a row per subject, written atomically
    path, _ = cohort
    assert main(["predict", "--checkpoint", ckpt, "--data", str(path), "--out", str(tmp_path / "p")]) == 0
    rows = list(csv.DictReader((tmp_path / "p" / "predictions.csv").open()))
    assert list(rows[0]) == ["subject", "age_group", "p_20", "p_30", "p_40", "p_50", "without_data"]
    assert [r["subject"] for r in rows] == list(dm.subjects)
    groups = module.predict_groups(held)
    assert [int(rows[i]["age_group"]) for i in held.tolist()] == [(20, 30, 40, 50)[g] for g in groups.tolist()]
    assert not [p for p in (tmp_path / "p").iterdir() if p.name.startswith(".")]
    assert main(["predict", "--checkpoint", str(tmp_path / "nope.ckpt"), "--data", str(path),
                 "--out", str(tmp_path / "q")]) == 2


def test_a_regressing_head_predicts_ages(cohort, tmp_path):
    pl.seed_everything(0, verbose=False)
    module = JointAgeModule(head_options={"age_loss": "mse"}, lam=0.5)
    trainer = _trainer(epochs=1, enable_checkpointing=True, default_root_dir=str(tmp_path))
    trainer.fit(module, _dm(cohort))
    path, _ = cohort
    assert main(["predict", "--checkpoint", trainer.checkpoint_callback.best_model_path, "--data", str(path),
                 "--out", str(tmp_path / "p")]) == 0
    rows = list(csv.DictReader((tmp_path / "p" / "predictions.csv").open()))
    assert list(rows[0])[-1] == "predicted_age"
    for r in rows:      # the group is the predicted age's (conventions: Faces and age)
        age = float(r["predicted_age"])
        assert int(r["age_group"]) == int(age_group_index(torch.tensor([age]))[0]) * 10 + 20, r
        assert float(r[f"p_{r['age_group']}"]) == 1.0


class _SeenSubjects(pl.Callback):
    """Appends, per rank, each training batch's subjects to ``folder/rank<N>.json``."""

    def __init__(self, folder):
        self.folder = str(folder)

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        with open(os.path.join(self.folder, f"rank{trainer.global_rank}.json"), "a") as f:
            f.write(json.dumps([trainer.current_epoch, batch["index"].tolist()]) + "\n")


@pytest.mark.slow
def test_ddp_ranks_share_the_training_subjects_and_pool_the_metrics(cohort, tmp_path):
    def dm(batch_size):
        d = _dm(cohort, batch_size=batch_size)
        # an even training split (the 5 of the stratified split, less one) so that no rank repeats one
        d.val_index, d.train_index = torch.cat([d.val_index, d.train_index[-1:]]), d.train_index[:-1]
        return d

    metrics = {}
    for name, devices, extra in (("one", 1, {}), ("ddp", 2, {"strategy": "ddp_spawn"})):
        (tmp_path / name).mkdir()
        pl.seed_everything(0, verbose=False)
        trainer = _trainer(epochs=2, accelerator="cpu", devices=devices, callbacks=[_SeenSubjects(tmp_path / name)],
                           **extra)
        # one step per epoch either way: 4 subjects in one batch, or 2 on each rank
        d = dm(4 // devices)
        trainer.fit(JointAgeModule(lam=0.5), d)
        metrics[name] = {k: float(v) for k, v in trainer.callback_metrics.items()}
    train = sorted(d.train_index.tolist())
    seen = [[json.loads(line) for line in (tmp_path / "ddp" / f"rank{r}.json").read_text().splitlines()]
            for r in (0, 1)]
    for epoch in (0, 1):
        a, b = (set(sum((ix for e, ix in rank if e == epoch), [])) for rank in seen)
        print(epoch, sorted(a), sorted(b))
        assert len(a) == len(b) == 2 and not a & b and sorted(a | b) == train
    print(metrics)
    assert set(metrics["ddp"]) == set(metrics["one"])
    for k, v in metrics["one"].items():
        assert metrics["ddp"][k] == pytest.approx(v, rel=1e-6, abs=1e-12), k


def test_cohorts_live_in_folders_named_by_their_settings(cohort, tmp_path):
    path, _ = cohort
    root = tmp_path / "cohorts"
    # the fixture's cohort where the data module looks for its settings: used, not re-rendered
    shutil.copytree(path, cohort_folder(root, 12, 0.05, 48, 0))
    dm = FaceCurvesDataModule(cohort_dir=str(root), subjects=12, age_effect=0.05, size=48,
                              fractions=(0.5, 0.25, 0.25))
    stamp = (dm.data_path / "subjects.csv").stat().st_mtime_ns
    dm.prepare_data()
    dm.setup("fit")
    assert len(dm.subjects) == 12 and (dm.data_path / "subjects.csv").stat().st_mtime_ns == stamp
    # a folder whose record differs from the request is refused, naming what differs
    shutil.copytree(path, cohort_folder(root, 20, 0.0, 64, 5))
    other = FaceCurvesDataModule(cohort_dir=str(root), subjects=20, age_effect=0.0, size=64, loading={"cohort_seed": 5})
    with pytest.raises(ValueError, match="other settings") as info:
        other.prepare_data()
    for words in ("subjects: requested 20, cohort has 12", "age_effect: requested {'slope': 0.0}", "size", "seed"):
        assert words in str(info.value), info.value
    with pytest.raises(FileNotFoundError, match="prepare_data"):
        FaceCurvesDataModule(cohort_dir=str(root), subjects=3, size=32).setup("fit")
    with pytest.raises(ValueError, match="age_effect"):
        FaceCurvesDataModule(cohort_dir=str(root), age_effect=float("nan"))


def test_a_split_without_validation_or_test_subjects_is_refused(tmp_path):
    config = {"trainer": {"max_epochs": 1},
              "data": {"cohort_dir": str(tmp_path / "c"), "subjects": 2, "size": 40, "channels": ["G"]}}
    with pytest.raises(ValueError, match="validation and test need at least one") as info:
        fit_and_test(config)
    print(info.value)
    assert "2 subjects" in str(info.value)
    # the cohort was rendered once into its settings' folder
    assert (cohort_folder(tmp_path / "c", 2, 0.02, 40, 0) / "subjects.csv").is_file()
    with pytest.raises(FileNotFoundError, match="ckpt_path"):
        fit_and_test({**config, "ckpt_path": str(tmp_path / "nope.ckpt")})


def _latest_checkpoint(root: Path, version: int) -> Path | None:
    found = sorted((root / "lightning_logs" / f"version_{version}" / "checkpoints").glob("*.ckpt"))
    return found[-1] if found else None


def _interrupt_after_a_checkpoint(cmd, env, cwd, root: Path, version: int, sig) -> tuple[int, str, Path]:
    """Start ``cmd``, send ``sig`` once it has written a checkpoint; its status, stderr and checkpoint."""
    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 240
    while _latest_checkpoint(root, version) is None:
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            pytest.fail(f"no checkpoint: {proc.communicate()[1][-1500:]}")
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    return proc.returncode, stderr, _latest_checkpoint(root, version)


@pytest.mark.slow
def test_train_command_interrupted_exits_with_one_line_and_resumes(cohort, tmp_path):
    path, _ = cohort
    env = {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    cmd = [sys.executable, "-m", "torchskin.cli", "train",
           f"--data.dataset={path}", "--data.fractions=[0.5,0.25,0.25]", "--trainer.max_epochs=100000",
           f"--trainer.default_root_dir={tmp_path}"]
    rc, stderr, first = _interrupt_after_a_checkpoint(cmd, env, tmp_path, tmp_path, 0, signal.SIGINT)
    assert rc == 130 and stderr.strip() == "torchskin train: interrupted (SIGINT); nothing more was written", stderr
    epoch = torch.load(first, weights_only=False)["epoch"]
    # the checkpoint left resumes: the next run goes on from its epoch (and stops at SIGTERM)
    rc, stderr, later = _interrupt_after_a_checkpoint(cmd + [f"--ckpt_path={first}"], env, tmp_path, tmp_path, 1,
                                                      signal.SIGTERM)
    assert rc == 143 and stderr.strip() == "torchskin train: interrupted (SIGTERM); nothing more was written", stderr
    assert torch.load(later, weights_only=False)["epoch"] > epoch
    missing = subprocess.run(cmd + [f"--ckpt_path={tmp_path / 'nope.ckpt'}"], capture_output=True, text=True,
                             env=env, cwd=tmp_path)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1, missing.stderr
    assert "ckpt_path" in missing.stderr and "no such checkpoint file" in missing.stderr


def test_huge_cohort_size_is_refused_before_rendering(tmp_path):
    from torchskin.errors import ConfigError

    with pytest.raises(ConfigError, match=r"size: 100000 px needs about [\d.]+ GiB to render .* the limit is half") as err:
        FaceCurvesDataModule(cohort_dir=str(tmp_path / "c"), subjects=4, size=100000)
    print(err.value)
    assert not (tmp_path / "c").exists()
    FaceCurvesDataModule(cohort_dir=str(tmp_path / "c"), subjects=4, size=64)  # an ordinary size passes
