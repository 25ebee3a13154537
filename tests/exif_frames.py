"""JPEG frames with EXIF exposure tags, for the tests of exposure reading and normalization."""
import io

import pytest

TAGS = {"time": 0x829A, "iso": 0x8827, "f_number": 0x829D}   # ExposureTime, ISOSpeedRatings, FNumber


def exif_jpeg(path, value, size=(5, 6), **tags):
    """Write a JPEG of ``size`` (width, height) of one 8-bit ``value`` (gray, or an RGB triple) carrying the exposure ``tags``
    given (``time``, ``iso``, ``f_number``; a tag left out is not written); returns ``path``."""
    from PIL import Image

    img = Image.new("RGB", size, value if isinstance(value, tuple) else (value,) * 3)
    exif = Image.Exif()
    ifd = exif.get_ifd(0x8769)
    for name, tag in TAGS.items():
        if name in tags:
            ifd[tag] = tags[name]
    buf = io.BytesIO()
    img.save(buf, "JPEG", quality=100, exif=exif)
    path.write_bytes(buf.getvalue())
    return path


def check_exposure_normalized(root, frame: str, factor: float, refused: str) -> None:
    """Subject ``a`` of the dataset at ``root`` loads with ``frame`` scaled by ``factor`` to flash_cross's
    exposure, and the dataset is refused (the message matching ``refused``) under ``exposure: refuse``."""
    from torchskin.faces import DatasetError, load_dataset

    got = load_dataset(root).load("a")
    print("exposure factors", got.exposure_factors)
    assert got.exposure_factors == {"flash_cross": 1.0, frame: factor}
    ratio = float(got.images[frame].mean() / got.images["flash_cross"].mean())
    assert abs(ratio - factor) < 1e-3
    (root / "dataset.yaml").write_text("exposure: refuse\n")
    with pytest.raises(DatasetError, match=refused):
        load_dataset(root)
