import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from torchskin.sweep import SweepConfig, expand_grid, run_sweep

REPO = Path(__file__).resolve().parents[1]


def _config(tmp_path, trials_per_seed=1, curves=16, **extra) -> Path:
    cfg = {"trial": "fit-recovery", "out": "out",
           "base": {"model": "rh-exponential", "curves": curves, "bins": 12, "noise": 0.01, "fixed": {"n": 1.37}},
           "grid": {"noise": [0.005, 0.02][:2], "seed": list(range(trials_per_seed))}, **extra}
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _results(out: Path) -> dict:
    return {p.parent.name: p for p in sorted(out.glob("trials/*/result.json"))}


def test_grid_expands_dotted_keys_in_order():
    trials = expand_grid({"a": 1, "opt": {"lr": 0.1}}, {"opt.lr": [0.1, 0.2], "seed": [0, 1, 2]})
    assert len(trials) == 6 and len({t.id for t in trials}) == 6
    assert trials[1].config == {"a": 1, "opt": {"lr": 0.1}, "seed": 1}
    assert trials[5].config["opt"]["lr"] == 0.2
    with pytest.raises(ValueError, match="grid"):
        expand_grid({}, {"a": []})
    with pytest.raises(ValueError, match="goes through"):
        expand_grid({"a": 1}, {"a.b": [1]})


def test_sweep_writes_each_trial_and_the_tables(tmp_path):
    cfg = SweepConfig.from_yaml(_config(tmp_path, 2))
    assert cfg.out == tmp_path / "out"
    records = run_sweep(cfg)
    assert len(records) == 4 and len(_results(cfg.out)) == 4
    rec = json.loads(next(iter(_results(cfg.out).values())).read_text())
    assert set(rec) == {"id", "overrides", "config", "metrics", "seconds"}
    assert rec["metrics"]["slope_abs_error"] < 0.05
    csv_lines = (cfg.out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("trial,noise,seed,")
    md = (cfg.out / "results.md").read_text().splitlines()
    assert md[0].startswith("| noise | seed |") and len(md) == 6
    # a second run finds everything done and changes nothing
    before = {k: p.stat().st_mtime_ns for k, p in _results(cfg.out).items()}
    assert len(run_sweep(cfg)) == 4
    assert before == {k: p.stat().st_mtime_ns for k, p in _results(cfg.out).items()}


def test_sweep_config_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("trial: nope\ngrid: {seed: [0]}\n")
    with pytest.raises(ValueError, match="trial"):
        SweepConfig.from_yaml(bad)
    bad.write_text("trial: fit-recovery\n")
    with pytest.raises(ValueError, match="grid"):
        SweepConfig.from_yaml(bad)
    bad.write_text("trial: fit-recovery\nbase: {color: red}\ngrid: {seed: [0]}\n")
    with pytest.raises(ValueError, match="color"):
        run_sweep(SweepConfig.from_yaml(bad))


def _start(config: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "torchskin.cli", "sweep", "--quiet", "--config", str(config)],
                            env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_for_results(out: Path, proc: subprocess.Popen, n: int = 1, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while len(_results(out)) < n:
        if proc.poll() is not None:
            pytest.fail(f"sweep ended early: {proc.stderr.read().decode()[-500:]}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail("no trial finished in time")
        time.sleep(0.02)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_sweep_resumes_without_losing_or_redoing_trials(tmp_path, sig):
    config = _config(tmp_path, trials_per_seed=4, curves=192)           # 8 trials
    out = tmp_path / "out"
    proc = _start(config)
    _wait_for_results(out, proc)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    rc = proc.returncode
    done = _results(out)
    assert 1 <= len(done) <= 8
    if sig == signal.SIGTERM:
        assert rc == 128 + signal.SIGTERM
        # one line, no warning (with its source line) from the interrupted fit before it
        assert stderr.decode().strip().count("\n") == 0 and b"interrupted" in stderr, stderr
        assert not [p for p in out.rglob(".*") if p.is_file()], "temporary files left behind"
    else:
        assert rc == -signal.SIGKILL
    stamps = {k: (p.stat().st_mtime_ns, p.read_text()) for k, p in done.items()}
    records = run_sweep(SweepConfig.from_yaml(config))
    assert len(records) == 8 and len(_results(out)) == 8
    for k, (mtime, text) in stamps.items():        # finished before the kill: kept, not redone
        p = out / "trials" / k / "result.json"
        assert p.stat().st_mtime_ns == mtime and p.read_text() == text
    assert len((out / "results.csv").read_text().splitlines()) == 9


@pytest.mark.slow
def test_ray_backend_runs_the_same_trials(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'torchskin[distributed]')")
    import ray

    config = _config(tmp_path, 1)
    local = run_sweep(SweepConfig.from_yaml(config, out=tmp_path / "local"))
    try:
        remote = run_sweep(SweepConfig.from_yaml(config, out=tmp_path / "ray"), backend="ray", num_cpus=2)
    finally:
        if ray.is_initialized():
            ray.shutdown()
    assert [r["id"] for r in remote] == [r["id"] for r in local]
    for a, b in zip(local, remote):
        assert a["metrics"] == pytest.approx(b["metrics"], rel=1e-9)


def test_joint_base_paths_are_against_the_folder_of_their_file(tmp_path):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "joint.yaml").write_text("trainer: {default_root_dir: runs}\n"
                                                     "data: {cohort_dir: ../cohort, dataset: null}\n")
    (tmp_path / "sweeps").mkdir()
    path = tmp_path / "sweeps" / "sweep.yaml"
    path.write_text("trial: joint\nbase: ../configs/joint.yaml\ngrid: {model.lam: [0.0]}\n")
    base = SweepConfig.from_yaml(path).base
    assert Path(base["trainer"]["default_root_dir"]).resolve() == (tmp_path / "configs" / "runs").resolve()
    assert Path(base["data"]["cohort_dir"]).resolve() == (tmp_path / "cohort").resolve()
    assert base["data"]["dataset"] is None
    path.write_text("trial: joint\nbase: {data: {cohort_dir: cohort}}\ngrid: {model.lam: [0.0]}\n")
    assert SweepConfig.from_yaml(path).base["data"]["cohort_dir"] == str(tmp_path / "sweeps" / "cohort")


@pytest.mark.slow
def test_joint_trials_train_on_one_cohort_per_cohort_setting(tmp_path):
    cfg = {"trial": "joint", "out": "out",
           "base": {"seed_everything": 0, "trainer": {"max_epochs": 1},
                    "data": {"cohort_dir": str(tmp_path / "cohort"), "subjects": 12, "size": 40,
                             "regions": ["forehead", "left_cheek", "right_cheek"], "channels": ["G"],
                             "fractions": [0.5, 0.25, 0.25], "batch_size": 4}},
           "grid": {"data.age_effect": [0.0, 0.2], "model.lam": [0.0, 0.01]}}
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(cfg))
    records = run_sweep(SweepConfig.from_yaml(path))
    assert len(records) == 4
    # rendered once per age effect, each into the folder of its settings
    folders = sorted(p.parent.name for p in (tmp_path / "cohort").glob("*/subjects.csv"))
    assert folders == ["subjects12-effect0.0-size40-seed0", "subjects12-effect0.2-size40-seed0"]
    by_effect = {}
    for r in records:
        by_effect.setdefault(r["config"]["data"]["age_effect"], []).append(r["metrics"]["val_delta_rms"])
    print(by_effect)
    # λ leaves the held-out physics alone: one value per cohort, and the two cohorts differ
    assert by_effect[0.0][0] == by_effect[0.0][1] and by_effect[0.2][0] == by_effect[0.2][1]
    assert by_effect[0.0][0] != by_effect[0.2][0]
    assert "lam" in (tmp_path / "out" / "results.md").read_text()


@pytest.mark.slow
def test_ray_sweep_stops_on_sigterm_with_one_line(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'torchskin[distributed]')")
    config = _config(tmp_path, trials_per_seed=6, curves=192)           # 12 trials
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "torchskin.cli", "sweep", "--quiet", "--backend", "ray",
                             "--num-cpus", "1", "--config", str(config)], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_results(tmp_path / "out", proc, timeout=240)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    text = stderr.decode()
    assert proc.returncode == 128 + signal.SIGTERM, text
    assert text.strip() == "torchskin sweep: interrupted (SIGTERM); nothing more was written", text
    assert 1 <= len(_results(tmp_path / "out")) < 12


def test_rerun_with_another_base_runs_new_trials_instead_of_reporting_old_ones(tmp_path):
    path = _config(tmp_path, 1, curves=16)
    first = run_sweep(SweepConfig.from_yaml(path))
    raw = yaml.safe_load(path.read_text())
    raw["base"].update(curves=8, bins=10)
    path.write_text(yaml.safe_dump(raw))
    second = run_sweep(SweepConfig.from_yaml(path))
    assert len(second) == 2
    assert {r["id"] for r in first}.isdisjoint(r["id"] for r in second)
    assert all(r["config"]["curves"] == 8 and r["config"]["bins"] == 10 for r in second)
    table = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert len(table) == 3 and all(r["id"] in "\n".join(table) for r in second)


def test_a_result_stored_for_another_config_is_run_again(tmp_path):
    cfg = SweepConfig.from_yaml(_config(tmp_path, 1))
    run_sweep(cfg)
    stored = next(iter(_results(cfg.out).values()))
    record = json.loads(stored.read_text())
    record["config"]["curves"] = 999
    record["metrics"]["slope_abs_error"] = -1.0
    stored.write_text(json.dumps(record))
    records = run_sweep(cfg)
    assert all(r["metrics"]["slope_abs_error"] >= 0 for r in records)
    assert json.loads(stored.read_text())["config"]["curves"] == 16


@pytest.mark.parametrize("key, value", [("seed", 0.5), ("noise", float("nan")), ("noise", -0.1), ("curves", 0),
                                        ("bins", 1), ("curves", "64"), ("seed", True)])
def test_fit_recovery_refuses_values_that_would_give_meaningless_rows(key, value):
    from torchskin.sweep.trials import fit_recovery

    with pytest.raises(ValueError, match=f"{key}: expected"):
        fit_recovery({"model": "rh-exponential", "curves": 4, "bins": 10, key: value})


def _joint_sweep(tmp_path, grid: dict) -> Path:
    cfg = {"trial": "joint", "out": "out",
           "base": {"trainer": {"max_epochs": 1}, "data": {"cohort_dir": str(tmp_path / "cohort"), "subjects": 12,
                                                            "size": 40}},
           "grid": grid}
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.parametrize("grid, message", [
    ({"model.lamm": [0.1]}, "model: unknown key 'lamm'; did you mean 'lam'?"),
    ({"modle.lam": [0.1]}, "joint config: unknown key 'modle'; did you mean 'model'?"),
    ({"trainer.max_epoch": [1]}, "trainer: unknown key 'max_epoch'; did you mean 'max_epochs'"),
    ({"model.lam": [0.0, 0.01, -1.0]}, "model.lam: expected λ ≥ 0, got -1.0"),
    ({"model.lam": [0.0, "big"]}, "model.lam: expected float, got 'big'"),
    ({"model.head": ["linear", "mlpp"]}, "model.head: expected one of"),
    ({"trainer.max_epochs": [1, "ten"]}, "trainer.max_epochs: expected Optional[int], got 'ten'"),
    ({"data.subjects": [12, 2]}, "data.subjects: training, validation and testing need a subject each"),
    ({"data.fractions": [[0.6, 0.2, 0.2], [0.5, 0.5]]}, "data.fractions: expected a list of 3 float"),
    ({"data.fractions": [[0.6, 0.3, 0.3]]}, "data.fractions: expected three non-negative numbers summing to 1"),
    ({"seed_everything": [0, 0.5]}, "seed_everything: expected int, got 0.5"),
])
def test_joint_sweep_checks_every_trial_before_the_first_runs(tmp_path, monkeypatch, capsys, grid, message):
    from torchskin import cli
    from torchskin.sweep import trials

    monkeypatch.setitem(trials.TRIALS, "joint", lambda config: pytest.fail("a trial ran before all were checked"))
    path = _joint_sweep(tmp_path, grid)
    assert cli.main(["sweep", "--config", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    print(err)
    assert err.count("\n") == 1 and err.startswith("torchskin sweep: error: trial ") and message in err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]          # no out/, no cohort/


def test_sweep_out_is_checked_before_the_first_trial(tmp_path, monkeypatch, capsys):
    from torchskin import cli
    from torchskin.sweep import trials

    monkeypatch.setitem(trials.TRIALS, "fit-recovery", lambda config: pytest.fail("a trial ran before --out"))
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    path = _config(tmp_path)
    for out, words in [(blocker, "exists and is not a folder"), (blocker / "sub", "is a file, not a folder")]:
        assert cli.main(["sweep", "--config", str(path), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        print(err)
        assert err.count("\n") == 1 and words in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "sweep.yaml"]
