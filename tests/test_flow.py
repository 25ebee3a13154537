"""torchskin.align.optical_flow: convention, accuracy (synthetic and real Yale B02 frames), errors."""
import math
import re

import pytest
import torch
import torch.nn.functional as F

from conftest import require_data
from torchskin.align import OpticalFlow, endpoint_error, global_flow, optical_flow, warp
from torchskin.align.flow.warped_photos import RELIT_SAMPLE, YALE_FRAMES, ramp, real_pairs, relit_pairs
from torchskin.data.images import read_image


def _texture(size, seed=0, dtype=torch.float32, ch=3):
    g = torch.Generator().manual_seed(seed)
    img = sum(F.interpolate(torch.rand(1, ch, size // k, size // k, generator=g, dtype=torch.float64),
                            size=(size, size), mode="bicubic", align_corners=False) for k in (2, 4, 8))
    return (img / 3).to(dtype)


def _smooth_flow(size, magnitude, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    f = F.interpolate(torch.rand(1, 2, 4, 4, generator=g, dtype=torch.float64) * 2 - 1, size=(size, size),
                      mode="bicubic", align_corners=True)
    return (f * magnitude / f.norm(dim=1).amax()).to(dtype)


def _inner(size, margin=12):
    m = torch.zeros(1, 1, size, size, dtype=torch.bool)
    m[..., margin:-margin, margin:-margin] = True
    return m


def test_variational_recovers_smooth_flow_subpixel_and_convention():
    moving = _texture(96)
    truth = _smooth_flow(96, 4.0)
    reference = warp(moving, truth)                     # warp(moving, truth) = reference by construction
    reference = reference + 0.005 * torch.randn(reference.shape, generator=torch.Generator().manual_seed(1))
    flow = optical_flow(reference, moving)
    assert flow.shape == (1, 2, 96, 96) and flow.dtype == torch.float32 and not flow.requires_grad
    assert float(endpoint_error(flow, truth, _inner(96))) < 0.15
    before = (moving - reference)[..., 12:-12, 12:-12].abs().mean()
    after = (warp(moving, flow) - reference)[..., 12:-12, 12:-12].abs().mean()
    assert after < 0.25 * before


@pytest.mark.parametrize("method", ["dis", "deepflow", "tvl1", "farneback"])
def test_opencv_backends_share_the_convention(method):
    moving = _texture(64, seed=2)
    truth = torch.zeros(1, 2, 64, 64)
    truth[:, 0], truth[:, 1] = 2.0, -1.0                # reference(x) = moving(x + (2, -1))
    reference = warp(moving, truth)
    flow = optical_flow(reference, moving, method)
    assert flow.shape == (1, 2, 64, 64) and flow.dtype == torch.float32
    assert float(endpoint_error(flow, truth, _inner(64))) < 0.5


@pytest.mark.slow
def test_global_stage_recovers_a_40_degree_rotation():
    size = 96
    moving = _texture(size, seed=3)
    ys, xs = torch.meshgrid(torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32),
                            indexing="ij")
    a, c = math.radians(40), (size - 1) / 2
    x0, y0 = xs - c, ys - c
    truth = torch.stack([math.cos(a) * x0 - math.sin(a) * y0 - x0, math.sin(a) * x0 + math.cos(a) * y0 - y0])[None]
    reference = warp(moving, truth)
    disk = ((x0 ** 2 + y0 ** 2) < (0.3 * size) ** 2)[None, None]
    assert float(endpoint_error(optical_flow(reference, moving), truth, disk)) > 3     # local flow alone fails
    for kind in ("similarity", "homography"):
        flow = optical_flow(reference, moving, global_motion=kind)
        assert float(endpoint_error(flow, truth, disk)) < 0.3, kind
    assert float(endpoint_error(global_flow(reference, moving), truth, disk)) < 1.0


@pytest.mark.slow
def test_gradients_flow_through_the_final_warp_float64():
    moving = _texture(24, seed=4, dtype=torch.float64, ch=2)
    truth = _smooth_flow(24, 1.5, dtype=torch.float64)
    reference = warp(moving, truth)
    flow = optical_flow(reference, moving)
    assert flow.dtype == torch.float64 and not flow.requires_grad
    m = moving[..., 4:12, 4:12].clone().requires_grad_()
    f = flow[..., 4:12, 4:12].clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda mm, ff: warp(mm, ff), (m, f))
    m = moving.clone().requires_grad_()
    aligned = OpticalFlow()(reference, m)[1]
    aligned.sum().backward()
    assert m.grad is not None and torch.isfinite(m.grad).all()


@pytest.mark.slow
def test_module_equals_function_and_inputs_untouched():
    moving = _texture(48, seed=5)
    reference = warp(moving, _smooth_flow(48, 2.0))
    keep = (reference.clone(), moving.clone())
    flow, aligned = OpticalFlow(alpha=4.0)(reference, moving)
    assert torch.equal(flow, optical_flow(reference, moving, alpha=4.0))
    assert torch.equal(aligned, warp(moving, flow))
    assert torch.equal(reference, keep[0]) and torch.equal(moving, keep[1])


def test_flow_leaving_the_image_stays_finite_and_accurate_inside():
    # a 6 px shift: the right-hand band samples outside the image (border padding); the data
    # term ignores those pixels and the smoothness term fills them in
    moving = _texture(96, seed=6)
    truth = torch.zeros(1, 2, 96, 96)
    truth[:, 0] = 6.0
    reference = warp(moving, truth)
    flow = optical_flow(reference, moving)
    assert torch.isfinite(flow).all()
    assert float(endpoint_error(flow, truth, _inner(96, 8))) < 0.3


def test_bad_input():
    a = _texture(32)
    with pytest.raises(ValueError, match="moving: expected the reference's shape"):
        optical_flow(a, a[..., :-1])
    with pytest.raises(ValueError, match="moving: expected finite"):
        optical_flow(a, torch.where(torch.rand_like(a) < 0.01, torch.nan, a))
    with pytest.raises(ValueError, match="moving: batch item.*constant .*all-black"):
        optical_flow(a, torch.zeros_like(a))
    with pytest.raises(ValueError, match="moving: expected dtype"):
        optical_flow(a, a.double())
    with pytest.raises(ValueError, match="method"):
        optical_flow(a, a, "lucas-kanade")
    with pytest.raises(ValueError, match="unknown variational option"):
        optical_flow(a, a, smoothness=3)
    with pytest.raises(ValueError, match="preset: expected one of"):
        optical_flow(a, a, preset="medium")
    with pytest.raises(ValueError, match=r"scale: expected a pyramid scale factor in \[0.3, 0.95\], got 1.0"):
        optical_flow(a, a, scale=1.0)
    for blur in (-1.0, float("nan"), float("inf"), 32.0, True, "0.7"):
        with pytest.raises(ValueError, match=r"blur: expected a Gaussian σ in px, 0 \(off\) ≤ σ < the frame's short "
                                             r"side 32, got " + re.escape(repr(blur))):
            optical_flow(a, a, blur=blur)
    with pytest.raises(ValueError, match=r"interpolation: expected one of \('bilinear', 'nearest', 'bicubic'\)"):
        optical_flow(a, a, interpolation="cubic")


def test_small_frames_get_the_finer_pyramid_and_it_recovers_a_large_smooth_motion():
    from torchskin.align.flow import BY_FRAME_SIZE, SMALL_FRAME, VARIATIONAL_DEFAULTS

    moving = _texture(128, seed=11)
    truth = _smooth_flow(128, 6.0, seed=11) + _rotation(128, 3.0)
    reference = warp(moving, truth)
    flow = optical_flow(reference, moving)
    # the small-frame defaults are exactly BY_FRAME_SIZE["small"] and the alpha reduction
    small = dict(BY_FRAME_SIZE["small"])
    small["alpha"] *= 128 / VARIATIONAL_DEFAULTS["alpha_size"]
    assert SMALL_FRAME > 128
    assert torch.equal(flow, optical_flow(reference, moving, alpha_size=None, **small))
    fine = float(endpoint_error(flow, truth, _inner(128, 12)))
    large = float(endpoint_error(optical_flow(reference, moving, **BY_FRAME_SIZE["large"]), truth, _inner(128, 12)))
    print(f"128² frame, smooth motion ≤ 6 px + 3° rotation: EPE small-frame defaults {fine:.3f} px, "
          f"large-frame defaults {large:.3f} px")
    assert fine < 0.1


def test_large_frames_get_the_large_frame_defaults():
    from torchskin.align.flow import BY_FRAME_SIZE, SMALL_FRAME

    moving = _texture(SMALL_FRAME, seed=12)
    truth = _smooth_flow(SMALL_FRAME, 4.0, seed=12)
    reference = warp(moving, truth)
    flow = optical_flow(reference, moving)
    large = dict(BY_FRAME_SIZE["large"])
    assert torch.equal(flow, optical_flow(reference, moving, **large))
    assert not torch.equal(flow, optical_flow(reference, moving, **{**large, "alpha": 4.0}))
    epe = float(endpoint_error(flow, truth, _inner(SMALL_FRAME, 16)))
    print(f"{SMALL_FRAME}² frame, smooth motion ≤ 4 px: EPE {epe:.3f} px")
    # measured: 0.013
    assert epe < 0.03


@pytest.mark.slow
def test_relit_preset_differs_from_the_default_and_options_override_it():
    g = torch.Generator().manual_seed(3)
    a = F.interpolate(torch.rand(1, 3, 12, 12, generator=g), size=(48, 48), mode="bicubic")
    b = warp(a, torch.full((1, 2, 48, 48), 0.7)) * 1.1
    relit = optical_flow(a, b, preset="relit")
    assert not torch.equal(relit, optical_flow(a, b))
    assert torch.equal(optical_flow(a, b, preset="relit", alpha=4.0),
                       optical_flow(a, b, sigma=2.0, gamma=2.0, floor=0.05, alpha_size=None, scale=0.5, min_size=24,
                                    edge=0.1, warps=2, iterations=2, omega=1.8, blur=0.0))
    assert torch.equal(optical_flow(a, b, preset="same-light"), optical_flow(a, b))
    assert torch.equal(optical_flow(a, b, preset="gradient"), optical_flow(a, b, floor=0.25))
    assert torch.equal(optical_flow(a, b, preset="gradient", floor=0.5), optical_flow(a, b))
    with pytest.raises(ValueError, match="not understood by method 'deepflow'"):
        optical_flow(a, a, "deepflow", preset="fast")
    with pytest.raises(ValueError, match="either init or global_motion"):
        optical_flow(a, a, global_motion="similarity", init=torch.zeros(1, 2, 32, 32))
    with pytest.raises(ValueError, match="init: expected shape"):
        optical_flow(a, a, init=torch.zeros(1, 2, 32, 31))
    with pytest.raises(ValueError, match="mask: only the variational method"):
        optical_flow(a, a, "dis", mask=torch.ones(1, 1, 48, 48, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask: expected shape"):
        optical_flow(a, a, mask=torch.ones(1, 1, 31, 32, dtype=torch.bool))
    with pytest.raises(ValueError, match="at least 8"):
        optical_flow(a[..., :4, :4], a[..., :4, :4])


@pytest.mark.slow
def test_real_yale_frames_under_two_lights():
    """Pairs of real photographs of one face under two lights ≤ 25° apart, one warped by a known
    smooth flow up to 5 px, the subject's own motion between exposures composed into the truth
    (``experiments/bench_relit_yale.py``, which measures every such pair and the other methods)."""
    root = require_data("yaleB02", "yaleB02_P00A+000E+00.pgm").parent.parent
    ours, dis = [], []
    for reference, b, truth, face in relit_pairs(root, RELIT_SAMPLE):
        ours.append(float(endpoint_error(optical_flow(reference, b, preset="relit"), truth, face)))
        dis.append(float(endpoint_error(optical_flow(reference, b, "dis"), truth, face)))
    mean_ours, mean_dis = sum(ours) / len(ours), sum(dis) / len(dis)
    print(f"mean EPE over {len(ours)} relit Yale pairs: ours (relit) {mean_ours:.3f} px, DIS-medium {mean_dis:.3f} px")
    # measured: ours 0.495, DIS-medium 1.066 (DeepFlow 0.666; experiments/bench_relit_yale.py)
    assert mean_ours < 0.6 and mean_ours < 0.8 * mean_dis


def test_a_small_real_frame_with_scan_lines():
    """The Yale B02 frame whose rows alternate in brightness (scan lines), warped as in
    ``experiments/bench_align.py``: texture at the pixel scale does not survive a sub-pixel warp,
    and the small-frame blur keeps it from reading as motion."""
    root = require_data("yaleB02", "yaleB02_P00A+025E+00.pgm").parent.parent
    assert YALE_FRAMES[-1] == "A+025E+00"
    *_, (group, (reference, moving, truth, face)) = real_pairs(root, 0, len(YALE_FRAMES))
    assert group == "yale"
    ours = float(endpoint_error(optical_flow(reference, moving), truth, face))
    unblurred = float(endpoint_error(optical_flow(reference, moving, blur=0.0), truth, face))
    deepflow = float(endpoint_error(optical_flow(reference, moving, "deepflow"), truth, face))
    print(f"Yale B02 A+025E+00: EPE {ours:.3f} px (unblurred {unblurred:.3f}, DeepFlow {deepflow:.3f})")
    # measured: 0.109 (unblurred 0.163, DeepFlow 0.120)
    assert ours < 0.13 < unblurred


def _portrait(size=192):
    """The middle ``size`` × ``size`` of a real FairFace portrait (the face), decoded to linear RGB."""
    img = read_image(require_data("fairface_sample", "fairface_0001.jpg"), channels=(3,))[None]
    top, left = (img.shape[-2] - size) // 2, (img.shape[-1] - size) // 2
    return img[..., top:top + size, left:left + size]


def _rotation(size, degrees):
    ys, xs = torch.meshgrid(torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32),
                            indexing="ij")
    a, c = math.radians(degrees), (size - 1) / 2
    x0, y0 = xs - c, ys - c
    return torch.stack([math.cos(a) * x0 - math.sin(a) * y0 - x0, math.sin(a) * x0 + math.cos(a) * y0 - y0])[None]


def _real_pair(size=192, noise=0.003):
    """A real portrait warped by a smooth flow (≤ 4 px) plus a 2.5° rotation, noise σ on both frames
    (σ 0.003: a well-exposed frame; this crop's linear mean is low)."""
    moving = _portrait(size)
    truth = _smooth_flow(size, 4.0, seed=7) + _rotation(size, 2.5)
    g = torch.Generator().manual_seed(8)
    reference = warp(moving, truth) + noise * torch.randn(moving.shape, generator=g)
    return reference, moving + noise * torch.randn(moving.shape, generator=g), truth


def test_a_ramp_lit_real_portrait():
    """A real portrait lit by a gradient (a linear ramp from 0.05 on its right to 1 on its left, as a
    light stage's X pattern lights a face), warped as in :func:`_real_pair`, under the preset that the
    capture code picks for gradient frames (``experiments/bench_align.py``'s gradient-lit leg measures
    more such frames)."""
    moving = _portrait()
    lit = moving * ramp(_inner(192, 16), "left")
    truth = _smooth_flow(192, 4.0, seed=7) + _rotation(192, 2.5)
    g = torch.Generator().manual_seed(8)
    reference = warp(lit, truth) + 0.003 * torch.randn(lit.shape, generator=g)
    lit = lit + 0.003 * torch.randn(lit.shape, generator=g)
    inner = _inner(192, 16)
    ours = float(endpoint_error(optical_flow(reference, lit, preset="gradient"), truth, inner))
    plain = float(endpoint_error(optical_flow(reference, lit), truth, inner))
    deepflow = float(endpoint_error(optical_flow(reference, lit, "deepflow"), truth, inner))
    print(f"ramp-lit real portrait: EPE gradient preset {ours:.3f} px, defaults {plain:.3f}, DeepFlow {deepflow:.3f}")
    # measured: gradient preset 0.321, defaults 0.280, DeepFlow 0.372
    assert ours < 0.38 and ours < 0.95 * deepflow


def test_a_good_start_is_kept_on_a_real_photograph():
    reference, moving, truth = _real_pair()
    inner = _inner(192, 16)
    kept = float(endpoint_error(optical_flow(reference, moving, init=truth), truth, inner))
    rest = float(endpoint_error(optical_flow(reference, moving), truth, inner))
    dis = float(endpoint_error(optical_flow(reference, moving, "dis", init=truth), truth, inner))
    print(f"real portrait: EPE from the true start {kept:.3f} px (DIS from it {dis:.3f}), from rest {rest:.3f} px")
    # measured: 0.084 from the true start (DIS 0.073), 0.134 from rest
    assert kept < 0.1 and dis < 0.15
    assert rest < 0.2


def test_start_is_composed_with_the_residual():
    moving = _texture(64, seed=9)
    truth = _smooth_flow(64, 3.0, seed=9)
    reference = warp(moving, truth)
    start = truth + 0.5                                  # a start 0.7 px off everywhere
    flow = optical_flow(reference, moving, init=start)
    residual = optical_flow(reference, warp(moving, start), alpha_size=None)   # a start keeps the full alpha
    assert torch.allclose(flow, residual + warp(start, residual))
    assert float(endpoint_error(flow, truth, _inner(64, 8))) < 0.1 < float(endpoint_error(start, truth))


def test_float32_and_float64_agree():
    moving = _texture(64, seed=10, dtype=torch.float64)
    reference = warp(moving, _smooth_flow(64, 2.0, seed=10, dtype=torch.float64))
    f64 = optical_flow(reference, moving)
    f32 = optical_flow(reference.float(), moving.float())
    assert f64.dtype == torch.float64 and f32.dtype == torch.float32
    diff = float((f64 - f32.double()).norm(dim=1).amax())
    print(f"largest float32 − float64 flow difference {diff:.2e} px")
    assert diff < 1e-2
