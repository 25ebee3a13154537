"""The age study's edges as a user meets them: a config checked whole before any work, interrupts
that stop with 130/143 at any stage leaving nothing new, outputs swapped in whole."""
import os
import signal
import stat

import pytest
import yaml

from small_study import SMALL, cohort, config  # noqa: F401 (fixtures)
from torchskin import cli
from torchskin.io import staged_output
from torchskin.output_manifest import MANIFEST, manifest_text
from torchskin.studies.age import pipeline, workflow


@pytest.mark.parametrize("text, message", [
    ("cohort: {subjets: 4}\n", "unknown key 'subjets'; did you mean 'subjects'"),
    ("models: [nosuch]\n", "unknown model 'nosuch'; the registry has"),
    ("fit: {method: fast}\n", "fit.method: unknown 'fast'"),
    ("classification: {folds: 1}\n", "classification.folds: expected a value ≥ 2, got 1"),
    ("cohort: {size: 100000}\n", "GiB to render"),
])
def test_bad_config_is_one_line_exit_2_and_creates_nothing(tmp_path, capsys, text, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    out = tmp_path / "new" / "run"
    assert cli.main(["age-study", "--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    print(err)
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not (tmp_path / "new").exists()


def test_flags_override_the_config_and_print_config_shows_it(config, capsys):
    assert cli.main(["age-study", "--config", str(config), "--seed", "7", "--subjects", "5", "--size", "64",
                     "--models", "oren-nayar,lambertian", "--print-config"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)
    assert cfg["cohort"]["seed"] == 7 and cfg["cohort"]["subjects"] == 5 and cfg["cohort"]["size"] == 64
    assert cfg["models"] == ["oren-nayar", "lambertian"] and cfg["classification"]["permutations"] == 19
    assert cli.main(["age-study", "--config", str(config), "--subjects", "1", "--print-config"]) == 2
    assert "cohort.subjects: expected a value ≥ 2, got 1" in capsys.readouterr().err


def test_data_one_level_too_high_suggests_the_folder_below(cohort, tmp_path, capsys):
    assert cli.main(["age-study", "--data", str(cohort.parent), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"did you mean {cohort}?" in err and not (tmp_path / "o").exists()


def _signal_in(monkeypatch, module, name, signum):
    real = getattr(module, name)

    def stop(*args, **kwargs):
        os.kill(os.getpid(), signum)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, stop)


STAGES = [(workflow, "synthetic_cohort"), (workflow, "extract_curves"), (pipeline, "fit_cohort"),
          (pipeline, "classify"), (workflow, "write_outputs")]


@pytest.mark.parametrize("stage", range(len(STAGES)), ids=[s[1] for s in STAGES])
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["INT", "TERM"])
def test_a_signal_at_any_stage_exits_128_plus_and_leaves_nothing(cohort, config, tmp_path, monkeypatch, capsys,
                                                                  stage, signum, code):
    _signal_in(monkeypatch, *STAGES[stage], signum)
    previous = tmp_path / "run"
    previous.mkdir()
    (previous / "report.md").write_text("previous run")
    (previous / "config.yaml").write_text("previous config")
    # a previous study's (its manifest lists them): replaced without --overwrite
    (previous / MANIFEST).write_text(manifest_text("torchskin age-study", ["config.yaml", "report.md"]))
    data = [] if STAGES[stage][1] == "synthetic_cohort" else ["--data", str(cohort)]
    assert cli.main(["age-study", "--config", str(config), "--out", str(tmp_path / "new"), "--quiet", *data]) == code
    assert "interrupted" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    assert cli.main(["age-study", "--config", str(config), "--out", str(previous), "--quiet", *data]) == code
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "study.yaml"]
    assert sorted(p.name for p in previous.iterdir()) == [MANIFEST, "config.yaml", "report.md"]
    assert (previous / "report.md").read_text() == "previous run"


def test_a_cohort_rendered_before_an_interrupt_is_kept_and_reused(config, tmp_path, monkeypatch, capsys):
    _signal_in(monkeypatch, pipeline, "fit_cohort", signal.SIGINT)
    out = tmp_path / "run"
    assert cli.main(["age-study", "--config", str(config), "--out", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err
    kept, = tmp_path.glob(".run.cohort-*")
    print(err)
    assert f"the rendered cohort is kept in {kept}" in err and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [kept.name, "study.yaml"]
    frames = {p.relative_to(kept): p.stat().st_ino for p in kept.rglob("*") if p.is_file()}
    assert (kept / "truth.csv").is_file() and len(frames) > 4 * 6

    monkeypatch.undo()
    monkeypatch.setattr(workflow, "synthetic_cohort", lambda *a, **k: pytest.fail("the kept cohort was rendered again"))
    assert cli.main(["age-study", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "study.yaml"]     # the kept cohort is spent
    assert {p: (out / "cohort" / p).stat().st_ino for p in frames} == frames       # the same files, linked


def test_staged_output_swaps_whole_cleans_leftovers_and_follows_the_umask(tmp_path):
    out = tmp_path / "run"
    (tmp_path / ".run.new-dead").mkdir()                     # left by a SIGKILL
    with staged_output(out) as tmp:
        (tmp / "report.md").write_text("old")
        (tmp / "parameters_age_jensen.png").write_text("old model")
    old = os.umask(0o027)
    try:
        with staged_output(out) as tmp:
            (tmp / "report.md").write_text("new")
            (tmp / "cohort").mkdir()
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "cohort", "report.md"]     # no file of the old run
    assert stat.S_IMODE(out.stat().st_mode) == 0o750 and stat.S_IMODE((out / "cohort").stat().st_mode) == 0o750
    link = tmp_path / "link"
    link.symlink_to(out)
    with staged_output(link) as tmp:
        (tmp / "report.md").write_text("via link")
    assert link.is_symlink() and (link / "report.md").read_text() == "via link"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "run"]


def test_staged_output_refuses_a_foreign_folder_unless_overwrite(tmp_path):
    (tmp_path / "mine.txt").write_text("keep")
    with pytest.raises(FileExistsError, match="--overwrite"):
        with staged_output(tmp_path):
            pass
    assert (tmp_path / "mine.txt").read_text() == "keep"
    with staged_output(tmp_path, overwrite=True) as tmp:
        (tmp / "report.md").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "mine.txt", "report.md"]   # mine.txt kept


def test_staged_output_policy_previous_output_foreign_folder_and_failures(tmp_path):
    owned = ("report.md", "config.yaml")
    out = tmp_path / "a" / "b" / "run"
    with pytest.raises(KeyboardInterrupt):
        with staged_output(out, owned) as tmp:
            (tmp / "report.md").write_text("half")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []                     # the parents it made are gone again
    out = tmp_path / "run"
    out.mkdir()
    (out / "report.md").write_text("mine")                    # no manifest: not a previous output
    with pytest.raises(FileExistsError, match="holds other files than a previous output"):
        with staged_output(out, owned):
            pytest.fail("entered a folder that is not a previous output")
    (out / "report.md").unlink()
    with staged_output(out, owned) as tmp:                     # an empty folder: written into
        for name in ("report.md", "config.yaml", "extra.png"):
            (tmp / name).write_text("mine" if name == "report.md" else "old")
    with pytest.raises(RuntimeError):
        with staged_output(out, owned) as tmp:
            (tmp / "report.md").write_text("new")
            raise RuntimeError("the run failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "config.yaml", "extra.png", "report.md"]
    assert (out / "report.md").read_text() == "mine"
    with staged_output(out, owned) as tmp:                     # a previous output: replaced whole
        (tmp / "report.md").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "report.md"] and (out / "report.md").read_text() == "new"
    (tmp_path / "file").write_text("")
    with pytest.raises(FileExistsError, match="is not a folder"):
        with staged_output(tmp_path / "file", owned, overwrite=True):
            pass


def test_rerun_reuses_the_finished_cohort(config, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["age-study", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    first = capsys.readouterr().out
    print(first)
    assert 3 <= first.count("\n") <= 6 and "report:" in first and "roughness–age" in first
    stamp = (out / "cohort" / "truth.csv").stat().st_ino
    assert stat.S_IMODE((out / "cohort").stat().st_mode) == 0o777 & ~_umask()
    assert cli.main(["age-study", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    assert (out / "cohort" / "truth.csv").stat().st_ino == stamp           # linked, not rendered again
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "study.yaml"]


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_saturated_pixels_are_masked_and_a_dark_subject_is_skipped_by_name(cohort, tmp_path):
    import shutil

    import cv2
    import numpy as np

    data = tmp_path / "cohort"
    shutil.copytree(cohort, data)
    bright = data / "S001" / "flash_cross.png"
    img = cv2.imread(str(bright), cv2.IMREAD_UNCHANGED)
    img[:, : img.shape[1] // 2] = np.iinfo(img.dtype).max                       # the left half clipped
    cv2.imwrite(str(bright), img)
    dark = data / "S002" / "flash_cross.png"
    cv2.imwrite(str(dark), np.zeros_like(cv2.imread(str(dark), cv2.IMREAD_UNCHANGED)))
    cfg = pipeline.check_config(yaml.safe_load(SMALL))
    study, files = workflow.age_study(cfg, data, tmp_path / "out")
    print(study.curves.saturated, study.origin.skipped)
    assert study.curves.saturated["S001"] > 0.2 * img.shape[0] * img.shape[1] and study.curves.saturated["S003"] == 0
    res = study.fits.results["lambertian"]
    assert (np.asarray(res.status)[study.fits.subjects.index("S002")] == "no_data").all()
    assert any(s.startswith("S002 (forehead; R, G, B): no signal") for s in study.origin.skipped)
    text = files["report.md"].read_text()
    assert "Saturated pixels" in text and "S002 (forehead; R, G, B): no signal" in text
