"""Alignment and capture input checked at the door (one line naming the frame or option), hand-placed
charts of any size, tone-mapped gradient pairs flagged, and EXIF exposures read by ``load_capture``."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from conftest import require_data
from exif_frames import exif_jpeg
from rig_frames import B, M, NOISE, pigment, yale_face
from torchskin.align import FlashOptions, PairOptions, align_capture
from torchskin.capture import Flash, LightStage, render_capture
from torchskin.capture.color_chart import patch_means
from torchskin.capture.files import load_capture
from torchskin.capture.motion import move_capture
from torchskin.capture.skin_color import pigment_albedo
from torchskin.data.photometric import sphere_normals
from torchskin.errors import InputError

QUICK = dict(pairs=PairOptions(method="dis", global_motion=None), progress=False)


def _sphere(size=24, pad=4):
    n, mask = sphere_normals(size, dtype=torch.float64)
    n, mask = F.pad(n[None], (pad,) * 4), F.pad(mask[None, None], (pad,) * 4)
    return n, mask, pigment_albedo(pigment(*n.shape[-2:])) * mask


def _frames(stage=None, size=24, pad=4, magnitude=0.0, seed=1):
    n, mask, albedo = _sphere(size, pad)
    cap = render_capture(stage or LightStage.ideal(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.3))
    cap = move_capture(cap, "rigid", magnitude=magnitude, seed=seed, **NOISE)
    return dict(cap.images), cap.mask


# ---- a hand-placed chart of fewer than 24 patches ---------------------------------------------

def _checker_yaml(folder, labels, patches):
    rows = []
    for i in patches:
        ys, xs = torch.nonzero(labels == i, as_tuple=True)
        rows.append(f"  - {{box: [{int(xs.min())}, {int(ys.min())}, {int(xs.max())}, {int(ys.max())}], "
                    "color: [0.5, 0.4, 0.3]}\n")
    (folder / "checker.yaml").write_text("patches:\n" + "".join(rows))
    return folder


def test_patch_means_counts_the_patches_the_labels_hold():
    from torchskin.capture.color_chart import chart_labels

    labels = chart_labels(40, 40, patch=3, gap=1)
    img = torch.rand(1, 3, 40, 40, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    five = torch.where(labels < 5, labels, -1)
    torch.testing.assert_close(patch_means(img, five), patch_means(img, labels)[:, :5])
    with pytest.raises(InputError, match=r"labels: patch 2 has no pixel \(expected patches 0 … 4\)"):
        patch_means(img, torch.where(five == 2, -1, five))
    with pytest.raises(InputError, match="labels: no patch"):
        patch_means(img, torch.full_like(labels, -1))


def test_a_checker_yaml_of_five_patches_gives_the_falloff_and_four_are_refused(tmp_path):
    from torchskin.align import read_checker_file

    n, mask, albedo = _sphere(24, 40)
    cap = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.45),
                         checker="top-left")
    labels = cap.truth["checker"]
    res = align_capture(cap.images, mask=mask, checker=_checker_yaml(tmp_path, labels, range(5)),
                        stage=LightStage.dome(),
                        flash=FlashOptions(joint_steps=20, direction=LightStage.dome().flash_direction), **QUICK)
    T, _ = res.color_transform
    print("fall-off", float(res.flash_falloff["flash_cross"]), "T M", (T @ M).tolist())
    assert float(res.flash_falloff["flash_cross"]) == pytest.approx(0.45, abs=0.01)
    TM = T @ M            # T = M⁻¹ up to the flash's scale
    assert float((TM / TM[0, 0] - torch.eye(3, dtype=TM.dtype)).abs().max()) < 1e-3
    _checker_yaml(tmp_path, labels, range(18, 23))            # five grays: one line of RGB space
    with pytest.raises(InputError, match="degenerate patch colors"):
        align_capture(cap.images, mask=mask, checker=tmp_path, flash=FlashOptions(joint_steps=0), **QUICK)
    _checker_yaml(tmp_path, labels, range(4))
    with pytest.raises(InputError, match=r"4 patch\(es\); a chart needs at least 5, 3 colors each"):
        read_checker_file(tmp_path, tuple(labels.shape))
    with pytest.raises(InputError, match=r"checker: 4 patch\(es\); a chart needs at least 5"):
        align_capture(cap.images, mask=mask, checker=torch.where(labels < 4, labels, -1),
                      flash=FlashOptions(joint_steps=0), **QUICK)


# ---- bad frames and options: one line at the door ----------------------------------------------

def _bad_inputs(im):
    H, W = im["C"].shape[-2:]
    gray = im["C"].mean(1, keepdim=True).expand_as(im["C"]).contiguous()
    return [
        ({**im, "Y": torch.zeros_like(im["Y"])}, {}, r"images\['Y'\]: an all-black frame cannot be aligned"),
        ({**im, "C": torch.zeros_like(im["C"])}, {}, r"images\['C'\]: an all-black frame cannot be aligned"),
        ({**im, "X": torch.full_like(im["X"], 0.3)}, {}, r"images\['X'\]: a constant frame \(every pixel 0.3\)"),
        ({**im, "X": im["X"][..., :-2, :]}, {}, r"images\['X'\]: expected C's shape \(1, 3, 32, 32\)"),
        (im, {"mask": torch.ones(1, 1, 10, 10, dtype=torch.bool)},
         r"mask: expected shape \(1, 1, 32, 32\) like C, got \(1, 1, 10, 10\)"),
        (im, {"mask": torch.zeros(1, 1, H, W, dtype=torch.bool)}, r"mask: empty"),
        (im, {"direction": (0, 0, -1)}, r"flash_direction: expected a direction towards the camera's side "
                                        r"\(z > 0\), got \(0.0, 0.0, -1.0\)"),
        ({**im, "C": gray}, {}, r"images\['C'\]: a gray frame \(R = G = B in every pixel\)"),
        ({**im, "C": im["C"][..., :6, :6], **{k: v[..., :6, :6] for k, v in im.items()}}, {},
         r"images\['C'\]: expected frames of at least 8 × 8 pixels, got 6 × 6"),
    ]


def test_bad_frames_and_options_are_refused_by_name():
    im, _ = _frames()
    for images, options, message in _bad_inputs(im):
        mask = options.pop("mask", None)
        with pytest.raises(InputError, match=message):
            align_capture(images, mask=mask, flash=FlashOptions(joint_steps=0, **options), **QUICK)
    black = torch.zeros_like(im["C"])
    with pytest.raises(InputError, match="the mask covers only black pixels"):
        align_capture({**im, "C": torch.where(torch.arange(32)[:, None] < 16, black, im["C"])},
                      mask=torch.arange(32)[None, None, :, None].expand(1, 1, 32, 32) < 16, **QUICK)


def _write_capture(folder, images):
    folder.mkdir()
    for name, img in images.items():
        if name != "flash_co":
            np.save(folder / f"{name}.npy", img[0].permute(1, 2, 0).numpy())
    return folder


def test_the_align_command_refuses_bad_frames_and_options_in_one_line(tmp_path, capsys):
    from torchskin.cli import main
    from torchskin.data.images import write_png

    im, _ = _frames()
    write_png(tmp_path / "m10.png", torch.ones(3, 10, 10, dtype=torch.float64))
    write_png(tmp_path / "m0.png", torch.zeros(3, 32, 32, dtype=torch.float64))
    cases = [("black_y", {**im, "Y": torch.zeros_like(im["Y"])}, [], "images['Y']: an all-black frame"),
             ("black_c", {**im, "C": torch.zeros_like(im["C"])}, [], "images['C']: an all-black frame"),
             ("const_x", {**im, "X": torch.full_like(im["X"], 0.3)}, [], "images['X']: a constant frame"),
             ("short_x", {**im, "X": im["X"][..., :-2, :]}, [], "X.npy: 30 × 32 pixels, expected C's 32 × 32"),
             ("mask10", im, ["--mask", str(tmp_path / "m10.png")], "mask: expected shape (1, 1, 32, 32)"),
             ("mask0", im, ["--mask", str(tmp_path / "m0.png")], "mask: empty"),
             ("behind", im, ["--flash-direction", "0", "0", "-1"], "flash_direction: expected a direction towards")]
    for name, images, options, message in cases:
        src = _write_capture(tmp_path / name, images)
        out = tmp_path / f"out_{name}"
        capsys.readouterr()
        code = main(["align", "--capture", str(src), "--out", str(out), "--quiet", "--method", "dis", *options])
        err = capsys.readouterr().err
        print(name, code, err.strip())
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not out.exists()


# ---- gradient pairs tone-mapped as a whole -----------------------------------------------------

def _gamma(img, top):
    return (img / top).clamp_min(0) ** (1 / 2.2)


def _reinhard(img, top):
    return (img / top) / (1 + img / top)


def _face_frames():
    n, mask, albedo = yale_face(require_data("yaleB02", "yaleB02_P00A+000E+00.pgm").parent)
    cap = render_capture(LightStage.dome(), n, albedo, mask)
    return dict(move_capture(cap, "rigid", magnitude=4.0, seed=3, **NOISE).images), mask


def _gradients(images):
    return {k: v for k, v in images.items() if k not in ("flash_cross", "flash_co")}


@pytest.mark.parametrize("subject", ["sphere-ideal", "sphere-dome", "sphere-dome-bright-complements", "face-dome"])
def test_tone_mapped_gradient_frames_are_flagged_and_linear_ones_pass(subject):
    if subject == "face-dome":
        images, mask = _face_frames()
    else:
        images, mask = _frames(None if subject == "sphere-ideal" else LightStage.dome(), 40, 12, 3.0)
    linear = _gradients(images)
    if subject.endswith("bright-complements"):          # a complement brighter than its gradient is linear too
        linear = {k: 1.3 * v if k.endswith("c") else v for k, v in linear.items()}
    top = float(linear["C"].max())
    results = {"linear": align_capture(linear, mask=mask, flash=FlashOptions(mode="skip"), **QUICK)}
    for name, curve in (("gamma 1/2.2", _gamma), ("Reinhard", _reinhard)):
        results[name] = align_capture({k: curve(v, top) for k, v in linear.items()}, mask=mask,
                                      flash=FlashOptions(mode="skip"), **QUICK)
    for name, res in results.items():
        print(subject, name, {g: ([round(v, 3) for v in res.pattern_gains[g][0].tolist()],
                                  round(float(res.pattern_residual[g][0]), 3)) for g in "XYZ"})
    # the check flags both gains under 0.9. Measured: linear pairs keep a gain of 0.95 or more (1.00 with
    # complements at one exposure); tone-mapped X and Y pairs have both gains at 0.85 or less, with median
    # residuals of 1–5 % (under the 25 % threshold)
    linear = results["linear"]
    assert linear.problems() == []
    assert all(float(g[0].max()) > 0.93 for g in linear.pattern_gains.values())
    for name in ("gamma 1/2.2", "Reinhard"):
        res = results[name]
        flagged = [p for p in res.problems() if "add up to more than C" in p]
        assert [p[:7] for p in flagged[:2]] == ["X and X", "Y and Y"], res.problems()
        assert all(float(res.pattern_gains[g][0].max()) < 0.88 for g in "XY")
        assert all(float(res.pattern_residual[g][0]) < 0.25 for g in "XY")     # what the residual alone missed
        assert "tone-mapped frames (gamma, sRGB JPEG?)" in flagged[0] and "**not complementary:**" in res.report()


# ---- load_capture: sizes and EXIF exposure ----------------------------------------------------

def test_load_capture_scales_frames_to_one_exif_exposure(tmp_path):
    from torchskin.data.images import read_image

    names = ("X", "Y", "Z", "Xc", "Yc", "Zc", "C", "flash_cross")
    for name in names:
        exif_jpeg(tmp_path / f"{name}.jpg", (120, 90, 60), size=(12, 10), time=0.02 if name == "Z" else 0.01, iso=100,
                  f_number=4.0)
    frames = load_capture(tmp_path)
    print("exposure factors", frames.exposure_factors)
    assert frames.exposure_factors == {**{n: 1.0 for n in names}, "Z": 0.5}
    raw = read_image(tmp_path / "Z.jpg", torch.float64).unsqueeze(0)
    torch.testing.assert_close(frames["Z"], 0.5 * raw)
    torch.testing.assert_close(frames["Y"], raw)
    (tmp_path / "Y.jpg").unlink()
    from torchskin.data.images import write_png
    write_png(tmp_path / "Y.png", raw[0])
    with pytest.raises(InputError, match=r"carry EXIF exposure tags .* and Y do not: expected the tags on every"):
        load_capture(tmp_path)


def test_align_options_are_checked_when_made_and_sorted_from_their_flat_names():
    from torchskin.align.capture_options import from_flat

    with pytest.raises(InputError, match=r"flash: expected one of \('render', 'skip'\), got 'ignore'"):
        FlashOptions(mode="ignore")
    with pytest.raises(InputError, match="flash_direction: expected three finite numbers, not all zero"):
        FlashOptions(direction=(0, 0))
    im, _ = _frames()
    with pytest.raises(TypeError, match="pairs: expected a PairOptions, got dict"):
        align_capture(im, pairs={"method": "dis"})
    with pytest.raises(TypeError, match="flash: expected a FlashOptions, got str"):
        align_capture(im, flash="skip")
    flat = from_flat({"flash": "skip", "joint_steps": 0, "method": "dis", "global_motion": None, "refine": 0,
                      "max_error": 0.2, "levels": 3})
    assert flat == {"max_error": 0.2, "flash": FlashOptions(mode="skip", joint_steps=0),
                    "pairs": PairOptions(method="dis", global_motion=None, refine=0, flow_options={"levels": 3})}
    by_name = align_capture(im, **from_flat({"flash": "skip", "method": "dis", "global_motion": None}), progress=False)
    by_object = align_capture(im, flash=FlashOptions(mode="skip"), **QUICK)
    assert all(torch.equal(by_name.images[k], by_object.images[k]) for k in by_object.images)
