"""Face detection (torchskin.faces.face_detector) and the regions placed from its landmarks."""
import sys

import pytest
import torch

from conftest import require_data
from torchskin.data.images import read_image
from torchskin.faces import (FaceNotFoundError, FaceShape, automatic_regions, detect_face, detect_face_box,
                             detect_faces, landmark_detector_available, region_iou, render_face, resolve_detector)

needs_yunet = pytest.mark.skipif(not landmark_detector_available(), reason="yuface not installed (torchskin[faces])")


def _flash(shape: FaceShape, size: int):
    g = render_face(shape, size)
    skin = torch.tensor([0.7, 0.5, 0.4], dtype=torch.float64)[:, None, None]
    return g, g.albedo * skin * g.normals[2:3].clamp_min(0)


def _portraits(step: int):
    folder = require_data("fairface_sample", "fairface_0001.jpg").parent
    for f in sorted(folder.glob("fairface_*.jpg"))[::step]:
        yield read_image(f, dtype=torch.float64)             # 8-bit JPEG: sRGB decoded to linear


def _portrait_face(box, H, W):
    x, y, w, h = box
    return abs(x + w / 2 - W / 2) < 0.2 * W and abs(y + h / 2 - H / 2) < 0.25 * H and 0.15 * W < w < 0.9 * W


@pytest.mark.parametrize("detector", ["yunet", "haar"])
def test_faces_found_on_real_portraits(detector):
    """Every fourth FairFace portrait: the detector's box is the portrait's own face."""
    if detector == "yunet" and not landmark_detector_available():
        pytest.skip("yuface not installed (torchskin[faces])")
    found = total = 0
    for img in _portraits(4):
        total += 1
        try:
            found += _portrait_face(detect_face_box(img, detector=detector), *img.shape[-2:])
        except FaceNotFoundError:
            pass
    print(f"{detector}: {found}/{total} portraits")
    # measured on these 15: YuNet 15/15, Haar 12/15 (all 60: 60/60 and 46/60)
    assert found >= {"yunet": 14, "haar": 10}[detector], (found, total)


def test_haar_is_the_fallback_without_yuface(monkeypatch):
    monkeypatch.setitem(sys.modules, "yuface", None)      # import yuface now raises ImportError
    assert not landmark_detector_available() and resolve_detector() == "haar"
    with pytest.raises(ModuleNotFoundError, match=r"detector: 'yunet' needs the yuface package"):
        resolve_detector("yunet")
    g, flash = _flash(FaceShape(), 96)
    face = detect_face(flash)
    assert face.detector == "haar" and face.landmarks is None
    r = automatic_regions(flash, g.normals, g.skin)
    assert r.source == "haar" and r.landmarks is None and r.box == face.box
    worst = min(region_iou(r.labels, g.regions).values())
    print(f"Haar regions: worst IoU {worst:.3f}")
    assert worst > 0.7


@pytest.mark.parametrize("detector", ["yunet", "haar"])
def test_no_face_is_a_named_error(detector):
    if detector == "yunet" and not landmark_detector_available():
        pytest.skip("yuface not installed (torchskin[faces])")
    noise = torch.rand(3, 128, 128, generator=torch.Generator().manual_seed(0))
    flat = torch.full((3, 96, 96), 0.3)
    for img in (noise, flat):
        assert detect_faces(img, detector=detector) == []
        name = "YuNet" if detector == "yunet" else "the Haar cascade"
        with pytest.raises(FaceNotFoundError, match=rf"subject 's7': {name} found no face"):
            detect_face_box(img, subject="s7", detector=detector)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match=r"detector: expected one of auto, yunet, haar, got 'dlib'"):
        detect_faces(torch.zeros(3, 32, 32), detector="dlib")
    with pytest.raises(ValueError, match=r"image: expected 1 or 3 channels \(ch, H, W\), got shape \(2, 32, 32\)"):
        detect_faces(torch.zeros(2, 32, 32))
    with pytest.raises(ValueError, match=r"min_fraction: expected a fraction in \(0, 1\), got 1.5"):
        detect_faces(torch.zeros(3, 32, 32), min_fraction=1.5)


@needs_yunet
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_landmark_regions_lie_inside_the_face_box(seed):
    shape = FaceShape() if seed == 0 else FaceShape().varied(torch.Generator().manual_seed(seed))
    g, flash = _flash(shape, 112)
    r = automatic_regions(flash, g.normals, g.skin)
    assert r.source == "yunet" and r.landmarks.shape == (5, 2) and r.notes == ()
    x, y, w, h = r.box
    lx, ly = r.landmarks[:, 0], r.landmarks[:, 1]
    assert bool(((lx > x) & (lx < x + w) & (ly > y) & (ly < y + h)).all()), (r.box, r.landmarks)
    rows, cols = torch.nonzero(r.labels, as_tuple=True)
    assert rows.numel() > 0
    assert int(cols.min()) >= x and int(cols.max()) < x + w and int(rows.min()) >= y and int(rows.max()) < y + h
    iou = region_iou(r.labels, g.regions)
    print(f"shape {seed}: IoU", {k: round(v, 3) for k, v in iou.items()})
    assert min(iou.values()) > 0.7, iou
