"""The command line as a user meets it: help, data lookup, errors, interrupts and output files (tiny inputs)."""
import argparse
import importlib.util
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torchskin import __version__, cli
from torchskin.studies import curet as brdf_comparison
from torchskin.config import data_dir, load_config, resolve_path
from torchskin.errors import ConfigError, InputError
from torchskin.io import atomic_path, prepare_output_dir, write_text

REPO = Path(__file__).resolve().parents[1]


def _tiny_curet(folder: Path, samples: int = 3, k: int = 24, seed: int = 0) -> Path:
    """A CUReT folder of ``samples`` Oren–Nayar-like curves at ``k`` random geometries."""
    g = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    tv, ti = g.uniform(0.1, 1.2, k), g.uniform(0.1, 1.2, k)
    pv, pi = g.uniform(-np.pi, np.pi, k), g.uniform(-np.pi, np.pi, k)
    rows = [f"{j + 1} {tv[j]:.6f} {pv[j]:.6f} {ti[j]:.6f} {pi[j]:.6f}" for j in range(k)]
    (folder / "table.txt").write_text("\n".join(rows) + "\n")
    brdf = [" ".join(f"{0.3 + 0.1 * s + 0.05 * np.cos(tv[j]):.6f}" for j in range(k)) for s in range(samples)]
    (folder / "abrdf.dat").write_text("\n".join(f"{s + 1} {b}" for s, b in enumerate(brdf)) + "\n")
    (folder / "samples.tsv").write_text("sample\tname\n" + "".join(f"{s + 1}\tTiny {s + 1}\n" for s in range(samples)))
    return folder


def _tiny_config(folder: Path, models=("lambertian", "oren-nayar"), **extra) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"models: [{', '.join(models)}]", "table_samples: []", "extra_samples: [1]", "figure_samples: [1]",
             "sphere_samples: []"] + [f"{k}: {v}" for k, v in extra.items()]
    path = folder / "tiny.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def no_data_env(monkeypatch):
    monkeypatch.delenv("TORCHSKIN_DATA", raising=False)


# ---- help, version, the dispatcher --------------------------------------------------

def test_help_says_what_the_tool_does_and_every_option_has_help(capsys):
    parser = cli.build_parser()
    text = parser.format_help()
    assert "light-scattering models" in text and "compare-curet" in text and "--version" in text
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) >= {"plot-model", "fit-brdf", "compare-curet"}
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{name} {action.option_strings[0]}: no help text"
                shown = p._get_formatter()._expand_help(action)
                if action.default not in (None, False):
                    assert "default" in shown, f"{name} {action.option_strings[0]}: help does not give the default"
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and __version__ in capsys.readouterr().out
    description = " ".join(parser.description.split())
    assert all(name in description for name in sub.choices), description


@pytest.mark.parametrize("argv", [["fit-brdf", "--model", "nope"], ["fit-brdf", "--threads", "0"], []])
def test_argument_errors_are_one_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and err.startswith("torchskin"), err
    assert "error:" in err and "usage" not in err


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    data = _tiny_curet(tmp_path / "curet")
    assert cli.main(["fit-brdf", "--data", str(data), "--sample", "7", "--model", "lambertian"]) == 2
    err = capsys.readouterr().err
    print(err)
    assert err == f"torchskin fit-brdf: error: sample 7 is not in {data} (have 1–3)\n", err
    cfg = _tiny_config(tmp_path / "cfg", models=("lambertian", "lambert"))
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "models: unknown 'lambert'; did you mean 'lambertian'?" in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("error", [RuntimeError, ValueError, KeyError])
def test_an_internal_error_is_not_passed_off_as_bad_input(tmp_path, monkeypatch, capsys, error):
    # not an InputError: a failure of the program, which propagates instead of becoming "error: …", exit 2
    assert not issubclass(error, InputError)
    data = _tiny_curet(tmp_path / "curet")

    def broken(*a, **k):
        raise error("internal failure")

    monkeypatch.setattr(brdf_comparison, "fit", broken)
    with pytest.raises(error, match="internal failure"):
        cli.main(["fit-brdf", "--data", str(data), "--sample", "1", "--model", "lambertian"])
    assert "error:" not in capsys.readouterr().err


def test_an_internal_error_shows_its_traceback_exit_1(tmp_path):
    data = _tiny_curet(tmp_path / "curet")
    code = ("import sys, torchskin.studies.curet as c\n"
            "def broken(*a, **k): raise ValueError('internal failure')\n"
            "c.fit = broken\n"
            "from torchskin.cli import main\n"
            f"sys.exit(main(['fit-brdf', '--data', {str(data)!r}, '--sample', '1', '--model', 'lambertian']))\n")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    print(proc.stderr[-800:])
    assert proc.returncode == 1, proc.stderr
    assert "Traceback (most recent call last)" in proc.stderr and "in broken" in proc.stderr
    assert proc.stderr.rstrip().splitlines()[-1] == "ValueError: internal failure"
    assert "error: internal failure" not in proc.stderr


def test_a_folder_as_config_is_named_a_directory(tmp_path, capsys):
    assert cli.main(["compare-curet", "--config", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a directory" in err and "no such file" not in err


def test_threads_and_quiet_are_applied(tmp_path, monkeypatch, no_data_env):
    seen = {}
    monkeypatch.setattr(torch, "set_num_threads", lambda n: seen.setdefault("threads", n))
    data = _tiny_curet(tmp_path / "curet")
    assert cli.main(["fit-brdf", "--data", str(data), "--sample", "1", "--model", "lambertian", "--threads", "3",
                     "--quiet"]) == 0
    assert seen["threads"] == 3
    with pytest.raises(SystemExit) as exc:
        cli.main(["fit-brdf", "--sample", "1", "--threads", "0"])
    assert exc.value.code == 2


def test_without_threads_torch_keeps_its_own_choice(tmp_path, monkeypatch, no_data_env):
    seen = []
    monkeypatch.setattr(torch, "set_num_threads", seen.append)
    data = _tiny_curet(tmp_path / "curet")
    assert cli.main(["fit-brdf", "--data", str(data), "--sample", "1", "--model", "lambertian", "--quiet"]) == 0
    assert seen == []


# ---- data location ------------------------------------------------------------------

def test_data_defaults_to_the_environment_variable(tmp_path, monkeypatch, capsys):
    _tiny_curet(tmp_path / "curet")
    monkeypatch.setenv("TORCHSKIN_DATA", str(tmp_path))
    assert cli.main(["fit-brdf", "--sample", "2", "--model", "lambertian"]) == 0
    assert "CUReT sample 2 Tiny 2 [gray], 24 points" in capsys.readouterr().out


def test_missing_data_is_one_line_naming_path_and_variable(tmp_path, monkeypatch, capsys, no_data_env):
    assert cli.main(["fit-brdf", "--sample", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "TORCHSKIN_DATA" in err and "--data" in err
    monkeypatch.setenv("TORCHSKIN_DATA", str(tmp_path / "nowhere"))
    assert cli.main(["fit-brdf", "--sample", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path / "nowhere" / "curet") in err and "TORCHSKIN_DATA" in err
    with pytest.raises(FileNotFoundError, match="--data"):
        data_dir(tmp_path / "missing", "curet")


# ---- config -------------------------------------------------------------------------

def test_load_config_errors_name_file_and_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("models: [lambertian]\nout: [x\ntie_slopes: true\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:3:\d+: YAML syntax error"):
        load_config(p)
    p.write_bytes(b"out: r\xe9sultats\n")
    with pytest.raises(ConfigError, match="byte offset 6"):
        load_config(p)
    p.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(p)
    p.write_text("")
    assert load_config(p) == {}
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_config(tmp_path / "nope.yaml")
    assert resolve_path("~/x", "/base") == Path.home() / "x"


def test_cli_yaml_and_unknown_key_errors_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text("models: [lambertian\n")
    assert cli.main(["compare-curet", "--config", str(p), "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.yaml:2" in err
    p.write_text("modles: [lambertian]\n")
    assert cli.main(["compare-curet", "--config", str(p), "--data", str(tmp_path)]) == 2
    assert "unknown key 'modles'; did you mean 'models'? valid keys: data, out," in capsys.readouterr().err
    p.write_text("models: lambertian\n")
    assert cli.main(["compare-curet", "--config", str(p), "--data", str(tmp_path)]) == 2
    assert "models: expected a list of str, got 'lambertian'" in capsys.readouterr().err


@pytest.mark.parametrize("line, message", [
    ("normalisation: max", "unknown key 'normalisation'; did you mean 'normalization'?"),
    ("normalization: maximum", "normalization: unknown 'maximum'; did you mean 'max'?"),
    ("tie_slopes: 1", "tie_slopes: expected bool, got 1"),
    ("table_samples: [2]", "table_samples: unknown 2; expected one of [1, 3, 7,"),
    ("extra_samples: [62]", "extra_samples: expected a value in [1, 61], got 62"),
    ("figure_samples: [1, '3']", "figure_samples: expected a list of int, got [1, '3']"),
    ("out: null", "out: expected str, got None"),
    ("models: []", "models: expected at least one registry name"),
    ("fit_options: {strats: 2}", "fit_options: unknown key 'strats'; did you mean 'starts'?"),
    ("fit_options: {method: fast}", "fit_options.method: unknown 'fast'; expected one of"),
    ("fit_options: {max_iter: 0}", "fit_options.max_iter: expected a value ≥ 1, got 0"),
    ("fit_options: {max_memory: 256e6}", "fit_options.max_memory: expected float, got '256e6'"),
])
def test_compare_curet_config_is_checked_whole_before_anything_is_created(tmp_path, monkeypatch, capsys, line,
                                                                          message):
    data = _tiny_curet(tmp_path / "curet")
    cfg = _tiny_config(tmp_path / "cfg")
    key = line.split(":")[0] + ":"
    cfg.write_text("".join(k for k in cfg.read_text().splitlines(True) if not k.startswith(key)) + line + "\n")
    monkeypatch.setattr(brdf_comparison, "fit", lambda *a, **k: pytest.fail("fitted with a bad config"))
    out = tmp_path / "new" / "o"
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    print(err)
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not (tmp_path / "new").exists()


def test_fit_options_schema_mirrors_fit():
    import dataclasses
    import inspect

    from torchskin.fitting import fit

    accepted = inspect.signature(fit).parameters
    for f in dataclasses.fields(brdf_comparison.FitOptions):
        assert f.name in accepted and f.default == accepted[f.name].default, f.name


def test_compare_curet_table_samples_missing_from_the_data_are_refused_before_the_fits(tmp_path, monkeypatch,
                                                                                       capsys):
    data = _tiny_curet(tmp_path / "curet")                          # samples 1–3: no 7
    cfg = _tiny_config(tmp_path / "cfg")
    cfg.write_text(cfg.read_text().replace("table_samples: []", "table_samples: [1, 7]"))
    monkeypatch.setattr(brdf_comparison, "fit", lambda *a, **k: pytest.fail("fitted before checking the samples"))
    before = sorted(p.name for p in tmp_path.iterdir())
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    print(err)
    assert err.count("\n") == 1 and f"table_samples: [7] are not in {data} (have 3 samples)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_compare_curet_resolves_paths_against_the_config_folder(tmp_path, monkeypatch, capsys, no_data_env):
    _tiny_curet(tmp_path / "sets" / "curet")
    cfg = _tiny_config(tmp_path / "configs", data="../sets/curet", out="../results")
    monkeypatch.chdir(tmp_path / "sets")                            # not where the config is
    old = os.umask(0o027)
    try:
        assert cli.main(["compare-curet", "--config", str(cfg)]) == 0
    finally:
        os.umask(old)
    out = tmp_path / "results"
    assert {p.name for p in out.iterdir()} == {".torchskin-output.json", "curet_fits.csv", "report.md",
                                              "prediction_sample_1.png"}
    for p in out.iterdir():
        assert p.stat().st_mode & 0o777 == 0o640                   # the umask's mode, not mkstemp's 0600
    assert "fitted 2 models to 3 samples" in capsys.readouterr().out


def test_compare_curet_reports_table_3_2_without_the_gaussian_models(tmp_path, capsys, no_data_env):
    data = _tiny_curet(tmp_path / "curet")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("models: [absorptive-exponential, lambertian]\ntable_samples: [1]\nextra_samples: []\n"
                   "figure_samples: []\nsphere_samples: []\n")
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "o")]) == 0
    text = (tmp_path / "o" / "report.md").read_text()
    table = text.split("## Table 3.2")[1].split("##")[0]
    assert "| Felt (1) |" in table and "## All samples" in text
    assert "Table 3.3" not in text and "Table 3.4" not in text     # they need all four of the new and R–H models


def test_experiment_script_shares_the_command(tmp_path, capsys, no_data_env):
    spec = importlib.util.spec_from_file_location("curet_comparison", REPO / "experiments" / "curet_comparison.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    data = _tiny_curet(tmp_path / "curet")
    cfg = _tiny_config(tmp_path, models=("lambertian",))
    assert script.main(["--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "report.md").is_file()
    assert script.main(["--config", str(cfg), "--data", str(tmp_path / "none")]) == 2
    assert "none" in capsys.readouterr().err
    sub = next(a for a in script.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    usage = " ".join(sub.choices["compare-curet"].format_usage().split())
    assert "[--config CONFIG]" in usage, usage                        # optional: it has a default


# ---- output files -------------------------------------------------------------------

def test_atomic_writes_get_the_umask_mode_and_clean_up_on_interrupt(tmp_path):
    old = os.umask(0o002)
    try:
        path = write_text(tmp_path / "a.txt", "one")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o664
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert path.read_text() == "one" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    with pytest.raises(IsADirectoryError):
        write_text(tmp_path, "x")


def test_output_folder_is_checked_before_the_work(tmp_path, monkeypatch, capsys):
    data = _tiny_curet(tmp_path / "curet")
    cfg = _tiny_config(tmp_path / "cfg")
    monkeypatch.setattr(brdf_comparison, "fit", lambda *a, **k: pytest.fail("fitted before checking the output"))
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and is not a folder" in err
    assert cli.main(["plot-model", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err

    def refuse(path, *args):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr("torchskin.io.os.open", refuse)
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Permission denied" in err and "Traceback" not in err
    # the error names the user's folder, not the write probe inside it
    assert err.startswith(f"torchskin compare-curet: error: {tmp_path / 'o'}: ") and "probe" not in err, err
    with pytest.raises(FileExistsError):
        prepare_output_dir(blocker)


# ---- undecodable data files ---------------------------------------------------------

def test_undecodable_data_files_name_file_and_offset(tmp_path, capsys):
    data = _tiny_curet(tmp_path / "curet")
    raw = (data / "abrdf.dat").read_bytes()
    (data / "abrdf.dat").write_bytes(raw[:10] + b"\xff" + raw[11:])
    assert cli.main(["fit-brdf", "--data", str(data), "--sample", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "abrdf.dat" in err and "byte offset 10" in err

    from torchskin.data import merl, utia
    from torchskin.data.images import read_image

    values = np.zeros(utia.SHAPE)
    values.reshape(-1)[5] = np.nan                                  # C order: value 5 starts at byte 40
    utia_path = tmp_path / "x.bin"
    values.astype("<f8").tofile(utia_path)
    with pytest.raises(ValueError, match="byte offset 40"):
        utia.load(utia_path)
    table = np.zeros((3, *merl.DIMS))
    table.reshape(-1)[2] = np.inf
    merl_path = tmp_path / "x.binary"
    with open(merl_path, "wb") as fh:
        fh.write(np.asarray(merl.DIMS, dtype="<i4").tobytes() + table.astype("<f8").tobytes())
    with pytest.raises(ValueError, match="byte offset 28"):                 # 12-byte header + 2 × 8
        merl.load(merl_path)
    png = tmp_path / "broken.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)
    with pytest.raises(ValueError, match="broken.png: not a decodable image"):
        read_image(png)


# ---- interrupts ---------------------------------------------------------------------

def test_an_interrupted_fit_stops_the_whole_comparison(tmp_path, monkeypatch, capsys):
    data = _tiny_curet(tmp_path / "curet")
    cfg = _tiny_config(tmp_path / "cfg")
    real_fit = brdf_comparison.fit

    def interrupted_second(name, *a, **k):
        res = real_fit(name, *a, **k)
        if name == "oren-nayar":                                     # as fit() returns after a Ctrl-C
            res.interrupted = True
            res.status[...] = "interrupted"
        return res

    monkeypatch.setattr(brdf_comparison, "fit", interrupted_second)
    out = tmp_path / "o"
    before = [p.name for p in tmp_path.iterdir()]
    assert cli.main(["compare-curet", "--config", str(cfg), "--data", str(data), "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted (SIGINT)" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == sorted(before)   # nothing new left


def test_fit_brdf_exits_130_after_an_interrupted_fit(tmp_path, monkeypatch, capsys, recwarn):
    data = _tiny_curet(tmp_path / "curet")

    def interrupted(*a, **k):
        warnings.warn("grid search interrupted: returning the best grid points found so far")
        res = real_fit(*a, **k)
        res.status[...] = "interrupted"
        return res

    real_fit = brdf_comparison.fit
    monkeypatch.setattr(brdf_comparison, "fit", interrupted)
    assert cli.main(["fit-brdf", "--data", str(data), "--sample", "1", "--model", "lambertian"]) == 130
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert not [w for w in recwarn if "interrupted" in str(w.message)]  # the fit's own warning is not repeated


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_the_command_process(tmp_path, sig, code):
    data = _tiny_curet(tmp_path / "curet", samples=400, k=60)
    cfg = _tiny_config(tmp_path / "cfg", models=("absorptive-exponential", "absorptive-gaussian", "rh-exponential",
                                                  "rh-gaussian", "jensen", "oren-nayar"))
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "torchskin.cli", "compare-curet", "--config", str(cfg),
                             "--data", str(data), "--out", str(out)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    # the run writes into a fresh folder beside --out, swapped in when it finishes
    while not list(tmp_path.glob(".o.new-*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)                                                   # inside the fits
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert stderr.strip().count("\n") == 0 and "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists() and not list(tmp_path.glob(".o.*"))      # nothing written, no orphan


def test_capture_demo_skips_missing_data_sets(tmp_path, capsys):
    from torchskin.data.images import write_png

    spec = importlib.util.spec_from_file_location("capture_demo", REPO / "experiments" / "capture_demo.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    frame = torch.rand(1, 16, 20, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    write_png(tmp_path / "data" / "polarization" / "fruits_IMX250MZR.png", frame, bits=16)
    out = tmp_path / "out"
    assert demo.main(["--data", str(tmp_path / "data"), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    for name in ("psm", "yaleB02", "diligent_normals"):
        assert f"note: skipping {name}: no folder {tmp_path / 'data' / name}" in text
    assert "polarization: (16, 20) raw → (8, 10) DOP" in text and (out / "fruits_dop.png").is_file()
    assert demo.main(["--data", str(tmp_path / "empty"), "--out", str(out)]) == 2
