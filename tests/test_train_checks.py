"""`torchskin train`: every option checked before any work, in one line naming the option (exit 2)."""
import pytest

from torchskin import cli

CASES = [
    (["--model.model", "bogus"], "model.model: unknown 'bogus'; expected one of ['lambertian'"),
    (["--data.fractions", "[0.6, 0.3, 0.3]"], "data.fractions: expected three non-negative numbers summing to 1"),
    (["--data.fractions", "[1.2, -0.1, -0.1]"], "data.fractions: expected three non-negative numbers summing to 1"),
    (["--trainer.max_epochs", "-5"], "trainer: `max_epochs` must be a non-negative integer or -1"),
    (["--model.bounds", "{slope: [1.0, 0.1]}"], "model.bounds.slope: expected [lower, upper] with lower < upper"),
    (["--model.bounds", "{slop: [0.1, 1.0]}"], "model.bounds: unknown parameter 'slop'; did you mean 'slope'"),
    (["--model.fixed", "{nn: 1.3}"], "model.fixed: unknown parameter 'nn'; did you mean 'n'?"),
    (["--model.fixed", "{n: 9.0}"], "model.fixed.n: expected a value in [1.0, 2.5] (absorptive-exponential), got 9.0"),
    (["--model.fit_method", "newton"], "model.fit_method: unknown 'newton'; expected one of ['grid', 'gradient'"),
    (["--model.normalization", "weird"], "model.normalization: unknown 'weird'; expected one of ['max', 'scale'"),
    (["--seed_everything", "-1"], "seed_everything: expected an integer in [0, 4294967295], got -1"),
    (["--model.joint.start", "twostage"], "joint.start: unknown 'twostage'; did you mean 'two-stage'?"),
    (["--model.joint.anchor", "-2"], "joint.anchor: expected a number ≥ 0.0, got -2.0"),
    (["--model.head_options.age_loss", "hinge"], "head_options.age_loss: expected one of ('ce', 'mse'), got 'hinge'"),
    (["--data.loading.num_workers", "-1"], "loading.num_workers: expected an integer ≥ 0, got -1"),
]


def _argv(tmp_path, extra):
    return ["train", "--quiet", "--data.cohort_dir", str(tmp_path / "cohorts"), "--data.subjects", "8",
            "--data.size", "32", "--trainer.max_epochs", "1", "--trainer.default_root_dir", str(tmp_path / "runs"),
            *extra]


def _refused(tmp_path, capsys, extra) -> str:
    assert cli.main(_argv(tmp_path, extra)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "cohorts").exists() and not (tmp_path / "runs").exists()    # nothing rendered
    return err


@pytest.mark.parametrize("extra, message", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_train_refuses_a_bad_option_before_any_work(tmp_path, capsys, extra, message):
    assert message in _refused(tmp_path, capsys, extra)


def test_train_refuses_a_checkpoint_that_is_not_one(tmp_path, capsys):
    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint\n")
    err = _refused(tmp_path, capsys, ["--ckpt_path", str(text)])
    assert f"ckpt_path: {text}: not a checkpoint" in err


def test_train_names_a_cohort_dir_that_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "cohort.txt"
    blocker.write_text("x\n")
    assert cli.main(_argv(tmp_path, ["--data.cohort_dir", str(blocker)])) == 2
    err = capsys.readouterr().err.strip()
    assert f"data.cohort_dir: {blocker} is a file; expected a folder" in err and len(err.splitlines()) == 1


def test_fit_and_test_checks_the_config_first(tmp_path):
    from torchskin.errors import ConfigError
    from torchskin.training.run import fit_and_test

    with pytest.raises(ConfigError, match="model.fit_method: unknown 'newton'"):
        fit_and_test({"model": {"fit_method": "newton"}, "data": {"cohort_dir": str(tmp_path / "c")}})
    assert not (tmp_path / "c").exists()


@pytest.fixture(scope="module")
def tiny_cohorts(tmp_path_factory):
    from torchskin.training.cohorts import ensure_cohort

    root = tmp_path_factory.mktemp("ddp") / "cohorts"
    ensure_cohort(root, 8, 0.02, 40, 0)
    return root


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["ddp", "ddp_spawn"])
def test_train_runs_under_ddp_with_two_processes_and_reports_once(tiny_cohorts, tmp_path, strategy):
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(repo), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torchskin.cli", "train", "--quiet", "--data.cohort_dir", str(tiny_cohorts),
           "--data.subjects", "8", "--data.size", "40", "--data.fractions", "[0.5, 0.25, 0.25]",
           "--data.batch_size", "2", "--trainer.max_epochs", "1", "--trainer.default_root_dir", str(tmp_path),
           "--trainer.accelerator", "cpu", "--trainer.devices", "2", "--trainer.strategy", strategy]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=400)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert sum(line.startswith("test_balanced_accuracy ") for line in lines) == 1, out.stdout
    (ckpt,) = [line for line in lines if line.startswith("checkpoint ")]
    assert Path(ckpt.split(" ", 1)[1]).is_file()
