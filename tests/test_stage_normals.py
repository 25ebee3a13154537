"""stage_gradient_normals: the gradients of a known light stage inverted exactly."""
import math

import pytest
import torch

from torchskin.capture import (LightStage, Materials, SensorNoise, angular_error, render_capture,
                               spherical_gradient_normals)
from torchskin.capture.stage_normals import stage_gradient_normals
from torchskin.data.photometric import sphere_normals


def _sphere(size=40, dtype=torch.float64):
    n, mask = sphere_normals(size, dtype=dtype)
    n, mask = n[None], mask[None, None]
    g = torch.Generator().manual_seed(0)
    albedo = (0.2 + 0.6 * torch.rand(1, 3, size, size, generator=g, dtype=torch.float64)).to(dtype) * mask
    return n, mask, albedo


def _closed_form(im, mask):
    return spherical_gradient_normals(im["X"], im["Y"], im["Z"], im["Xc"], im["Yc"], im["Zc"], C=im["C"], mask=mask)


def test_dome_gradients_inverted_exactly_where_the_closed_form_is_biased():
    n, mask, albedo = _sphere()
    stage = LightStage.dome()
    im = render_capture(stage, n, albedo, mask, materials=Materials(specular=None)).images
    normals, rho, valid = stage_gradient_normals(im, stage, mask=mask)
    closed, closed_rho, closed_valid = _closed_form(im, mask)
    err, closed_err = angular_error(normals, n, valid), angular_error(closed, n, closed_valid)
    # a sphere's limb sees part of the 40-LED half-dome: the closed form is off by 9.7° on average
    # (26.6° at worst) here; measured for the inversion: max 1.2e-6°
    assert float(closed_err.mean()) > 5.0 and float(closed_err.max()) > 20.0
    assert float(err.max()) < 1e-3
    sel = valid.expand_as(albedo)
    torch.testing.assert_close(rho[sel], albedo[sel], rtol=1e-6, atol=0)
    assert float((closed_rho[sel] / albedo[sel] - 1).abs().max()) > 0.3       # C is not ρ on the dome (0.52)
    assert torch.equal(valid, closed_valid)
    assert float(normals[~valid.expand_as(normals)].abs().max()) == 0.0


def test_ideal_stage_is_the_closed_form():
    n, mask, albedo = _sphere(24)
    stage = LightStage.ideal()
    im = render_capture(stage, n, albedo, mask, materials=Materials(specular=None)).images
    for ours, theirs in zip(stage_gradient_normals(im, stage, mask=mask), _closed_form(im, mask)):
        assert torch.equal(ours, theirs)


def test_float32_and_noise():
    n, mask, albedo = _sphere(32, torch.float32)
    stage = LightStage.dome()
    im = render_capture(stage, n, albedo, mask, materials=Materials(specular=None),
                        noise=SensorNoise(read=0.002, shot=5e-5)).images
    normals, rho, valid = stage_gradient_normals(im, stage, mask=mask)
    closed, _, closed_valid = _closed_form(im, mask)
    assert normals.dtype == torch.float32 and torch.isfinite(normals).all() and torch.isfinite(rho).all()
    err, closed_err = angular_error(normals, n, valid), angular_error(closed, n, closed_valid)
    assert float(err.mean()) < 1.5 and float(closed_err.mean()) > 5.0      # measured 1.07° and 9.7°


def test_bad_input_named_errors():
    n, mask, albedo = _sphere(8)
    stage = LightStage.dome()
    im = render_capture(stage, n, albedo, mask, materials=Materials(specular=None)).images
    with pytest.raises(TypeError, match="images: expected a dict"):
        stage_gradient_normals([im["X"]], stage)
    with pytest.raises(ValueError, match=r"missing gradient frame\(s\) \['Yc'\]"):
        stage_gradient_normals({k: v for k, v in im.items() if k != "Yc"}, stage)
    with pytest.raises(TypeError, match="stage: expected a LightStage"):
        stage_gradient_normals(im, "dome")
    with pytest.raises(ValueError, match="iterations: expected ≥ 1"):
        stage_gradient_normals(im, stage, iterations=0)
    with pytest.raises(ValueError, match=r"images\['Z'\]: expected C's shape"):
        stage_gradient_normals({**im, "Z": im["Z"][..., :4]}, stage)
    bad = im["X"].clone()
    bad[0, 0, 4, 4] = math.nan
    with pytest.raises(ValueError, match=r"images\['X'\]"):
        stage_gradient_normals({**im, "X": bad}, stage)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda():
    n, mask, albedo = _sphere(16)
    stage = LightStage.dome()
    cap = render_capture(stage, n, albedo, mask, materials=Materials(specular=None))
    im = {k: v.cuda() for k, v in cap.images.items()}
    normals, _, valid = stage_gradient_normals(im, stage, mask=mask.cuda())
    assert normals.is_cuda and float(angular_error(normals.cpu(), n, valid.cpu()).max()) < 1e-3


def test_per_item_stages_invert_each_item_as_alone():
    n, mask, _ = _sphere(24)
    a = math.radians(12.0)
    R = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]], dtype=torch.float64)
    dome = LightStage.dome()
    stages = [dome, LightStage(dome.led_directions @ R.T, dome.solid_angle)]
    n2, mask2 = n.expand(2, -1, -1, -1), mask.expand(2, -1, -1, -1)
    im = render_capture(LightStage.stack(stages), n2, 0.5 * mask2.double().expand(-1, 3, -1, -1), mask2,
                        materials=Materials(specular=None)).images
    normals, albedo, valid = stage_gradient_normals(im, LightStage.stack(stages), mask=mask2)
    for i, stage in enumerate(stages):
        one = stage_gradient_normals({k: v[i:i + 1] for k, v in im.items()}, stage, mask=mask2[i:i + 1])
        torch.testing.assert_close(normals[i:i + 1], one[0], rtol=1e-10, atol=1e-12)
        torch.testing.assert_close(albedo[i:i + 1], one[1], rtol=1e-10, atol=1e-12)
    assert bool(valid[1].any())
    err = float(angular_error(normals[1:], n, valid[1:]).max())
    print(f"tilted dome, per-item inversion: worst angular error {err:.3g}°")
    assert err < 0.5
