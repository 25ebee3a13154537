"""A capture dataset's files checked before they are read: EXIF exposures, declared frame sizes,
the cohort's channel layout, and paths that are not what they are named."""
import io
import os
import struct
import time
import unicodedata
import zlib

import pytest
import torch

from exif_frames import check_exposure_normalized, exif_jpeg
from torchskin.data import images
from torchskin.data.images import FrameError, read_array, read_exposure
from torchskin.faces import DatasetError, extract_curves, load_dataset, write_dataset


def _row(sid, age=30):
    return {"subject": sid, "age": age, "gender": "F", "skin_type": 3, "cosmetics": "no"}


def _frames(H=6, W=5, value=0.5):
    n = torch.zeros(3, H, W)
    n[2] = 1
    return {"flash_cross": torch.full((3, H, W), value), "normals": n}


def _jpeg_dataset(tmp_path, flash, z, yaml_text=None):
    """flash_cross and Z as JPEGs of the same pixels with the tags given (None: a PNG flash_cross)."""
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": {**_frames(), "Z": torch.full((3, 6, 5), 0.5)}})
    (root / "a" / "Z.png").unlink()
    exif_jpeg(root / "a" / "Z.jpg", 128, **z)
    if flash is not None:
        (root / "a" / "flash_cross.png").unlink()
        exif_jpeg(root / "a" / "flash_cross.jpg", 128, **flash)
    if yaml_text is not None:
        (root / "dataset.yaml").write_text(yaml_text)
    return root


TAGGED = {"time": 0.01, "iso": 100, "f_number": 4.0}


@pytest.mark.parametrize("yaml_text", [None, "exposure: refuse\n", "exposure: normalize\n"])
def test_a_frame_without_a_tag_the_others_carry_is_refused(tmp_path, yaml_text):
    root = _jpeg_dataset(tmp_path, TAGGED, {"time": 0.02, "iso": 100}, yaml_text)
    with pytest.raises(DatasetError, match=r"subject 'a'.*Z\.jpg: frames of mixed EXIF exposure tags \(Z has no "
                                           r"f_number tag; flash_cross carry them\)"):
        load_dataset(root)


def test_an_untagged_flash_frame_beside_tagged_ones_is_refused(tmp_path):
    root = _jpeg_dataset(tmp_path, None, TAGGED)
    with pytest.raises(DatasetError, match=r"flash_cross has no time, iso, f_number tag; Z carry them"):
        load_dataset(root)


def test_exposures_normalized_by_the_tags_every_frame_carries_and_reported(tmp_path):
    # no FNumber on any frame (a lens that writes none): the same on all, time and ISO compared
    root = _jpeg_dataset(tmp_path, {"time": 0.01, "iso": 100}, {"time": 0.02, "iso": 100})
    check_exposure_normalized(root, "Z", 0.5, r"differing EXIF exposure \(Z 0.02 s ISO 100; flash_cross: 0.01 s")


def _png_declaring(width, height) -> bytes:
    """A small PNG whose header declares ``width`` × ``height`` 8-bit gray pixels (its data holds a few rows)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = zlib.compress(bytes(8 * (width + 1)), 9)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", rows) + chunk(b"IEND", b""))


def test_a_frame_declaring_too_many_pixels_is_refused_before_decoding(tmp_path):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_declaring(40000, 40000))
    for read in (read_exposure, read_array):
        start = time.perf_counter()
        with pytest.raises(FrameError, match=r"declares 40000 × 40000 pixels \(1600 megapixels\), more than the 150"):
            read(bomb)
        assert time.perf_counter() - start < 2
    assert 20000 * 20000 > images.MAX_FRAME_PIXELS
    (tmp_path / "big.png").write_bytes(_png_declaring(20000, 20000))          # 400 megapixels
    with pytest.raises(FrameError, match="400 megapixels"):
        read_array(tmp_path / "big.png")
    # a JPEG's size from its frame header
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (5, 6)).save(buf, "JPEG")
    raw = bytearray(buf.getvalue())
    sof = raw.index(b"\xff\xc0")
    raw[sof + 5:sof + 9] = struct.pack(">HH", 30000, 30000)
    (tmp_path / "big.jpg").write_bytes(bytes(raw))
    with pytest.raises(FrameError, match="declares 30000 × 30000 pixels"):
        read_exposure(tmp_path / "big.jpg")
    # a TIFF's from its first image directory (Pillow reads it without decoding)
    Image.new("L", (4, 4)).save(tmp_path / "small.tif", compression=None)
    raw = bytearray((tmp_path / "small.tif").read_bytes())
    start = struct.unpack("<I", raw[4:8])[0]
    for k in range(struct.unpack("<H", raw[start:start + 2])[0]):
        entry = start + 2 + 12 * k
        tag, kind = struct.unpack("<HH", raw[entry:entry + 4])
        if tag in (256, 257):                               # ImageWidth, ImageLength
            raw[entry + 8:entry + (10 if kind == 3 else 12)] = struct.pack("<H" if kind == 3 else "<I", 13000)
    (tmp_path / "big.tif").write_bytes(bytes(raw))
    with pytest.raises(FrameError, match=r"declares 13000 × 13000 pixels \(169 megapixels\)"):
        read_array(tmp_path / "big.tif")
    # in a dataset: that subject is the one skipped
    root = write_dataset(tmp_path / "d", [_row("a"), _row("b")], {"a": _frames(), "b": _frames()})
    (root / "b" / "flash_cross.png").write_bytes(bomb.read_bytes())
    ds = load_dataset(root, on_error="skip")
    assert ds.subjects == ("a",) and "declares 40000 × 40000 pixels" in ds.skipped[0][1]


def _sphere_frames(size=32, gray=False):
    y, x = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    inside = x ** 2 + y ** 2 < 0.97
    z = torch.sqrt((1 - x ** 2 - y ** 2).clamp_min(0))
    regions = torch.zeros(size, size, dtype=torch.int64)
    regions[inside & (y < 0)] = 1
    regions[inside & (y >= 0)] = 2
    flash = (0.5 * z * inside).expand(1 if gray else 3, size, size).clone()
    return {"flash_cross": flash, "normals": torch.where(inside, torch.stack([x, -y, z]), torch.zeros(3, size, size)),
            "regions": regions}


def test_one_gray_subject_is_the_one_left_out_not_the_rgb_majority(tmp_path):
    sids = ["a_gray", "b", "c", "d"]
    root = write_dataset(tmp_path / "d", [_row(s) for s in sids],
                         {s: _sphere_frames(gray=s == "a_gray") for s in sids})
    curves = extract_curves(load_dataset(root), progress=False)
    assert curves.subjects == ("b", "c", "d") and curves.channels == ("R", "G", "B")
    (skip,) = [s for s in curves.skipped if s.region is None]
    assert skip.subject == "a_gray" and "flash frame has 1 channel(s), the cohort's 3 (3 of 4 subjects)" in skip.reason


def test_a_dataset_yaml_that_is_a_folder_is_named(tmp_path):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    (root / "dataset.yaml").unlink()
    (root / "dataset.yaml").mkdir()
    with pytest.raises(DatasetError, match=r"dataset.yaml: dataset.yaml is a folder, not a file"):
        load_dataset(root)


def test_an_uppercase_suffix_is_the_same_frame(tmp_path):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    (root / "a" / "flash_cross.png").rename(root / "a" / "flash_cross.PNG")
    ds = load_dataset(root)
    assert ds.files["a"]["flash_cross"].name == "flash_cross.PNG"
    assert abs(float(ds.load("a").images["flash_cross"].mean()) - 0.5) < 1e-4
    (root / "a" / "flash_cross.png").write_bytes((root / "a" / "flash_cross.PNG").read_bytes())
    with pytest.raises(DatasetError, match=r"frame 'flash_cross' is stored twice: flash_cross.PNG, flash_cross.png"):
        load_dataset(root)


@pytest.mark.skipif(os.name != "posix", reason="symbolic links and FIFOs")
def test_dangling_links_and_fifos_are_named_not_missing_and_never_read(tmp_path):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    frame = root / "a" / "flash_cross.png"
    frame.unlink()
    frame.symlink_to(tmp_path / "gone.png")
    with pytest.raises(DatasetError, match=r"frame flash_cross.png is a symbolic link to .*gone.png, which does "
                                           r"not exist"):
        load_dataset(root)
    frame.unlink()
    os.mkfifo(frame)
    with pytest.raises(DatasetError, match=r"frame flash_cross.png is a FIFO \(named pipe\), not a file"):
        load_dataset(root)
    frame.unlink()
    for name in ("dataset.yaml", "subjects.csv"):
        saved = (root / name).read_bytes()
        (root / name).unlink()
        os.mkfifo(root / name)
        with pytest.raises(DatasetError, match=rf"{name} is a FIFO \(named pipe\), not a file"):
            load_dataset(root)
        (root / name).unlink()
        (root / name).write_bytes(saved)


def test_subject_ids_match_their_folders_in_either_unicode_normalization(tmp_path):
    nfc, nfd = unicodedata.normalize("NFC", "José"), unicodedata.normalize("NFD", "José")
    assert nfc != nfd
    root = write_dataset(tmp_path / "d", [_row(nfd)], {nfd: _frames()})
    text = (root / "subjects.csv").read_text(encoding="utf-8")
    (root / "subjects.csv").write_text(text.replace(nfd, nfc), encoding="utf-8")
    ds = load_dataset(root)
    assert ds.subjects == (nfc,) and ds.files[nfc]["flash_cross"].parent.name == nfd
    assert ds.load(nfc).images["flash_cross"].shape == (3, 6, 5)


def test_a_folder_of_datasets_names_the_datasets_inside(tmp_path):
    for name in ("subjects12-effect0.02-size48-seed0", "subjects24-effect0.02-size48-seed0"):
        write_dataset(tmp_path / "cohort" / name, [_row("a")], {"a": _frames()})
    with pytest.raises(DatasetError, match=r"missing subjects.csv: this folder holds datasets \(subjects12-effect"
                                           r"0.02-size48-seed0, subjects24-effect0.02-size48-seed0\); pass one of "
                                           r"them, e.g. .*cohort/subjects12"):
        load_dataset(tmp_path / "cohort")


def test_verify_is_given_by_name(tmp_path):
    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    with pytest.raises(TypeError):
        load_dataset(root, "raise", False)
    assert load_dataset(root, "raise", verify=False).subjects == ("a",)
