"""The default configs ship inside the package: ``torchskin config``, the commands that use them, and
an installed (not editable) wheel that runs from any folder without writing into its install folder."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from torchskin import cli
from torchskin.config import config_base_dir, load_packaged_config, packaged_config_text, packaged_configs
from torchskin.errors import ConfigError
from torchskin.sweep.runner import SweepConfig

REPO = Path(__file__).resolve().parents[1]


def test_packaged_configs_write_below_the_working_folder():
    assert packaged_configs() == ("age_study", "curet", "joint", "sweep")
    joint = load_packaged_config("joint")
    assert joint["trainer"]["default_root_dir"] == "out/joint" and joint["data"]["cohort_dir"] == "out/cohort"
    assert load_packaged_config("sweep")["out"] == "out/sweep"
    assert load_packaged_config("curet")["out"] == "out/curet_comparison"
    assert load_packaged_config("age_study")["cohort"]["subjects"] == 48
    assert config_base_dir(None) == Path(".") and config_base_dir("a/b.yaml") == Path("a")
    with pytest.raises(ConfigError, match="'nope' is not a packaged config; expected one of age_study, curet"):
        packaged_config_text("nope")


def test_config_command_prints_writes_and_refuses(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["config", "joint"]) == 0
    assert capsys.readouterr().out == packaged_config_text("joint")
    assert cli.main(["config", "sweep", "--out", "mine/sweep.yaml"]) == 0
    assert capsys.readouterr().out == "wrote mine/sweep.yaml\n"
    written = tmp_path / "mine" / "sweep.yaml"
    assert written.read_text() == packaged_config_text("sweep")
    # a written copy's relative paths are against its own folder
    assert SweepConfig.from_yaml(written).out.resolve() == (tmp_path / "mine" / "out" / "sweep").resolve()

    written.write_text("edited\n")
    for argv, expected in ((["config", "sweep", "--out", str(written)], f"--out: {written} exists; pass --overwrite"),
                           (["config", "nope", "--out", "new.yaml"], "config name: 'nope' is not a packaged config; "
                                                                     "expected one of age_study, curet, joint, sweep"),
                           (["config", "joint", "--out", "mine"], "--out: mine is a folder; expected a file path")):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
    assert written.read_text() == "edited\n" and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    assert cli.main(["config", "sweep", "--out", str(written), "--overwrite"]) == 0
    assert written.read_text() == packaged_config_text("sweep")


def test_age_study_without_config_reads_the_packaged_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["age-study", "--print-config", "--subjects", "6"]) == 0
    printed = capsys.readouterr().out
    assert "subjects: 6" in printed and "permutations: 99" in printed
    assert list(tmp_path.iterdir()) == []


def _files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


@pytest.mark.slow
def test_installed_wheel_runs_from_any_folder(tmp_path):
    """``pip install`` of a copy of the sources (not editable) into a fresh venv; its commands run from
    an unrelated folder, with the packaged configs, and write nothing into the install folder."""
    source, venv, work = tmp_path / "source", tmp_path / "venv", tmp_path / "work"
    for name in ("pyproject.toml", "README.md"):
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / name, source / name)
    shutil.copytree(REPO / "torchskin", source / "torchskin", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")

    def run(*args, cwd=tmp_path):
        done = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{args}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
        return done.stdout

    run(sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", venv)
    python = venv / "bin" / "python"
    run(python, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index", "-q", source)
    shutil.rmtree(source)                                  # the installed copy alone from here on
    installed = Path(run(python, "-c", "import torchskin; print(torchskin.__file__)").strip()).parent
    assert installed.is_relative_to(venv) and (installed / "configs" / "joint.yaml").is_file()
    before = _files(venv)
    work.mkdir()
    torchskin = venv / "bin" / "torchskin"
    assert run(torchskin, "config", "joint", cwd=work) == (REPO / "torchskin" / "configs" / "joint.yaml").read_text()
    assert "subjects: 48" in run(torchskin, "age-study", "--print-config", cwd=work)
    out = run(torchskin, "train", "--data.subjects", "8", "--data.size", "32", "--trainer.max_epochs", "1", cwd=work)
    assert "test_balanced_accuracy" in out and "checkpoint out/joint/lightning_logs/version_0/" in out, out
    assert (work / "out" / "cohort").is_dir() and list((work / "out" / "joint").rglob("*.ckpt"))
    assert _files(venv) == before
