"""align_capture / align_pair on rig captures: gradient pairs (Tables 4.9/4.10, fast versions),
the flash frame with color transform and fall-off, bad input, and the ``align`` command."""
import numpy as np
import pytest
import torch
from torchskin.align.color import fit_color_transform
import torch.nn.functional as F

from conftest import require_data
from rig_frames import B, M, NOISE, pigment, yale_face
from torchskin.align.metrics import endpoint_error
from torchskin.capture.motion import move_capture
from torchskin.align import AlignedCapture, FlashOptions, PairOptions, align_capture, align_pair
from torchskin.data.photometric import sphere_normals
from torchskin.capture import Flash, LightStage, Materials, render_capture
from torchskin.capture.skin_color import pigment_albedo



def _sphere_subject(size=48, pad=20):
    n, mask = sphere_normals(size, dtype=torch.float64)
    n, mask = F.pad(n[None], (pad,) * 4), F.pad(mask[None, None], (pad,) * 4)
    H, W = n.shape[-2:]
    return n, mask, pigment_albedo(pigment(H, W)) * mask


@pytest.fixture(scope="module")
def face():
    """The Yale B02 face (photometric-stereo normals and albedo) at half resolution, padded."""
    return yale_face(require_data("yaleB02", "yaleB02_P00A+000E+00.pgm").parent)


# ---- gradient pairs ------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("angle, brightness, thesis", [(20.0, 1.0, 0.0803), (8.0, 1.3, 0.1188)])
def test_rotated_complement_on_the_face_beats_the_thesis(face, angle, brightness, thesis):
    n, mask, albedo = face
    cap = render_capture(LightStage.dome(), n, albedo, mask, materials=Materials(specular=None))
    moved = move_capture(cap, "rigid", angle=angle, frames=["Xc"], seed=1, **NOISE)
    im = moved.images
    pair = align_pair(im["C"], im["X"], brightness * im["Xc"], mask=mask)
    # thesis Table 4.9 (r = 20°) and 4.10 (b = 1.30 at 8°), sample 1, X − X̂: μ of E_align
    assert float(pair.after.e_align) < thesis
    assert float(pair.before.e_align) > 3 * float(pair.after.e_align)
    assert float(pair.gain) == pytest.approx(1 / brightness, rel=0.02)          # C ≈ X + g · (b X̂)
    assert float(endpoint_error(pair.flow_complement, moved.flow["Xc"], mask)) < 0.5


def test_pair_without_motion_is_left_alone():
    n, mask, albedo = _sphere_subject()
    cap = render_capture(LightStage.ideal(), n, albedo, mask, materials=Materials(specular=None))
    im = cap.images
    pair = align_pair(im["C"], im["Y"], im["Yc"], mask=mask, global_motion=None, refine=0)
    assert float(pair.after.e_align) < 0.01 and float(pair.flow.abs().max()) < 0.2
    torch.testing.assert_close(pair.gain, torch.ones(1, dtype=torch.float64), atol=1e-3, rtol=0)


def test_capture_flows_are_not_blurred_unless_asked():
    from torchskin.align.frames import capture_flow_options

    assert capture_flow_options("variational", {}) == {"method": "variational", "preset": "gradient", "blur": 0.0}
    assert capture_flow_options("variational", {"blur": 0.5}) == {"method": "variational", "preset": "gradient",
                                                                  "blur": 0.5}
    assert capture_flow_options("variational", {"blur": None}) == {"method": "variational", "preset": "gradient",
                                                                   "blur": 0.0}
    assert capture_flow_options("variational", {"preset": "relit"})["preset"] == "relit"
    assert capture_flow_options("dis", {"preset": "fast"}) == {"method": "dis", "preset": "fast"}
    n, mask, albedo = _sphere_subject()
    cap = render_capture(LightStage.ideal(), n, albedo, mask, materials=Materials(specular=None))
    im = move_capture(cap, "rigid", angle=3.0, frames=["Yc"], seed=2, **NOISE).images
    pair = lambda **kw: align_pair(im["C"], im["Y"], im["Yc"], mask=mask, global_motion=None, refine=0, **kw)
    plain = pair()
    assert torch.equal(plain.flow_complement, pair(blur=0.0).flow_complement)
    assert not torch.equal(plain.flow_complement, pair(blur=0.7).flow_complement)


# ---- the whole capture, the flash frame included -------------------------------------------

@pytest.fixture(scope="module")
def aligned_face(face):
    """The 40-LED dome, its geometry given to align_capture (the flash rendering's normals invert it)."""
    n, mask, albedo = face
    stage = LightStage.dome()
    cap = render_capture(stage, n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.3), checker="top-left")
    moved = move_capture(cap, "rigid", magnitude=(3.0, 8.0), seed=4, **NOISE)
    images = {k: v.clone() for k, v in moved.images.items()}
    res = align_capture(images, mask=mask, flash=FlashOptions(joint_steps=100, direction=stage.flash_direction),
                        checker=cap.truth["checker"], progress=False, stage=stage)
    for k in images:                                                   # nothing modified in place
        assert torch.equal(images[k], moved.images[k])
    return cap, moved, res


@pytest.mark.slow
def test_flash_alignment_with_color_transform_and_falloff(aligned_face):
    cap, moved, res = aligned_face
    assert isinstance(res, AlignedCapture) and set(res.images) == set(moved.images)
    mask = cap.mask
    for name in ("X", "Yc", "flash_cross", "flash_co"):
        epe = float(endpoint_error(res.flows[name], moved.flow[name], mask))
        assert epe < 1.0, (name, epe)
    # measured: flash_cross EPE 0.26 px, E_align 0.94× the gradient pairs'
    assert float(endpoint_error(res.flows["flash_cross"], moved.flow["flash_cross"], mask)) < 0.4
    pair = sum(float(res.after[a].e_align) for a in "XYZ") / 3
    assert float(res.after["flash_cross"].e_align) <= 1.5 * pair
    inner = ~(F.max_pool2d((~mask).double(), 5, 1, 2) > 0)
    assert float(res.alignment_errors(inner)["flash_cross"].e_align) < float(res.after["flash_cross"].e_align)
    torch.testing.assert_close(res.alignment_errors(mask)["X"].e_align, res.after["X"].e_align)
    assert float(res.before["flash_cross"].e_align) > 3 * float(res.after["flash_cross"].e_align)
    # read off the chart (measured 0.308)
    assert float(res.flash_falloff["flash_cross"]) == pytest.approx(0.3, abs=0.03)
    assert torch.equal(res.flash_falloff["flash_co"], res.flash_falloff["flash_cross"])
    T, c = res.color_transform
    # the color transform undoes the flash's color matrix up to a scale (the fall-off varies over the chart)
    TM = T @ M
    torch.testing.assert_close(TM / TM.diagonal().mean(), torch.eye(3, dtype=torch.float64), atol=0.02, rtol=0)
    torch.testing.assert_close(c, -T @ B, atol=2e-3, rtol=0)
    assert not any(bool(f.any()) for f in res.failed.values())
    report = res.report()
    assert "flash_cross" in report and "fall-off" in report


def test_chart_gives_the_falloff_and_the_color_transform():
    """Noise-free chart patches M (fall_k · LED color) + b: k to the search's step, T = M⁻¹, c = −M⁻¹ b."""
    from torchskin.align.chart import chart_falloff
    from torchskin.capture.color_chart import patch_means

    n, mask, albedo = _sphere_subject(24, 40)
    cap = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.45),
                         checker="top-left")
    labels = cap.truth["checker"]
    flash, led = patch_means(cap.images["flash_cross"], labels)[0], patch_means(cap.images["C"], labels)[0]
    k, T, c = chart_falloff(flash, led, labels, *n.shape[-2:])
    assert k == pytest.approx(0.45, abs=0.003)
    TM = T @ M
    torch.testing.assert_close(TM / TM.diagonal().mean(), torch.eye(3, dtype=torch.float64), atol=1e-3, rtol=0)
    torch.testing.assert_close(c, -T @ B, atol=1e-4, rtol=0)


@pytest.mark.slow
def test_flash_without_checker_estimates_the_color_transform():
    n, mask, albedo = _sphere_subject()
    cap = render_capture(LightStage.ideal(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.3))
    moved = move_capture(cap, "rigid", magnitude=4.0, seed=2, **NOISE)
    images = {k: v for k, v in moved.images.items() if k != "flash_co"}
    res = align_capture(images, mask=mask,
                        flash=FlashOptions(joint_steps=80, direction=LightStage.ideal().flash_direction),
                        progress=False)
    # a small, faintly textured sphere: the flash lands within 1.5 px (the face does better, above)
    assert float(endpoint_error(res.flows["flash_cross"], moved.flow["flash_cross"], mask)) < 1.5
    assert float(res.after["flash_cross"].e_align) < 0.7 * float(res.before["flash_cross"].e_align)


# ---- bad input -----------------------------------------------------------------------------

def test_bad_input_named_errors():
    n, mask, albedo = _sphere_subject(24, 4)
    im = render_capture(LightStage.ideal(), n, albedo, mask).images
    with pytest.raises(ValueError, match=r"missing frame\(s\) \['Zc'\]"):
        align_capture({k: v for k, v in im.items() if k != "Zc"})
    with pytest.raises(ValueError, match=r"images\['X'\].*shape"):
        align_capture({**im, "X": im["X"][..., :-1]})
    with pytest.raises(ValueError, match="RGB|3 channels"):
        align_capture({**im, "Y": im["Y"][:, :1]})
    with pytest.raises(ValueError, match="all-black"):
        align_capture({**im, "Z": torch.zeros_like(im["Z"])})
    nan = im["C"].clone()
    nan[0, 0, 3, 3] = float("nan")
    with pytest.raises(ValueError, match="C"):
        align_capture({**im, "C": nan})
    with pytest.raises(ValueError, match="unknown frame"):
        align_capture({**im, "W": im["C"]})
    with pytest.raises(ValueError, match="flash"):
        align_capture(im, flash=FlashOptions(mode="ignore"))
    with pytest.raises(ValueError, match="mask"):
        align_capture(im, mask=torch.ones(1, 1, 5, 5, dtype=torch.bool))


def test_stage_checked_first_and_a_batch_with_one_chart_refused():
    n, mask, albedo = _sphere_subject(24, 24)
    cap = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.3),
                         checker="top-left")
    with pytest.raises(TypeError, match="stage: expected a LightStage or None, got str"):
        align_capture(cap.images, mask=mask, stage="dome")
    two = {k: torch.cat([v, v]) for k, v in cap.images.items()}
    with pytest.raises(ValueError, match="checker: chart labels give one color transform .* batch of 2"):
        align_capture(two, mask=mask, checker=cap.truth["checker"])


# ---- the command ---------------------------------------------------------------------------

def _capture_folder(tmp_path, name="capture"):
    """A moved sphere capture written as ``(H, W, 3)`` float .npy frames (no flash_co)."""
    n, mask, albedo = _sphere_subject(40, 12)
    cap = render_capture(LightStage.ideal(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.3))
    moved = move_capture(cap, "rigid", magnitude=3.0, seed=1, **NOISE)
    src = tmp_path / name
    src.mkdir()
    for frame, img in moved.images.items():
        if frame != "flash_co":
            np.save(src / f"{frame}.npy", img[0].permute(1, 2, 0).numpy())
    return src, moved


def test_align_command_writes_frames_flows_and_report(tmp_path):
    from torchskin.cli import main

    src, moved = _capture_folder(tmp_path)
    out = tmp_path / "out"
    leds = tmp_path / "leds.txt"
    np.savetxt(leds, LightStage.dome().led_directions.numpy() * 2.0)          # lengths are normalized
    assert main(["align", "--capture", str(src), "--out", str(out), "--joint-steps", "40", "--quiet",
                 "--stage", str(leds)]) == 0
    for name in ("X", "flash_cross", "C"):
        assert (out / f"{name}.png").stat().st_size > 0 and (out / f"{name}.npy").exists()
    flow = np.load(out / "flow_X.npy")
    assert flow.shape == (*moved.mask.shape[-2:], 2)
    assert (out / "flow_flash_cross.png").exists() and "E_align before" in (out / "report.md").read_text()
    assert [p.name for p in out.glob(".*")] == [".torchskin-output.json"]   # the manifest; no temporary file


def test_align_command_refuses_bad_options_before_any_output(tmp_path):
    from torchskin.cli import main

    src = tmp_path / "capture"
    src.mkdir()
    assert main(["align", "--capture", str(src), "--out", str(tmp_path / "never"), "--stage", "geodesic"]) == 2
    assert main(["align", "--capture", str(src), "--out", str(tmp_path / "never"),
                 "--flash-direction", "0", "0", "0"]) == 2
    assert not (tmp_path / "never").exists()


def test_load_capture_reads_the_frames_and_names_what_is_missing(tmp_path):
    from torchskin.capture.files import load_capture

    src, moved = _capture_folder(tmp_path)
    frames = load_capture(src)
    assert set(frames) == set(moved.images) - {"flash_co"}
    torch.testing.assert_close(frames["X"], moved.images["X"])
    (src / "Zc.npy").unlink()
    with pytest.raises(FileNotFoundError, match="Zc"):
        load_capture(src)


def test_load_capture_from_a_path_that_is_not_utf8(tmp_path):
    # OpenCV's own file functions crash on such paths; the frame reader and writer hand it bytes
    from torchskin.capture.files import load_capture
    from torchskin.data.images import write_png

    src, moved = _capture_folder(tmp_path, "caf\udce9")
    (src / "C.npy").unlink()
    write_png(src / "C.png", moved.images["C"][0].clamp(0, 1), bits=16)
    frames = load_capture(src)
    err = float((frames["C"] - moved.images["C"].clamp(0, 1)).abs().max())
    print(f"16-bit PNG round trip: largest error {err:.3g}")
    assert err <= 0.5 / 65535 + 1e-12


def test_load_capture_refuses_frames_of_the_wrong_layout(tmp_path):
    from torchskin.capture.files import load_capture
    from torchskin.data.images import FrameError

    src, _ = _capture_folder(tmp_path)
    x = np.load(src / "X.npy")
    np.save(src / "X.npy", np.concatenate([x, x[..., :1]], -1))                  # (H, W, 4)
    with pytest.raises(FrameError, match=r"X\.npy: expected 3 channel\(s\), got 4 \(stored shape \(64, 64, 4\)"):
        load_capture(src)
    np.save(src / "X.npy", (x * 255).astype(np.uint8))
    with pytest.raises(FrameError, match=r"X\.npy: an \.npy frame must hold floats"):
        load_capture(src)
    np.save(src / "X.npy", x)
    (src / "X.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="stored twice"):
        load_capture(src)


def test_load_stage_names_and_files(tmp_path):
    from torchskin.capture.files import load_stage

    leds = tmp_path / "leds.txt"
    np.savetxt(leds, LightStage.dome().led_directions.numpy() * 2.0)          # lengths are normalized
    torch.testing.assert_close(load_stage(str(leds)).led_directions, LightStage.dome().led_directions)
    assert load_stage("none") is None and load_stage("dome").led_directions.shape == (40, 3)
    with pytest.raises(FileNotFoundError, match="stage: expected 'none', 'dome', 'ideal'"):
        load_stage("geodesic")
    (tmp_path / "bad.txt").write_text("1 0\n0 1\n")
    with pytest.raises(ValueError, match=r"stage: .*shape \(N ≥ 3, 3\)"):
        load_stage(str(tmp_path / "bad.txt"))
    (tmp_path / "nan.txt").write_text("1 0 0\n0 1 0\nnan 0 1\n")
    with pytest.raises(ValueError, match=r"stage: .*NaN or infinite .*row\(s\) \[2\]"):
        load_stage(str(tmp_path / "nan.txt"))


def test_flow_color_wheel_hue_is_the_direction():
    from torchskin.align.flow_colors import flow_color_wheel

    right = flow_color_wheel(torch.stack([torch.ones(4, 4), torch.zeros(4, 4)]))
    assert right.shape == (3, 4, 4) and float(right[0].min()) == 1.0 and float(right[1:].max()) == 0.0
    down = flow_color_wheel(torch.stack([torch.zeros(4, 4), torch.ones(4, 4)]))     # hue 90°: chartreuse-green
    assert float(down[1].min()) == 1.0 and float(down[2].max()) == 0.0
    half = flow_color_wheel(torch.stack([torch.ones(1, 2), torch.zeros(1, 2)]) * torch.tensor([1.0, 0.5]))
    assert float(half[0, 0, 1]) == pytest.approx(0.5, abs=1 / 255)          # brightness = length / longest


def test_align_command_checks_the_output_folder_before_the_work(tmp_path, capsys):
    from torchskin.cli import main

    blocker = tmp_path / "out"
    blocker.write_text("a file, not a folder")
    # the capture folder does not even exist: the output is refused first, in one line, exit 2
    assert main(["align", "--capture", str(tmp_path / "missing"), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "out" in err[0]



def test_one_color_subject_without_checker_falls_back_to_channel_gains():
    # a subject of one color cannot determine the 12-coefficient color transform of eqs 4.9–4.13:
    # the flash step falls back to per-channel gains instead of aborting the whole alignment
    from torchskin.align import DegenerateColorsError
    from torchskin.align.chart import subject_color_transform

    shade = torch.linspace(0.1, 0.9, 50, dtype=torch.float64)[:, None]
    src = shade * torch.tensor([0.5, 0.5, 0.5], dtype=torch.float64)          # gray: rank 2 with the offset
    dst = src * torch.tensor([1.2, 1.0, 0.8], dtype=torch.float64)
    with pytest.raises(DegenerateColorsError, match="degenerate"):
        fit_color_transform(src, dst)
    T, c = subject_color_transform(src, dst)
    assert torch.allclose(T, torch.diag(torch.tensor([1.2, 1.0, 0.8], dtype=torch.float64))) and bool((c == 0).all())
    colors = torch.rand(50, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    full = colors @ M.T + B
    for got, want in zip(subject_color_transform(colors, full), fit_color_transform(colors, full)):
        assert torch.allclose(got, want, atol=1e-12)                           # colors that span it: eq 4.10


@pytest.mark.parametrize("method", ["dis", "deepflow", "tvl1", "farneback"])
def test_align_capture_with_each_opencv_method(tmp_path, method):
    # OpenCV's methods take no mask or start: the pairs pre-warp by the start and compose, the flash
    # starts from rest over the whole frame
    _, moved = _capture_folder(tmp_path)
    frames = {k: v for k, v in moved.images.items() if k != "flash_co"}
    res = align_capture(frames, pairs=PairOptions(method=method, global_motion=None),
                        flash=FlashOptions(joint_steps=10), progress=False)
    gains = {name: float(res.before[name].e_align / res.after[name].e_align) for name in ("X", "Y", "Z", "flash_cross")}
    print(method, {k: round(v, 2) for k, v in gains.items()})
    assert all(bool(torch.isfinite(f).all()) for f in res.flows.values())
    assert all(g > 1.2 for g in gains.values())


# ---- captures that do not add up, checker.yaml, the command's output folder -------------------

def _tone_mapped(img, top):
    """A camera's JPEG rendering: auto-exposed ×4 (highlights clipped), then the sRGB curve."""
    from torchskin.data.images import from_linear

    return torch.as_tensor(from_linear((4 * img / top).clamp(0, 1).numpy(), "srgb"))


def test_a_capture_whose_c_is_tone_mapped_is_flagged(tmp_path):
    _, moved = _capture_folder(tmp_path)
    frames = {k: v for k, v in moved.images.items() if k != "flash_co"}
    good = align_capture(frames, pairs=PairOptions(method="dis", global_motion=None), flash=FlashOptions(mode="skip"),
                         progress=False)
    res = align_capture({**frames, "C": _tone_mapped(frames["C"], float(frames["C"].max()))},
                        pairs=PairOptions(method="dis", global_motion=None), flash=FlashOptions(mode="skip"),
                        progress=False)
    print({g: (round(float(good.pattern_residual[g]), 3), round(float(res.pattern_residual[g]), 3)) for g in "XYZ"})
    assert good.problems() == [] and all(float(r) < 0.08 for r in good.pattern_residual.values())
    print({g: [round(v, 3) for v in p[0].tolist()] for g, p in good.pattern_gains.items()})
    # measured 0.95–1.04, Z's complement 1.17 (Z and Zc are nearly proportional on a sphere facing the camera)
    assert all(abs(v - 1) < 0.3 for g in good.pattern_gains.values() for v in g[0].tolist())
    assert len(res.problems()) == 3
    assert res.problems()[0].startswith("X and Xc do not add up to C: median residual ")
    assert res.problems()[0].endswith("% — tone-mapped frames (sRGB JPEG?) or other light")
    assert "**not complementary:** Y and Yc" in res.report() and "pattern gains X: C ≈" in good.report()


def test_checker_yaml_gives_the_chart_labels(tmp_path):
    from torchskin.align import read_checker_file
    from torchskin.align.chart import chart_falloff
    from torchskin.capture.color_chart import patch_means

    n, mask, albedo = _sphere_subject(24, 40)
    cap = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(transform=(M, B), falloff=0.45),
                         checker="top-left")
    labels = cap.truth["checker"]
    rows = []
    for i in range(int(labels.max()) + 1):
        ys, xs = torch.nonzero(labels == i, as_tuple=True)
        rows.append(f"  - {{box: [{int(xs.min())}, {int(ys.min())}, {int(xs.max())}, {int(ys.max())}], "
                    f"color: [0.5, 0.4, 0.3]}}\n")
    (tmp_path / "checker.yaml").write_text("patches:\n" + "".join(rows))
    chart = read_checker_file(tmp_path, tuple(labels.shape))
    # the truth marks the chart's frame −2; the file knows patches only
    assert torch.equal(chart.labels, labels.clamp_min(-1)) and chart.colors.shape == (len(rows), 3)
    flash, led = patch_means(cap.images["flash_cross"], chart.labels)[0], patch_means(cap.images["C"], chart.labels)[0]
    assert chart_falloff(flash, led, chart.labels, *labels.shape)[0] == pytest.approx(0.45, abs=0.003)
    (tmp_path / "checker.yaml").write_text("patches:\n" + rows[0] + rows[0])
    with pytest.raises(ValueError, match="patch 1 overlaps an earlier patch"):
        read_checker_file(tmp_path, tuple(labels.shape))
    (tmp_path / "checker.yaml").write_text("patches:\n  - {center: [10, 10], color: [1, 2, 3]}\n")
    with pytest.raises(ValueError, match=r"patch 0 color: expected linear RGB in \[0, 1\]"):
        read_checker_file(tmp_path / "checker.yaml", tuple(labels.shape))
    with pytest.raises(FileNotFoundError, match="checker: no such file or folder"):
        align_capture(cap.images, checker=tmp_path / "elsewhere")
    (tmp_path / "checker.yaml").unlink()
    with pytest.raises(FileNotFoundError, match="checker: no checker.yaml in"):
        align_capture(cap.images, checker=tmp_path)


def test_align_command_swaps_its_output_in_whole(tmp_path, capsys):
    from torchskin.cli import main

    src, _ = _capture_folder(tmp_path, "cap\udce9")
    out = tmp_path / "out\udce9"
    args = ["align", "--capture", str(src), "--out", str(out), "--quiet", "--method", "dis", "--joint-steps", "10"]
    assert main(args) == 0
    assert (out / "flow_flash_cross.npy").exists() and "cap\\xe9" in (out / "report.md").read_text(encoding="utf-8")
    # a previous alignment is replaced whole: none of its flash frames and flows stay
    assert main(args + ["--no-flash"]) == 0
    assert not list(out.glob("*flash*")) and (out / "flow_X.npy").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["cap\udce9", "out\udce9"])     # nothing left beside
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "report.md").write_text("mine")                 # not an alignment: it has no C.npy
    capsys.readouterr()
    assert main(args[:3] + ["--out", str(notes)] + args[5:]) == 2
    err = capsys.readouterr().err
    print(err)
    assert "holds other files than a previous output" in err and "--overwrite" in err
    assert [p.name for p in notes.iterdir()] == ["report.md"] and (notes / "report.md").read_text() == "mine"


def test_align_command_refuses_and_reports(tmp_path, capsys):
    from torchskin.cli import main

    src, moved = _capture_folder(tmp_path)
    base = ["align", "--capture", str(src), "--quiet", "--method", "dis"]
    assert main(base + ["--out", str(tmp_path / "a"), "--joint-steps", "-5"]) == 2
    assert "--joint-steps: expected 0 or more steps, got -5" in capsys.readouterr().err
    leds = tmp_path / "leds.txt"
    np.savetxt(leds, -LightStage.dome().led_directions.numpy())
    assert main(base + ["--out", str(tmp_path / "a"), "--stage", str(leds)]) == 2
    assert "every LED faces away from the camera" in capsys.readouterr().err
    (src / "flash_cross.npy").unlink()
    assert main(base + ["--out", str(tmp_path / "a")]) == 2
    assert "has no flash_cross frame; give --no-flash" in capsys.readouterr().err
    np.save(src / "C.npy", _tone_mapped(moved.images["C"], float(moved.images["C"].max()))[0].permute(1, 2, 0).numpy())
    assert main(base + ["--out", str(tmp_path / "b"), "--no-flash"]) == 1
    assert "problem: X and Xc do not add up to C" in capsys.readouterr().err
    assert "not complementary" in (tmp_path / "b" / "report.md").read_text()
    assert not (tmp_path / "a").exists()


def test_the_curve_extraction_skips_a_capture_that_does_not_add_up(tmp_path):
    from torchskin.faces import DatasetError, SubjectFrames
    from torchskin.faces.curves import align_subject

    _, moved = _capture_folder(tmp_path)
    im = {k: v[0] for k, v in moved.images.items() if k != "flash_co"}
    im["C"] = _tone_mapped(im["C"], float(im["C"].max()))
    with pytest.raises(DatasetError, match=r"subject 's1': X and Xc do not add up to C: median residual \d+ %"):
        align_subject(SubjectFrames("s1", im, None, None, None, {}), method="dis", flash="skip", global_motion=None)
