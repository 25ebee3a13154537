"""The frame reader's encodings, EXIF exposure and RAW path, and the dataset checks that rest on them."""
import sys
import types

import numpy as np
import pytest
import torch

from exif_frames import check_exposure_normalized, exif_jpeg
from torchskin.data.images import (FrameError, check_encoding, read_exposure, read_image, to_linear, write_array,
                                   write_png)
from torchskin.faces import DatasetError, load_dataset, write_dataset


def _row(sid, age=30, **extra):
    return {"subject": sid, "age": age, "gender": "F", "skin_type": 3, "cosmetics": "no", **extra}


def _frames(H=6, W=5, value=0.5):
    n = torch.zeros(3, H, W)
    n[2] = 1
    return {"flash_cross": torch.full((3, H, W), value), "normals": n}


def test_srgb_decoding_is_exact(tmp_path):
    p = write_array(tmp_path / "a.png", np.array([[0, 10, 128, 255]], np.uint8))
    got = read_image(p, torch.float64)[0, 0].tolist()
    print("sRGB 0/10/128/255 →", got)
    # IEC 61966-2-1: 10/255 is on the linear segment (/12.92), 128/255 on the power segment
    assert got[0] == 0 and abs(got[1] - 10 / 255 / 12.92) < 1e-12 and abs(got[3] - 1) < 1e-12
    assert abs(got[2] - 0.21586) < 5e-6
    assert abs(read_image(p, torch.float64, encoding="linear")[0, 0, 2] - 128 / 255) < 1e-12
    assert abs(read_image(p, torch.float64, encoding="gamma:2.2")[0, 0, 2] - (128 / 255) ** 2.2) < 1e-12


def test_default_encoding_by_bit_depth_and_round_trip(tmp_path):
    p16 = write_array(tmp_path / "b.png", np.array([[32768]], np.uint16))
    assert abs(float(read_image(p16)[0, 0, 0]) - 32768 / 65535) < 1e-6           # 16 bit: linear
    img = torch.rand(3, 4, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    back = read_image(write_png(tmp_path / "c.png", img, bits=8), torch.float64)
    err = float((back - img).abs().max())
    print("8-bit sRGB round trip, max error", err)
    assert err < 2.27 / 510 + 1e-9
    with pytest.raises(ValueError, match="encoding: expected one of srgb, linear, gamma"):
        read_image(p16, encoding="gamma:-1")
    assert check_encoding("gamma:1.8") == "gamma:1.8"
    assert to_linear(np.array([-0.5]), "srgb")[0] < 0                              # sign kept


def _dataset(tmp_path, yaml_text=None, csv_text=None):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()}, bits=16)
    if yaml_text is not None:
        (root / "dataset.yaml").write_text(yaml_text)
    if csv_text is not None:
        (root / "subjects.csv").write_bytes(csv_text if isinstance(csv_text, bytes) else csv_text.encode())
    return root


def test_dataset_encoding_with_per_frame_override(tmp_path):
    root = _dataset(tmp_path)
    write_array(root / "a" / "flash_cross.png", np.full((6, 5, 3), 128, np.uint8))
    assert abs(float(load_dataset(root).load("a").images["flash_cross"][0, 0, 0]) - 0.21586) < 5e-6
    (root / "dataset.yaml").write_text("encoding: linear\n")
    assert abs(float(load_dataset(root).load("a").images["flash_cross"][0, 0, 0]) - 128 / 255) < 1e-6
    (root / "dataset.yaml").write_text("encoding: {default: linear, flash_cross: 'gamma:2.0'}\n")
    assert abs(float(load_dataset(root).load("a").images["flash_cross"][0, 0, 0]) - (128 / 255) ** 2) < 1e-6


@pytest.mark.parametrize("text,match", [
    ("encodng: srgb\n", r"unknown key\(s\) \['encodng'\]"),
    ("encoding: srgbb\n", "encoding of default: expected one of"),
    ("encoding: {flash: linear}\n", r"unknown frame name\(s\) \['flash'\]"),
    ("bit_depth: eight\n", "bit_depth: expected 8, 16 or npy, got 'eight'"),
    ("flash_direction: [true, false, true]\n", "flash_direction: expected three numbers"),
    ("flash_direction: '001'\n", "flash_direction: expected three numbers"),
    ("exposure: maybe\n", "exposure: expected normalize or refuse"),
])
def test_dataset_yaml_refused(tmp_path, text, match):
    root = _dataset(tmp_path, yaml_text=text)
    with pytest.raises(DatasetError, match=match) as info:
        load_dataset(root)
    assert "dataset.yaml" in str(info.value)


HEADER = "subject,age,gender,skin_type,cosmetics\n"


@pytest.mark.parametrize("text,match", [
    (HEADER.replace("\n", ",age\n") + "a,30,F,3,no,40\n", "age appear more than once"),
    (HEADER + "a,30,F,3,no,extra\n", "6 cells, the header has 5 columns"),
    (HEADER + "a,1e300,F,3,no\n", "age '1e300': expected years in 0…150"),
    ((HEADER + "a,30,F,3,no\n").encode() + b"caf\xe9,30,F,3,no\n", "not UTF-8 text: byte 0xe9 at byte offset 54"),
])
def test_subjects_csv_refused(tmp_path, text, match):
    with pytest.raises(DatasetError, match=match) as info:
        load_dataset(_dataset(tmp_path, csv_text=text))
    assert "subjects.csv" in str(info.value)


def test_latin1_dataset_yaml(tmp_path):
    root = _dataset(tmp_path)
    (root / "dataset.yaml").write_bytes(b"notes: caf\xe9\n")
    with pytest.raises(DatasetError, match=r"dataset.yaml: not UTF-8 text: byte 0xe9 at byte offset 10 \(Latin-1"):
        load_dataset(root)


@pytest.mark.parametrize("row,frames,match", [
    (_row("a", -3), _frames(), "age '-3'"),
    (_row("a", float("nan")), _frames(), "age 'nan'"),
    ({**_row("a"), "gender": "Q"}, _frames(), "gender 'Q'"),
    (_row("a"), {**_frames(), "flash_co": torch.rand(3, 4, 4)}, "all share one size"),
    (_row("a"), _frames(value=1.5), r"a PNG frame holds \[0, 1\], got values in 1.5…1.5"),
])
def test_write_dataset_refuses_what_load_rejects(tmp_path, row, frames, match):
    with pytest.raises(ValueError, match=match):
        write_dataset(tmp_path / "d", [row], {"a": frames})
    assert not (tmp_path / "d").exists()


def test_write_dataset_refuses_an_id_that_is_not_text(tmp_path):
    with pytest.raises(ValueError, match="is not valid text"):
        write_dataset(tmp_path / "d", [_row("caf\udce9")], {"caf\udce9": _frames()})
    assert not (tmp_path / "d").exists()


def test_integer_npy_refused(tmp_path):
    root = _dataset(tmp_path)
    (root / "a" / "flash_cross.png").unlink()
    np.save(root / "a" / "flash_cross.npy", np.full((6, 5, 3), 7, np.int64))
    with pytest.raises(DatasetError, match="an .npy frame must hold floats"):
        load_dataset(root)


def test_exif_exposure_normalized_or_refused(tmp_path):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": {**_frames(), "flash_co": torch.rand(3, 6, 5)}})
    for name in ("flash_cross", "flash_co"):
        (root / "a" / f"{name}.png").unlink()
    exif_jpeg(root / "a" / "flash_cross.jpg", 128, time=1 / 100, iso=100, f_number=4.0)
    exif_jpeg(root / "a" / "flash_co.jpg", 128, time=1 / 50, iso=200, f_number=4.0)      # 4× the exposure
    e = read_exposure(root / "a" / "flash_co.jpg")
    assert (round(e.time, 6), e.iso, e.f_number) == (0.02, 200.0, 4.0)
    check_exposure_normalized(root, "flash_co", 0.25, r"differing EXIF exposure \(flash_co 0.02 s ISO 200 f/4")


def test_raw_path_on_a_synthetic_bayer_mosaic(tmp_path, monkeypatch):
    import cv2

    scene = np.zeros((8, 8, 3))
    scene[..., 0], scene[..., 1], scene[..., 2] = 0.2, 0.4, 0.6
    black, white = 512, 16383
    mosaic = np.empty((8, 8), np.uint16)                      # RGGB, 14 bit, with a black level
    for (dy, dx), c in {(0, 0): 0, (0, 1): 1, (1, 0): 1, (1, 1): 2}.items():
        mosaic[dy::2, dx::2] = np.round(black + scene[dy::2, dx::2, c] * (white - black))
    calls = {}

    class Raw:
        def __init__(self, source):
            calls["source"] = type(source).__name__

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def postprocess(self, **kw):
            calls.update(kw)
            lin = (mosaic.astype(np.float64) - black) / (white - black)           # what LibRaw does
            rgb = cv2.cvtColor(np.round(lin * 65535).astype(np.uint16), cv2.COLOR_BayerBG2RGB)
            return rgb if kw.get("gamma") == (1, 1) and kw.get("no_auto_bright") else rgb // 2

    monkeypatch.setitem(sys.modules, "rawpy", types.SimpleNamespace(imread=Raw))
    path = tmp_path / "caf\udce9.dng"
    path.write_bytes(b"not really a DNG")
    img = read_image(path, torch.float64)
    print("RAW means", img.mean((1, 2)).tolist(), calls)
    assert calls["source"] == "BytesIO" and calls["output_bps"] == 16
    torch.testing.assert_close(img.mean((1, 2)), torch.tensor([0.2, 0.4, 0.6], dtype=torch.float64), atol=1e-3,
                               rtol=0)
    monkeypatch.setitem(sys.modules, "rawpy", None)
    with pytest.raises(FrameError, match=r"needs rawpy: pip install 'torchskin\[raw\]'"):
        read_image(path)
