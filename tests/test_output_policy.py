"""The output-folder policy as a user meets it: a previous output is known by the manifest its
command wrote, only the files it lists are replaced, a user's files are never removed, an --out
over the input is refused, and a second signal does not change the exit status."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from small_study import SMALL, cohort, config  # noqa: F401 (fixtures)
from torchskin import __version__, cli
from torchskin.capture import LightStage, render_capture
from torchskin.data.photometric import sphere_normals
from torchskin.errors import InputError
from torchskin.io import check_apart, staged_output
from torchskin.output_manifest import MANIFEST, read_manifest

REPO = Path(__file__).resolve().parents[1]
ALIGN = ["--quiet", "--method", "dis", "--no-flash"]


def _capture(folder: Path) -> Path:
    """A still sphere of skin-like color under the ideal stage, as (H, W, 3) float .npy frames."""
    n, mask = sphere_normals(24, dtype=torch.float64)
    n, mask = F.pad(n[None], (8,) * 4), F.pad(mask[None, None], (8,) * 4)
    albedo = torch.tensor([0.6, 0.5, 0.4], dtype=torch.float64).reshape(1, 3, 1, 1) * mask
    cap = render_capture(LightStage.ideal(), n, albedo, mask)
    folder.mkdir()
    for frame, img in cap.images.items():
        if frame != "flash_co":
            np.save(folder / f"{frame}.npy", img[0].permute(1, 2, 0).numpy())
    return folder


def _tree(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


# ---- a previous output is what its manifest lists -------------------------------------

def test_age_study_refuses_a_folder_of_its_names_without_a_manifest(config, tmp_path, capsys):
    my = tmp_path / "my"
    my.mkdir()
    (my / "report.md").write_text("x\n")
    (my / "config.yaml").write_text("a: 1\n")
    (my / "thesis.tex").write_text("precious\n")
    before = _tree(my)
    assert cli.main(["age-study", "--config", str(config), "--out", str(my), "--quiet"]) == 2
    _one_line_error(capsys, "holds other files than a previous output", MANIFEST, "--overwrite")
    assert _tree(my) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my", "study.yaml"]        # no cohort rendered beside


def test_align_refuses_a_folder_of_its_names_without_a_manifest(tmp_path, capsys):
    cap = _capture(tmp_path / "cap")
    b = tmp_path / "B"
    b.mkdir()
    (b / "report.md").write_text("my report\n")
    np.save(b / "C.npy", np.zeros((2, 2, 3)))
    (b / "notes.txt").write_text("my notes\n")
    before = _tree(b)
    assert cli.main(["align", "--capture", str(cap), "--out", str(b), *ALIGN]) == 2
    _one_line_error(capsys, "holds other files than a previous output", "--overwrite")
    assert _tree(b) == before


def test_a_rerun_replaces_only_the_files_its_manifest_lists(tmp_path, capsys):
    cap = _capture(tmp_path / "cap")
    out = tmp_path / "out"
    assert cli.main(["align", "--capture", str(cap), "--out", str(out), *ALIGN]) == 0
    manifest = read_manifest(out)
    assert manifest.command == "torchskin align" and manifest.version == __version__
    assert {"report.md", "C.npy", "flow_X.npy"} <= manifest.files and MANIFEST not in manifest.files
    assert manifest.files == set(_tree(out)) - {MANIFEST}
    (out / "notes.txt").write_text("mine\n")                                 # added by the user afterwards
    (out / "mine").mkdir()
    (out / "mine" / "plot.png").write_text("mine too\n")
    (out / "report.md").write_text("stale\n")
    assert cli.main(["align", "--capture", str(cap), "--out", str(out), *ALIGN]) == 0
    assert (out / "notes.txt").read_text() == "mine\n" and (out / "mine" / "plot.png").read_text() == "mine too\n"
    assert (out / "report.md").read_text() != "stale\n"
    assert read_manifest(out).files == manifest.files                        # the user's files are not listed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap", "out"]       # nothing left beside


def test_files_a_previous_output_listed_and_the_new_one_does_not_write_are_removed(tmp_path):
    out = tmp_path / "run"
    with staged_output(out, command="demo") as tmp:
        (tmp / "report.md").write_text("one")
        (tmp / "figures").mkdir()
        (tmp / "figures" / "old.png").write_text("old")
    (out / "figures" / "mine.png").write_text("mine")
    (out / "thesis.tex").write_text("precious")
    with staged_output(out, command="demo") as tmp:
        (tmp / "report.md").write_text("two")
    assert _tree(out).keys() == {MANIFEST, "report.md", "figures/mine.png", "thesis.tex"}
    assert (out / "report.md").read_text() == "two"
    assert json.loads((out / MANIFEST).read_text()) == {"command": "demo", "torchskin": __version__,
                                                        "files": ["report.md"]}
    with staged_output(out, command="demo") as tmp:                          # the user's folder is not ours
        (tmp / "report.md").write_text("three")
    assert (out / "figures" / "mine.png").read_text() == "mine"


def test_a_failed_or_interrupted_run_leaves_a_folder_with_user_files_as_it_was(tmp_path):
    out = tmp_path / "run"
    with staged_output(out) as tmp:
        (tmp / "report.md").write_text("one")
    (out / "thesis.tex").write_text("precious")
    before = _tree(out)
    for error in (KeyboardInterrupt, RuntimeError):
        with pytest.raises(error):
            with staged_output(out) as tmp:
                (tmp / "report.md").write_text("half")
                raise error
        assert _tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("text", ["{not json", '{"files": "report.md", "torchskin": "0"}',
                                  '{"command": null, "torchskin": "0", "files": ["../thesis.tex"]}'])
def test_an_unreadable_manifest_is_no_previous_output(tmp_path, text):
    out = tmp_path / "run"
    out.mkdir()
    (out / MANIFEST).write_text(text)
    (out / "report.md").write_text("mine")
    with pytest.raises(FileExistsError, match=f"holds other files than a previous output \\({MANIFEST}"):
        with staged_output(out):
            pytest.fail("entered a folder whose manifest cannot be read")
    assert (out / "report.md").read_text() == "mine"


def test_another_commands_output_is_refused_without_overwrite(tmp_path):
    out = tmp_path / "run"
    with staged_output(out, ("report.md", "curet_fits.csv"), command="torchskin compare-curet") as tmp:
        (tmp / "report.md").write_text("comparison")
        (tmp / "curet_fits.csv").write_text("fits")
    with pytest.raises(FileExistsError, match="lists the output of torchskin compare-curet"):
        with staged_output(out, ("report.md", "C.npy")):
            pytest.fail("entered another command's output")
    with staged_output(out, ("report.md", "C.npy"), overwrite=True, command="torchskin align") as tmp:
        (tmp / "report.md").write_text("alignment")
        (tmp / "C.npy").write_text("frame")
    assert _tree(out).keys() == {MANIFEST, "report.md", "C.npy"}           # the comparison's files removed
    # the same file names, another command: not its previous output either
    with pytest.raises(FileExistsError, match="lists the output of torchskin align"):
        with staged_output(out, ("report.md", "C.npy"), command="torchskin fit-maps"):
            pytest.fail("entered another command's output of the same names")


# ---- --overwrite writes beside a user's files, never over them -------------------------

def test_overwrite_keeps_every_file_and_refuses_to_replace_one(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    with staged_output(out, overwrite=True, command="demo") as tmp:
        (tmp / "report.md").write_text("new")
    assert _tree(out) == {MANIFEST: (out / MANIFEST).read_bytes(), "report.md": b"new", "thesis.tex": b"precious"}
    assert read_manifest(out).files == {"report.md"}

    other = tmp_path / "other"
    other.mkdir()
    (other / "report.md").write_text("mine")                                 # a name the command always writes
    with pytest.raises(FileExistsError, match="holds report.md, which the run would replace"):
        with staged_output(other, overwrite=True):
            pytest.fail("refused only after the work")
    (other / "fits.csv").write_text("mine")                                  # a name known when the run ends
    (other / "report.md").unlink()
    with pytest.raises(FileExistsError, match="holds fits.csv, which the run would replace.*nothing was changed"):
        with staged_output(other, overwrite=True) as tmp:
            (tmp / "report.md").write_text("new")
            (tmp / "fits.csv").write_text("new")
    assert _tree(other) == {"fits.csv": b"mine"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other", "run"]


def test_the_cli_overwrite_writes_beside_the_users_files(config, cohort, tmp_path, capsys):
    my = tmp_path / "my"
    my.mkdir()
    (my / "thesis.tex").write_text("precious\n")
    assert cli.main(["age-study", "--config", str(config), "--data", str(cohort), "--out", str(my), "--quiet",
                     "--overwrite"]) == 0
    assert (my / "thesis.tex").read_text() == "precious\n" and (my / "report.md").is_file()
    assert "thesis.tex" not in read_manifest(my).files and "report.md" in read_manifest(my).files
    assert cli.main(["age-study", "--config", str(config), "--data", str(cohort), "--out", str(my), "--quiet"]) == 0
    assert (my / "thesis.tex").read_text() == "precious\n"


# ---- an --out over the input -------------------------------------------------------------

@pytest.mark.parametrize("where", ["D", "P", "D/out"])
@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]], ids=["plain", "overwrite"])
def test_age_study_refuses_an_out_over_its_data(config, cohort, tmp_path, capsys, where, overwrite):
    import shutil

    data = tmp_path / "P" / "D"
    shutil.copytree(cohort, data)
    before = _tree(tmp_path / "P")
    out = {"D": data, "P": data.parent, "D/out": data / "out"}[where]
    assert cli.main(["age-study", "--config", str(config), "--data", str(data), "--out", str(out), "--quiet",
                     *overwrite]) == 2
    how = {"D": "is", "P": "holds", "D/out": "lies inside"}[where]
    _one_line_error(capsys, f"--out: {out} {how} the input --data {data}")
    assert _tree(tmp_path / "P") == before


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]], ids=["plain", "overwrite"])
def test_align_refuses_an_out_over_its_capture(tmp_path, capsys, overwrite):
    cap = _capture(tmp_path / "c")
    before = _tree(cap)
    for out in (cap, cap / "aligned", tmp_path):
        assert cli.main(["align", "--capture", str(cap), "--out", str(out), *ALIGN, *overwrite]) == 2
        _one_line_error(capsys, f"--out: {out}", "the input --capture", "choose an output folder outside")
    assert _tree(cap) == before and sorted(p.name for p in tmp_path.iterdir()) == ["c"]


def test_check_apart_sees_through_links_and_dots(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (tmp_path / "link").symlink_to(data)
    for out in (tmp_path / "link" / "out", data / "sub" / ".." / "out", tmp_path / "link"):
        with pytest.raises(InputError, match="the input --data"):
            check_apart(out, {"--data": data})
    check_apart(tmp_path / "elsewhere", {"--data": data, "--mask": None, "--gone": tmp_path / "gone"})
    check_apart(tmp_path / "data2", {"--data": data})                        # a name that only starts alike


def test_predict_refuses_an_out_inside_its_dataset_and_creates_nothing(cohort, tmp_path, capsys):
    ckpt = tmp_path / "model.ckpt"
    ckpt.write_bytes(b"not read: the --out check comes first")
    listing = sorted(p.name for p in cohort.iterdir())
    for out in (cohort / "preds", cohort):
        assert cli.main(["predict", "--checkpoint", str(ckpt), "--data", str(cohort), "--out", str(out)]) == 2
        _one_line_error(capsys, f"--out: {out}", f"the input --data {cohort}")
    assert sorted(p.name for p in cohort.iterdir()) == listing               # no preds/ in the dataset


def test_predict_creates_no_output_folder_before_the_input_is_read(cohort, tmp_path, monkeypatch, capsys):
    from torchskin.training import JointAgeModule

    def unreadable(*args, **kwargs):
        raise InputError("model.ckpt: not a checkpoint")

    monkeypatch.setattr(JointAgeModule, "load_from_checkpoint", unreadable)
    ckpt = tmp_path / "model.ckpt"
    ckpt.write_bytes(b"not a checkpoint")
    out = tmp_path / "preds"
    assert cli.main(["predict", "--checkpoint", str(ckpt), "--data", str(cohort), "--out", str(out)]) == 2
    _one_line_error(capsys, "--checkpoint", "not a torch checkpoint")
    assert not out.exists()


# ---- a mount point as --out ----------------------------------------------------------------

def test_root_as_out_is_refused_in_one_line(config, tmp_path, capsys):
    with pytest.raises(FileExistsError, match="output folder: / is a mount point"):
        with staged_output("/", overwrite=True):
            pytest.fail("entered /")
    assert cli.main(["age-study", "--config", str(config), "--out", "/", "--quiet", "--overwrite"]) == 2
    _one_line_error(capsys, "output folder: / is a mount point", "choose a folder inside it")
    cap = _capture(tmp_path / "cap")
    assert cli.main(["align", "--capture", str(cap), "--out", "/", *ALIGN, "--overwrite"]) == 2
    _one_line_error(capsys, "--out: / holds the input --capture")


# ---- a second signal -----------------------------------------------------------------------

NAP = textwrap.dedent("""
    import atexit, sys, time, types
    from pathlib import Path
    from torchskin import cli

    DONE = Path(sys.argv[1])

    def register(sub):
        return sub.add_parser("nap")

    def run(args):
        try:
            print("ready", flush=True)
            time.sleep(60)
        finally:
            time.sleep(0.5)                   # a clean-up that outlasts the second signal
            DONE.write_text("cleaned up")
        return 0

    # an interpreter shutdown that takes a while (torch's, Ray's): a signal may come in it
    atexit.register(time.sleep, 1.0)
    sys.modules["nap"] = types.SimpleNamespace(register=register, run=run)
    cli.COMMANDS = ["nap"]
    sys.argv = ["torchskin", "nap", "--quiet"]
    sys.exit(cli.main())
""")


@pytest.mark.slow
@pytest.mark.parametrize("gap", [0.05, 0.8], ids=["in-the-clean-up", "at-exit"])
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["INT", "TERM"])
def test_a_second_signal_keeps_the_exit_status_and_the_clean_up(tmp_path, sig, code, gap):
    done = tmp_path / "done"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", NAP, str(done)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "ready\n"
    proc.send_signal(sig)
    time.sleep(gap)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert stderr.count("\n") == 1 and f"interrupted ({signal.Signals(sig).name})" in stderr
    assert done.read_text() == "cleaned up"


def test_signal_handlers_come_back_after_an_interrupted_command_called_from_python(tmp_path, monkeypatch, capsys):
    from torchskin.commands import plot_model

    def interrupted(args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        pytest.fail("SIGTERM did not stop the command")

    monkeypatch.setattr(plot_model, "run", interrupted)
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert cli.main(["plot-model", "--out", str(tmp_path / "x.png")]) == 143
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_overwrite_is_given_by_name(tmp_path):
    from torchskin.io import staged_output

    with pytest.raises(TypeError):
        staged_output(tmp_path / "out", ("report.md",), True)
    assert not (tmp_path / "out").exists()
