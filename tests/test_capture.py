import math

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torchskin.capture import (Flash, LightStage, Materials, SensorNoise, angular_error, photometric_stereo,
                               render_capture, render_diffuse, spherical_gradient_normals)
from torchskin.capture import polarization as pol
from torchskin.capture.dop_fit import fit_dop
from torchskin.capture.dop_statistics import average_in_ranges, correlate
from torchskin.data.normal_maps import load_normal_map, normals_to_rgb, rgb_to_normals, save_normal_map
from torchskin.data.photometric import sphere_normals
from torchskin.figures import normal_map_figure
from torchskin.models import build_model
from torchskin.fitting.metrics import delta_rms
from torchskin.optics import diffuse_dop, diffuse_dop_closed_form, fresnel, mixed_dop, specular_dop


def _sphere(size=48):
    n, mask = sphere_normals(size, dtype=torch.float64)
    return n[None], mask[None, None]


def _recover(cap, complement=True):
    im = cap.images
    if complement:
        return spherical_gradient_normals(im["X"], im["Y"], im["Z"], im["Xc"], im["Yc"], im["Zc"], mask=cap.mask)
    return spherical_gradient_normals(im["X"], im["Y"], im["Z"], C=im["C"], mask=cap.mask)


@pytest.mark.parametrize("complement", [True, False])
def test_ideal_gradients_give_exact_normals_and_albedo(complement):
    n, mask = _sphere()
    albedo = torch.rand(1, 3, 48, 48, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 0.8 + 0.1
    cap = render_capture(LightStage.ideal(), n, albedo * mask, mask)
    normals, rho, valid = _recover(cap, complement)
    assert bool(valid[mask].all())
    assert float(angular_error(normals, n, valid).max()) < 1e-5   # acos resolution near 1
    torch.testing.assert_close(rho[valid.expand_as(rho)], (albedo * mask)[valid.expand_as(rho)])
    assert torch.allclose(cap.images["X"] + cap.images["Xc"], cap.images["C"])


def test_forty_led_dome_normal_error_bound():
    n, mask = _sphere(64)
    stage = LightStage.dome()
    assert stage.led_directions.shape == (40, 3) and bool((stage.led_directions[:, 2] >= 0).all())
    cap = render_capture(stage, n, torch.full((1, 1, 64, 64), 0.5, dtype=torch.float64) * mask, mask)
    normals, _, valid = _recover(cap)
    err = angular_error(normals, n, valid)
    front = (n[:, 2] > 0.7)[valid[:, 0]]
    # measured: mean 9.6°, 95th percentile 20.1°, 6.0° where the surface faces the camera (n_z > 0.7)
    assert float(err.mean()) < 11 and float(err.quantile(0.95)) < 22 and float(err[front].mean()) < 7


def test_dark_pixels_are_flagged_not_given_garbage():
    n, mask = _sphere()
    cap = render_capture(LightStage.ideal(), n, 0.5 * mask.to(torch.float64), mask)
    im = {k: v.clone() for k, v in cap.images.items()}
    for k in im:
        im[k][..., :10, :] = 0
    normals, _, valid = spherical_gradient_normals(im["X"], im["Y"], im["Z"], im["Xc"], im["Yc"], im["Zc"])
    assert not bool(valid[..., :10, :].any()) and bool(valid[..., 20:30, 20:30].all())
    assert torch.all(normals[..., :10, :] == 0)
    with pytest.raises(ValueError, match="C"):
        spherical_gradient_normals(im["X"], im["Y"], im["Z"])
    with pytest.raises(ValueError, match="complements"):
        spherical_gradient_normals(im["X"], im["Y"], im["Z"], Xc=im["Xc"])


def test_photometric_stereo_exact_on_lambertian_shape():
    n, mask = _sphere(40)
    lights = torch.tensor([[0.0, 0.0, 1.0], [0.5, 0.1, 1.0], [-0.4, 0.3, 1.0], [0.1, -0.5, 1.0],
                           [0.3, 0.4, 0.9]], dtype=torch.float64)
    lights = lights / lights.norm(dim=1, keepdim=True)
    albedo = torch.tensor([0.7, 0.5, 0.3], dtype=torch.float64).view(1, 3, 1, 1) * mask
    imgs = torch.stack([render_diffuse(n, albedo, l) for l in lights], 1)      # (1, 5, 3, H, W)
    normals, rho, valid = photometric_stereo(imgs, lights, mask=mask, shadow=0.0)
    lit_all = ((torch.einsum("ni,bihw->bnhw", lights, n) > 0.05).all(1, keepdim=True)) & mask
    err = angular_error(normals, n, lit_all)
    assert float(err.max()) < 1e-5
    torch.testing.assert_close(rho[lit_all.expand_as(rho)], albedo[lit_all.expand_as(rho)])
    with pytest.raises(ValueError, match="lights"):
        photometric_stereo(imgs, lights[:3])


def test_render_diffuse_with_a_model_and_lambert_equivalence():
    n, mask = _sphere(32)
    alb = mask.to(torch.float64).expand(1, 3, 32, 32)
    lam = render_diffuse(n, alb, (0.2, 0.1, 1.0))
    model = build_model("lambertian", albedo=1.0, dtype=torch.float64)
    via_model = render_diffuse(n, alb, (0.2, 0.1, 1.0), model=model)
    torch.testing.assert_close(via_model * math.pi, lam)
    skin = build_model("absorptive-exponential", slope=0.3, beta=0.8, n=1.38, absorption=0.3, dtype=torch.float64)
    img = render_diffuse(n, alb, (0.0, 0.0, 1.0), model=skin)
    assert torch.isfinite(img).all() and float(img.detach().max()) > 0


def test_normal_map_png_round_trip(tmp_path):
    n, mask = _sphere(32)
    path = save_normal_map(tmp_path / "n.png", n[0], mask[0], bits=16)
    back, m = load_normal_map(path)
    assert bool((m == mask[0]).all())
    err = angular_error(back[None].double(), n, mask)
    assert float(err.max()) < 0.05                                  # 16-bit quantization
    torch.testing.assert_close(rgb_to_normals(normals_to_rgb(n)) * mask, n * mask)
    view = normal_map_figure(tmp_path / "n_view.png", back, m, title="round trip")
    assert view.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rig_options_are_deterministic_and_reported():
    n, mask = _sphere(32)
    alb = 0.5 * mask.to(torch.float64).expand(1, 3, 32, 32)
    M = torch.tensor([[1.1, 0.05, 0.0], [0.0, 0.95, 0.02], [0.0, 0.0, 0.9]], dtype=torch.float64)
    b = torch.tensor([0.01, 0.0, 0.02], dtype=torch.float64)
    regions = (n[:, 0] > 0).long()                                        # two regions: left, right
    model = build_model("absorptive-exponential", batch_shape=(2,), dtype=torch.float64)
    model.set(slope=torch.tensor([0.3, 0.6]), beta=0.8, n=1.38, absorption=torch.tensor([0.1, 0.6]))
    kw = dict(materials=Materials(model=model, regions=regions), flash=Flash(transform=(M, b), falloff=0.5),
              noise=SensorNoise(read=0.002, shot=1e-4, seed=7))
    a = render_capture(LightStage.dome(), n, alb, mask, **kw)
    c = render_capture(LightStage.dome(), n, alb, mask, **kw)
    for k in a.images:
        assert torch.equal(a.images[k], c.images[k])
    assert set(a.images) == {"X", "Y", "Z", "Xc", "Yc", "Zc", "C", "flash_cross", "flash_co"}
    assert all(float(f.abs().max()) == 0 for f in a.flow.values())           # a static capture
    m = mask.expand_as(a.images["flash_co"])
    assert float(a.images["flash_co"][m].sum()) > float(a.images["flash_cross"][m].sum())  # the specular lobe
    assert a.truth["flash_transform"][0] is M and a.truth["regions"] is regions


def test_rig_specular_is_the_registered_model():
    n, mask = _sphere(32)
    alb = 0.5 * mask.to(torch.float64).expand(1, 3, 32, 32)
    default = render_capture(LightStage.ideal(), n, alb, mask)
    shiny = build_model("beckmann-specular", albedo=0.3, roughness=0.1, dtype=torch.float64)
    glossy = render_capture(LightStage.ideal(), n, alb, mask, materials=Materials(specular=shiny))
    none = render_capture(LightStage.ideal(), n, alb, mask, materials=Materials(specular=None))
    torch.testing.assert_close(none.images["flash_co"], none.images["flash_cross"])
    lobe = default.images["flash_co"] - default.images["flash_cross"]
    sharp = glossy.images["flash_co"] - glossy.images["flash_cross"]
    # the lobe peaks where the normal bisects flash and view; a smoother, brighter lobe is more peaked
    center = lobe[0, 0].flatten().argmax()
    assert abs(int(center % 32) - 16) <= 2 and abs(int(center // 32) - 16) <= 2
    assert float(sharp.max() / sharp[mask.expand_as(sharp)].mean()) > float(lobe.max() / lobe[mask.expand_as(lobe)].mean())


def test_rig_color_checker_ground_truth():
    from torchskin.capture.color_chart import macbeth_reflectance, patch_means

    n, mask = _sphere(64)
    small = mask & ((n[:, :1] ** 2 + n[:, 1:2] ** 2) < 0.16)               # leave the corners free
    alb = 0.5 * small.to(torch.float64).expand(1, 3, 64, 64)
    M = torch.tensor([[1.1, 0.05, 0.0], [0.0, 0.95, 0.02], [0.0, 0.0, 0.9]], dtype=torch.float64)
    b = torch.tensor([0.01, 0.0, 0.02], dtype=torch.float64)
    cap = render_capture(LightStage.ideal(), n, alb, small, flash=Flash(transform=(M, b)), checker="top-left")
    labels = cap.truth["checker"]
    assert labels.shape == (64, 64) and int(labels.max()) == 23 and not bool((small[0, 0] & (labels != -1)).any())
    led = patch_means(cap.images["C"], labels)[0]                           # C lights a flat card with ρ
    torch.testing.assert_close(led, macbeth_reflectance())
    flash = patch_means(cap.images["flash_cross"], labels)[0]
    torch.testing.assert_close(flash, led @ M.T / math.pi * float(LightStage.ideal().flash_direction[2]) + b)
    with pytest.raises(ValueError, match="checker"):
        render_capture(LightStage.ideal(), n, alb, mask, checker="top-left")   # the full sphere overlaps it
    with pytest.raises(ValueError, match="corner"):
        render_capture(LightStage.ideal(), n, alb, small, checker="middle")


# ---- polarization -------------------------------------------------------------------

def test_dop_pair_and_stokes():
    co, cross = torch.tensor([3.0, 1.0, 0.0]), torch.tensor([1.0, 1.0, 0.0])
    dop, valid = pol.dop_from_pair(co, cross)
    assert dop.tolist() == [0.5, 0.0, 0.0] and valid.tolist() == [True, True, False]
    # partially polarized light: DOP 0.4 at angle 30°
    aop, p, total = math.radians(30), 0.4, 2.0
    ang = torch.tensor([0.0, 45.0, 90.0, 135.0]).deg2rad()
    imgs = total / 2 * (1 + p * torch.cos(2 * (ang - aop)))
    s = pol.stokes(*imgs)
    assert float(s.s0) == pytest.approx(total)
    assert float(s.dop) == pytest.approx(p, abs=1e-6) and float(s.aolp) == pytest.approx(aop, abs=1e-6)


@pytest.mark.parametrize("mode", ["superpixel", "bilinear"])
def test_mosaic_demosaic_round_trip(mode):
    g = torch.Generator().manual_seed(0)
    imgs = torch.rand(2, 4, 8, 10, generator=g, dtype=torch.float64)
    raw = pol.mosaic(imgs)
    assert raw.shape == (2, 1, 16, 20)
    assert float(raw[0, 0, 0, 0]) == float(imgs[0, 2, 0, 0])           # top-left is 90°
    assert float(raw[0, 0, 1, 1]) == float(imgs[0, 0, 0, 0])           # bottom-right is 0°
    back = pol.demosaic(raw, mode=mode)
    if mode == "superpixel":
        torch.testing.assert_close(back, imgs)
    else:
        assert back.shape == (2, 4, 16, 20)
        torch.testing.assert_close(back[:, 2, 0::2, 0::2], imgs[:, 2])  # samples kept where measured
        const = pol.demosaic(pol.mosaic(torch.ones(1, 4, 6, 6, dtype=torch.float64)), mode=mode)
        torch.testing.assert_close(const, torch.ones_like(const))
    with pytest.raises(ValueError, match="even"):
        pol.demosaic(torch.zeros(5, 6))


def test_dop_models():
    theta = torch.linspace(0, math.radians(75), 16, dtype=torch.float64)
    n = 1.4
    torch.testing.assert_close(mixed_dop(theta, n, 0.0), specular_dop(theta, n))
    torch.testing.assert_close(mixed_dop(theta, n, 1.0), diffuse_dop(theta, n))
    torch.testing.assert_close(diffuse_dop(theta, n), diffuse_dop_closed_form(theta, n))
    t = theta[1:].clone().requires_grad_()
    assert gradcheck(lambda x: mixed_dop(x, 1.4, 0.7), (t,))
    with pytest.raises(ValueError, match="diffuse_fraction"):
        mixed_dop(theta, n, 1.5)
    with pytest.raises(ValueError, match="n: expected values >= 1"):
        mixed_dop(theta, 0.9, 0.5)                                   # the one optics check refuses n < 1
    with pytest.raises(ValueError, match="n_rel"):
        fresnel(theta, -1.0)


def test_fit_dop_recovers_parameters_batched():
    theta = torch.linspace(0, math.radians(75), 16, dtype=torch.float64)
    ld = torch.tensor([[0.6, 0.85], [0.95, 0.3]], dtype=torch.float64)
    n = torch.tensor([[1.35, 1.5], [1.8, 1.45]], dtype=torch.float64)
    rho = mixed_dop(theta, n.unsqueeze(-1), ld.unsqueeze(-1))
    res = fit_dop(theta, rho)
    torch.testing.assert_close(res.diffuse_fraction, ld, atol=1e-3, rtol=0)
    torch.testing.assert_close(res.n, n, atol=1e-3, rtol=0)
    assert float(res.delta_rms.max()) < 1e-3
    torch.testing.assert_close(res.delta_rms, delta_rms(rho, mixed_dop(theta, res.n.unsqueeze(-1),
                                                                       res.diffuse_fraction.unsqueeze(-1))))
    with pytest.raises(ValueError, match="n_bounds"):
        fit_dop(theta, rho, n_bounds=(0.5, 2.0))


def test_angle_ranges_and_correlation():
    theta = torch.tensor([0, 10, 15, 16, 30, 40, 50, 60, 61, 75], dtype=torch.float64)
    rho = theta / 100
    means, counts = average_in_ranges(theta, rho)
    assert counts.tolist() == [3, 2, 1, 2, 2]
    assert means[0].item() == pytest.approx((0 + 0.1 + 0.15) / 3)
    g = np.random.default_rng(0)
    x = g.normal(size=30)
    y = np.stack([2 * x + g.normal(scale=0.1, size=30), g.normal(size=30)], 1)
    r, p = correlate(torch.tensor(x), torch.tensor(y))
    assert r[0] > 0.99 and p[0] < 1e-10 and abs(r[1]) < 0.5 and p[1] > 0.01
