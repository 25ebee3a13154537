"""Every value of an age-study or sweep config checked before any work: one line naming the key."""
import pytest

from torchskin.sweep import expand_grid


def test_grid_trials_own_their_values():
    grid = {"bounds": [{"slope": [0.1, 1.0]}], "bounds.beta": [[0.1, 0.5], [0.2, 0.9]]}
    trials = expand_grid({"model": "rh-exponential"}, grid)
    betas = [t.config["bounds"]["beta"] for t in trials]
    assert betas == [[0.1, 0.5], [0.2, 0.9]]
    assert [t.overrides["bounds.beta"] for t in trials] == betas
    assert trials[0].config != trials[1].config
    assert grid["bounds"] == [{"slope": [0.1, 1.0]}]          # the grid itself is left as given


# ---- the age study: every name and value inside a section, at the door -------------------------------
from torchskin import cli  # noqa: E402

AGE_STUDY_CASES = [
    ("fit: {fixed: {nn: 1.3}}", "fit.fixed: unknown parameter 'nn'; did you mean 'n'?"),
    ("cohort: {age_effect: {bogus: 0.1}}", "cohort.age_effect (absorptive-exponential): unknown parameter 'bogus'"),
    ("fit: {bounds: {absorptive-exponential: {slop: [0.1, 1.0]}}}",
     "fit.bounds.absorptive-exponential: unknown parameter 'slop'; did you mean 'slope'"),
    ("fit: {bounds: {absorptive-exponential: {slope: [1.0, 0.1]}}}",
     "fit.bounds.absorptive-exponential.slope: expected [lower, upper] with lower < upper"),
    ("fit: {bounds: {absorptive-exponential: {beta: [0.1]}}}", "fit.bounds.absorptive-exponential.beta: expected"),
    ("classification: {pairs: [[20, 99]]}", "classification.pairs: expected pairs of two different age groups "
                                           "out of [20, 30, 40, 50], got [20, 99]"),
    ("classification: {pairs: [[30, 30]]}", "classification.pairs:"),
    ("classification: {parameters: [bogus]}", "classification.parameters: unknown parameter 'bogus'"),
    ("recovery: {parameters: [bogus]}", "recovery.parameters: unknown parameter 'bogus'"),
    ("recovery: {model: oren-nayar, parameters: [beta]}", "recovery.parameters: none of ['beta'] is a parameter"),
    ("models: [lambertian]\nclassification: {parameters: [beta]}", "classification.parameters: none of ['beta']"),
    ("models: [lambertian]\nrecovery: {model: jensen}", "recovery.model: 'jensen' is not one of the study's models"),
    ("figures: {subject: 999}", "figures.subject: expected an index in [0, 47] (48 subjects)"),
    ("figures: {subject: S999}", "figures.subject: 'S999' is not a subject of the study"),
    ("cohort: {read_noise: .inf}", "cohort.read_noise: expected a finite number, got inf"),
    ("cohort: {bits: 12}", "cohort.bits: unknown 12; expected one of [8, 16, 'npy']"),
    ("cohort: {motion: spin}", "cohort.motion: unknown 'spin'"),
    ("curves: {weights: bogus}", "curves.weights: unknown 'bogus'"),
    ("curves: {bin_angle: bogus}", "curves.bin_angle: unknown 'bogus'"),
    ("curves: {mode: pixels, bin_angle: center}", "curves.bin_angle: 'center' needs curves.mode 'bins'"),
    ("curves: {align: 'yes'}", "curves.align: unknown 'yes'"),
    ("classification: {regions: [chin]}", "classification.regions: unknown 'chin'"),
    ("classification: {channels: [Q]}", "classification.channels: unknown 'Q'"),
    ("cohort: {seed: 1180591620717411303424}", "cohort.seed: expected a value in [0, 4294967295]"),
    ("classification: {seed: 4294967296}", "classification.seed: expected a value in [0, 4294967295]"),
    ("cohort: {model: lambertian}", "cohort.age_effect: cohort.model 'lambertian' has no roughness parameter"),
    ("cohort: {size: 16}", "cohort.size: expected a value ≥ 32"),
]


@pytest.mark.parametrize("print_config", [True, False], ids=["print-config", "run"])
@pytest.mark.parametrize("text, message", AGE_STUDY_CASES, ids=[c[0] for c in AGE_STUDY_CASES])
def test_age_study_refuses_a_bad_name_or_value_at_the_door(tmp_path, capsys, text, message, print_config):
    config = tmp_path / "study.yaml"
    config.write_text(text + "\n")
    out = tmp_path / "out"
    argv = ["age-study", "--config", str(config), "--out", str(out), "--quiet"]
    assert cli.main(argv + ["--print-config"] * print_config) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.yaml"]      # nothing rendered or written


def test_age_study_accepts_the_names_it_knows(tmp_path, capsys):
    config = tmp_path / "study.yaml"
    config.write_text("cohort: {model: lambertian, age_effect: {albedo: 0.01}, motion: null, bits: npy}\n"
                      "fit: {fixed: {n: 1.4}, bounds: {rh-exponential: {beta: [0.05, 0.9]}}}\n"
                      "classification: {regions: [nose], channels: [R], pairs: [[20, 50]], parameters: [roughness]}\n"
                      "recovery: {parameters: [albedo]}\ncurves: {align: false}\nfigures: {subject: S003}\n")
    assert cli.main(["age-study", "--config", str(config), "--print-config"]) == 0
    assert "subject: S003" in capsys.readouterr().out


def test_age_study_checks_the_figure_subject_against_the_dataset(tmp_path, capsys):
    from torchskin.faces import write_dataset
    import torch

    rows = [{"subject": s, "age": 31, "gender": "F", "skin_type": 3, "cosmetics": "no"} for s in ("a", "b")]
    normals = torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 8, 8)
    frames = {r["subject"]: {"flash_cross": torch.rand(3, 8, 8), "normals": normals} for r in rows}
    write_dataset(tmp_path / "d", rows, frames)
    config = tmp_path / "study.yaml"
    config.write_text("figures: {subject: 2}\n")
    argv = ["age-study", "--config", str(config), "--data", str(tmp_path / "d"), "--print-config"]
    assert cli.main(argv) == 2
    assert "figures.subject: expected an index in [0, 1] (2 subjects)" in capsys.readouterr().err
    config.write_text("figures: {subject: b}\n")
    assert cli.main(argv) == 0


# ---- sweeps: every trial's resolved config checked before the first trial runs -----------------------
import yaml  # noqa: E402

from torchskin.sweep import SweepConfig, run_sweep  # noqa: E402


def _sweep(tmp_path, trial, base, grid) -> SweepConfig:
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"trial": trial, "out": "out", "base": base, "grid": grid}))
    return SweepConfig.from_yaml(path)


SWEEP_CASES = [
    ("fit-recovery", {"method": "newton"}, {"seed": [0, 1]}, "fit-recovery: method: unknown 'newton'"),
    ("fit-recovery", {"normalization": "weird"}, {"seed": [0]}, "fit-recovery: normalization: unknown 'weird'"),
    ("fit-recovery", {"model": "rh-exponential"}, {"bounds": [{"slope": [0.1, 1.0]}, {"slop": [0.1, 1.0]}]},
     "fit-recovery: bounds: unknown parameter 'slop'"),
    ("joint", {"data": {"subjects": 8}}, {"model.fit_method": ["gradient", "newton"]},
     "model.fit_method: unknown 'newton'"),
    ("joint", {"data": {"subjects": 8}}, {"trainer.strategy": ["auto", "bogus"]},
     "trainer: You selected an invalid strategy name: `strategy='bogus'`"),
    ("joint", {"data": {"subjects": 8}}, {"trainer.max_epochs": [1, -5]}, "trainer: `max_epochs` must be"),
    ("joint", {"data": {"subjects": 8}}, {"model.bounds": [None, {"slop": [0.1, 1.0]}]},
     "model.bounds: unknown parameter 'slop'"),
]


@pytest.mark.parametrize("trial, base, grid, message", SWEEP_CASES, ids=[str(c[2]) for c in SWEEP_CASES])
def test_sweep_checks_every_trial_before_the_first_runs(tmp_path, trial, base, grid, message):
    from torchskin.errors import ConfigError

    if trial == "joint":
        base = {**base, "data": {**base["data"], "cohort_dir": str(tmp_path / "cohorts")}}
    cfg = _sweep(tmp_path, trial, base, grid)
    with pytest.raises(ConfigError, match="^trial ") as info:
        run_sweep(cfg)
    assert message in str(info.value) and "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]        # no trial ran, nothing written


def test_sweep_on_an_unreachable_ray_address_fails_in_one_line_at_once(tmp_path, capsys):
    import socket
    import time

    from torchskin import cli

    with socket.socket() as s:            # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = _sweep(tmp_path, "fit-recovery", {"curves": 4, "bins": 4}, {"seed": [0]})
    start = time.monotonic()
    argv = ["sweep", "--quiet", "--config", str(tmp_path / "sweep.yaml"), "--backend", "ray",
            "--ray-address", f"127.0.0.1:{port}"]
    assert cli.main(argv) == 2
    assert time.monotonic() - start < 30
    err = capsys.readouterr().err.strip()
    assert f"ray address 127.0.0.1:{port}: no Ray cluster reachable" in err and len(err.splitlines()) == 1, err
    assert not config.out.exists()
