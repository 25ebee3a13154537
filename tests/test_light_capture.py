"""The multi-light capture format: lights.csv, its frames, dataset.yaml, mask and normals; each bad input
is one line with exit status 2 and nothing created."""
import numpy as np
import pytest
import torch

from conftest import require_data
from torchskin import cli
from torchskin.capture.light_capture import load_light_capture, read_lights, write_light_capture
from torchskin.data.images import write_array, write_npy
from torchskin.errors import FileFormatError, InputError

LIGHTS = torch.tensor([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [-0.6, 0.0, 0.8]], dtype=torch.float64)


def _capture(tmp_path, name="cap", size=(4, 5)):
    frames = torch.rand(LIGHTS.shape[0], 1, *size, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    return write_light_capture(tmp_path / name, frames, LIGHTS), frames


def test_a_written_capture_reads_back(tmp_path):
    folder, frames = _capture(tmp_path)
    cap = load_light_capture(folder, dtype=torch.float64)
    assert torch.equal(cap.frames, frames) and torch.allclose(cap.lights, LIGHTS)
    assert cap.names == ("light_000", "light_001", "light_002", "light_003")
    assert cap.mask.all() and cap.normals is None and cap.size == (4, 5)


def test_intensity_encoding_mask_and_normals(tmp_path):
    folder = tmp_path / "cap"
    folder.mkdir()
    codes = np.full((3, 4), 128, np.uint8)
    write_array(folder / "a.png", codes)
    write_array(folder / "b.png", codes)
    (folder / "lights.csv").write_text("frame,x,y,z,intensity\na.png,0,0,2,1\nb,3,0,4,2\n")
    (folder / "dataset.yaml").write_text("encoding: {default: linear, b: gamma:2}\n")
    mask = np.zeros((3, 4), np.uint8)
    mask[1, 1:3] = 255
    write_array(folder / "mask.png", mask)
    n = np.zeros((3, 4, 3))
    n[..., 2] = 2.0                                        # lengths are normalized
    write_npy(folder / "normals.npy", n)
    cap = load_light_capture(folder, dtype=torch.float64)
    assert cap.lights.tolist() == [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
    assert float(cap.frames[0, 0, 0, 0]) == pytest.approx(128 / 255)                 # linear
    assert float(cap.frames[1, 0, 0, 0]) == pytest.approx((128 / 255) ** 2)          # gamma 2, as stored
    assert cap.intensity.tolist() == [1.0, 2.0]
    assert float(cap.radiance()[1, 0, 0, 0]) == pytest.approx((128 / 255) ** 2 / 2)  # over the intensity
    assert cap.mask.sum() == 2 and bool(cap.mask[1, 1])
    assert torch.allclose(cap.normals[:, 0, 0], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))


@pytest.mark.parametrize("rows, problem", [
    ("frame,x,y,z\na,0,0,1\nb,0,zero,1\n", "y 'zero' is not a number"),
    ("frame,x,y,z\na,0,0,1\nb,0,1\n", "3 cells, the header has 4 columns"),
    ("frame,x,y,z\na,0,0,1\nb,0,0,0\n", "has zero length"),
    ("frame,x,y,z,intensity\na,0,0,1,0\n", "intensity '0': expected a positive number"),
    ("frame,x,y,z\na,0,0,1\na,0,1,1\n", "listed twice"),
    ("frame,x,y\na,0,0\n", "expected frame,x,y,z"),
    ("frame,x,y,z\na,0,inf,1\n", "expected a finite number"),
])
def test_a_bad_row_of_lights_csv_names_the_line(tmp_path, rows, problem):
    path = tmp_path / "lights.csv"
    path.write_text(rows)
    with pytest.raises(FileFormatError, match=problem) as exc:
        read_lights(path)
    assert str(path) in str(exc.value)


def _run(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr().err


def _bad_frame_missing(folder):
    (folder / "light_002.npy").unlink()
    return "frame 'light_002': no such file"


def _bad_row(folder):
    text = (folder / "lights.csv").read_text().splitlines()
    text[2] = "light_001,0.6,oops,0.8"
    (folder / "lights.csv").write_text("\n".join(text) + "\n")
    return "lights.csv:3: y 'oops' is not a number"


def _bad_sizes(folder):
    write_npy(folder / "light_003.npy", np.zeros((4, 6, 1)))
    return "expected the 1 × (4, 5) of light_000.npy"


def _bad_direction(folder):
    text = (folder / "lights.csv").read_text().splitlines()
    text[1] = "light_000,0,0,0"
    (folder / "lights.csv").write_text("\n".join(text) + "\n")
    return "lights.csv:2: light direction (0, 0, 0) has zero length"


@pytest.mark.parametrize("spoil", [_bad_frame_missing, _bad_row, _bad_sizes, _bad_direction])
def test_bad_input_is_one_line_exit_2_and_creates_nothing(tmp_path, capsys, spoil):
    folder, _ = _capture(tmp_path)
    expected = spoil(folder)
    out = tmp_path / "new" / "maps"
    code, err = _run(["fit-maps", "--data", str(folder), "--out", str(out), "--quiet"], capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("torchskin fit-maps: error:"), err
    assert expected in err
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]


@pytest.mark.parametrize("argv, problem", [
    (["--bound", "slope=1,0.5"], "--bound slope: expected NAME=LO,HI with LO < HI"),
    (["--fix", "colour=1"], "--fix: colour not a parameter of absorptive-exponential"),
    (["--chunk", "0"], "--chunk: expected a whole number of pixels ≥ 1"),
    (["--shadow", "1.5"], "--shadow: expected a fraction in [0, 1)"),
])
def test_bad_options_are_one_line_exit_2(tmp_path, capsys, argv, problem):
    folder, _ = _capture(tmp_path)
    code, err = _run(["fit-maps", "--data", str(folder), "--out", str(tmp_path / "o"), *argv], capsys)
    assert code == 2 and problem in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_an_out_inside_the_capture_is_refused(tmp_path, capsys):
    folder, _ = _capture(tmp_path)
    before = sorted(p.name for p in folder.iterdir())
    code, err = _run(["fit-maps", "--data", str(folder), "--out", str(folder / "maps"), "--quiet"], capsys)
    assert code == 2 and "--data" in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in folder.iterdir()) == before


def test_an_unreachable_ray_address_is_refused_at_once(tmp_path, capsys):
    import socket

    with socket.socket() as s:            # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    folder, _ = _capture(tmp_path)
    code, err = _run(["fit-maps", "--data", str(folder), "--out", str(tmp_path / "o"), "--quiet", "--backend", "ray",
                      "--address", f"127.0.0.1:{port}"], capsys)
    assert code == 2 and "no Ray cluster reachable" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_a_folder_of_no_known_kind_is_refused(tmp_path):
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(InputError, match="has no lights.csv"):
        load_light_capture(tmp_path)


def test_yale_b_reads_as_a_capture():
    cap = load_light_capture(require_data("yaleB02"))
    assert cap.frames.shape == (64, 1, 192, 168) and cap.normals is None
    assert torch.allclose(torch.linalg.vector_norm(cap.lights, dim=1), torch.ones(64))


def test_a_psm_sphere_set_reads_as_a_capture():
    cap = load_light_capture(require_data("psm", "gray"))
    assert cap.frames.shape[:2] == (12, 3) and 0 < int(cap.mask.sum()) < cap.mask.numel()
